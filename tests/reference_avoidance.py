"""FROZEN reference of the avoidance tick (risk Eqs 1-8, tvo Eqs 9-14, selection Eq 15) as of main ce5caae.

Verbatim copies of companion/core/{risk,tvo,selection}.py (and geometry.wrap_angle) before the perf-avoid
speedups. tests/test_avoid_equivalence.py runs this and the live code on the same scenes. Do not edit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from companion.config import MethodConfig, RiskConfig, TVOConfig

TWO_PI = 2.0 * math.pi


def wrap_angle(a):
    """Wrap an angle (or array of angles) to (-π, π]; -π maps to +π."""
    if np.ndim(a) == 0:
        w = math.fmod(float(a) + math.pi, TWO_PI)
        if w <= 0.0:
            w += TWO_PI
        return w - math.pi
    a = np.asarray(a, dtype=float)
    w = np.mod(a + math.pi, TWO_PI)  # [0, 2π)
    w = np.where(w <= 0.0, w + TWO_PI, w)  # (0, 2π]
    return w - math.pi


# ---------------------------------------------------------------- risk.py

@dataclass(frozen=True)
class Risk:
    """Eqs 1-8 per target (arrays of shape (N,)). ``v_rel_norm`` is the raw, unfloored |v_A|B|."""

    chi: np.ndarray
    dcpa: np.ndarray
    tcpa: np.ndarray
    mu_dcpa: np.ndarray
    mu_tcpa: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    mu_comp: np.ndarray
    v_rel_norm: np.ndarray


def d1_d2(r_own, r_o, cfg: RiskConfig):
    """Table 1: d1 = r_R + r_o (+ d1_extra_m), d2 = max(d2_factor·d1, d2_min_m)."""
    d1 = np.asarray(r_o, dtype=float) + (float(r_own) + cfg.d1_extra_m)
    d2 = np.maximum(cfg.d2_factor * d1, cfg.d2_min_m)
    return d1, d2


def chi_angle(p_rel, v_rel):
    """Eq 1: χ = atan2(P_AB) − atan2(v_A|B), wrapped to (−π, π]."""
    return wrap_angle(np.arctan2(p_rel[:, 1], p_rel[:, 0]) - np.arctan2(v_rel[:, 1], v_rel[:, 0]))


def dcpa_tcpa(range_, chi, v_norm, v_floor):
    """Eqs 2-3: DCPA = |P_AB| sin|χ|, TCPA = |P_AB| cos|χ| / max(|v_A|B|, floor).

    DCPA := |P_AB| when TCPA ≤ 0 (opening) or |v_A|B| < floor (DESIGN §4).
    """
    abs_chi = np.abs(chi)
    tcpa = range_ * np.cos(abs_chi) / np.maximum(v_norm, v_floor)
    dcpa = np.where((tcpa <= 0.0) | (v_norm < v_floor), range_, range_ * np.sin(abs_chi))
    return dcpa, tcpa


def mu_dcpa(dcpa, d1, d2):
    """Eq 4: direct collision probability from DCPA (1 inside d1, sine ramp to 0 at d2)."""
    span = np.where(d2 > d1, d2 - d1, 1.0)
    p = 0.5 - 0.5 * np.sin(np.pi / span * (dcpa - 0.5 * (d1 + d2)))
    return np.where(dcpa <= d1, 1.0, np.where(dcpa < d2, p, 0.0))


def t1_t2(dcpa, d1, d2, v_norm_floored):
    """Eqs 6-7: t_k = sqrt(d_k² − DCPA²)/|v_A|B| when DCPA ≤ d_k, else 0."""
    t1 = np.where(dcpa <= d1, np.sqrt(np.maximum(d1 * d1 - dcpa * dcpa, 0.0)) / v_norm_floored, 0.0)
    t2 = np.where(dcpa <= d2, np.sqrt(np.maximum(d2 * d2 - dcpa * dcpa, 0.0)) / v_norm_floored, 0.0)
    return t1, t2


def mu_tcpa(tcpa, t1, t2):
    """Eq 5: potential collision probability from TCPA (1 up to t1, quadratic fall to 0 at t2)."""
    span = np.where(t2 > t1, t2 - t1, 1.0)
    ramp = ((t2 - tcpa) / span) ** 2
    return np.where(
        (tcpa > 0.0) & (tcpa <= t1), 1.0, np.where((tcpa > t1) & (tcpa < t2) & (tcpa > 0.0), ramp, 0.0)
    )


def mu_comp(mu_d, mu_t, w_dcpa, w_tcpa):
    """Eq 8: μ_comp = min(w_DCPA μ_DCPA + w_TCPA μ_TCPA, 1)."""
    return np.minimum(w_dcpa * mu_d + w_tcpa * mu_t, 1.0)


def assess(p_rel, v_rel, d1, d2, cfg: RiskConfig) -> Risk:
    """Eqs 1-8 for N targets: p_rel = P_B − P_A (N,2), v_rel = v_R − v_o (N,2), d1, d2 (N,)."""
    p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
    v_rel = np.asarray(v_rel, dtype=float).reshape(-1, 2)
    n = p_rel.shape[0]
    d1 = np.broadcast_to(np.asarray(d1, dtype=float), (n,))
    d2 = np.broadcast_to(np.asarray(d2, dtype=float), (n,))
    range_ = np.hypot(p_rel[:, 0], p_rel[:, 1])
    v_norm = np.hypot(v_rel[:, 0], v_rel[:, 1])
    v_floored = np.maximum(v_norm, cfg.v_rel_floor_mps)
    chi = chi_angle(p_rel, v_rel)
    dcpa, tcpa = dcpa_tcpa(range_, chi, v_norm, cfg.v_rel_floor_mps)
    md = mu_dcpa(dcpa, d1, d2)
    t1, t2 = t1_t2(dcpa, d1, d2, v_floored)
    mt = mu_tcpa(tcpa, t1, t2)
    mc = mu_comp(md, mt, cfg.w_dcpa, cfg.w_tcpa)
    return Risk(chi=chi, dcpa=dcpa, tcpa=tcpa, mu_dcpa=md, mu_tcpa=mt, t1=t1, t2=t2, mu_comp=mc, v_rel_norm=v_norm)


# ---------------------------------------------------------------- selection.py

EPS = 1e-7  # m/s: candidates on an obstacle boundary are pushed this far outside it
REACH_TOL = 1e-6  # m/s: tolerance on the reachable set's boundary
ON_BOUNDARY = 1e-5  # m/s: v_r this close to an obstacle's boundary marks it active
CHUNK = 16  # candidates in the first vectorised free test (then x4 per round)
MAX_PAIR_EDGES = 256  # bound on edges entering the O(E²) pairwise intersections
RING_SPEEDS = (1.0, 0.75, 0.5, 0.25)  # fractions of u_max sampled when no exact candidate is free
RING_STEP = math.radians(5.0)
TTC_NEVER = 1e9  # s: "no contact" in the boxed-in score


@dataclass(frozen=True)
class Reachable:
    """Speeds [0, u_max] and courses within heading ± sector_half_width (≥ π: the whole disc)."""

    u_max: float
    heading: float
    sector_half_width: float


@dataclass(frozen=True)
class Selection:
    v_r: np.ndarray  # (2,) chosen velocity (north, east), m/s
    active: np.ndarray  # (N,) bool: obstacle moved v_d (v_d inside it, or v_r on/inside its boundary)
    boxed_in: bool  # no free reachable velocity: max time-to-collision chosen
    candidates: int  # candidates generated
    ttc: float  # s, first contact time of v_r with the reported targets (inf: none)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


class _Region:
    """The reachable set and its boundary pieces."""

    def __init__(self, r: Reachable):
        self.u = float(r.u_max)
        self.s = float(r.sector_half_width)
        self.full = self.s >= math.pi
        h = float(r.heading)
        self.d_left = np.array([math.cos(h - self.s), math.sin(h - self.s)])
        self.d_right = np.array([math.cos(h + self.s), math.sin(h + self.s)])
        self.heading = h

    def contains(self, v):
        """(M,) bool: rows of v inside the reachable set (with REACH_TOL)."""
        sq = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]
        ok = sq <= (self.u + REACH_TOL) ** 2
        if self.full:
            return ok
        in_l = _cross(self.d_left, v) >= -REACH_TOL  # not counter-clockwise of the left sector edge
        in_r = _cross(v, self.d_right) >= -REACH_TOL
        ang = (in_l & in_r) if self.s <= 0.5 * math.pi else (in_l | in_r)
        return ok & (ang | (sq <= REACH_TOL * REACH_TOL))

    def segments(self):
        """Sector edges as segments (origin -> u_max along each edge): starts (S,2), vectors (S,2)."""
        if self.full:
            return np.zeros((0, 2)), np.zeros((0, 2))
        return np.zeros((2, 2)), self.u * np.stack([self.d_left, self.d_right])

    def boundary_points(self, v_d):
        """v_d's projections on the region's boundary pieces, and the region's corners."""
        pts = [np.zeros(2)]
        nd = math.hypot(v_d[0], v_d[1])
        if nd > 1e-12:
            pts.append(v_d * (self.u / nd))
        else:
            pts.append(self.u * np.array([math.cos(self.heading), math.sin(self.heading)]))
        if not self.full:
            for d in (self.d_left, self.d_right):
                pts.append(self.u * d)
                pts.append(d * min(max(float(v_d @ d), 0.0), self.u))
        return np.array(pts)


def _violation(v, normals, offsets):
    """(M, n): max over edges of n·v − c (≥ 0: v outside that obstacle)."""
    m = v.shape[0]
    n, k = offsets.shape
    if n == 0:
        return np.zeros((m, 0))
    viol = v @ normals.reshape(n * k, 2).T - offsets.reshape(n * k)
    return viol.reshape(m, n, k).max(axis=2)


class _FreeTest:
    """Vectorised "outside every obstacle" test with a bounding-box prefilter."""

    def __init__(self, vertices, normals, offsets):
        self.normals, self.offsets = normals, offsets
        self.lo = vertices.min(axis=1)  # (n, 2)
        self.hi = vertices.max(axis=1)

    def __call__(self, v):
        """(M,) bool: rows of v outside (or on the boundary of) every obstacle."""
        m, n = v.shape[0], self.offsets.shape[0]
        if n == 0 or m == 0:
            return np.ones(m, dtype=bool)
        box = (
            (v[:, None, 0] > self.lo[None, :, 0])
            & (v[:, None, 0] < self.hi[None, :, 0])
            & (v[:, None, 1] > self.lo[None, :, 1])
            & (v[:, None, 1] < self.hi[None, :, 1])
        )
        i, j = np.nonzero(box)
        free = np.ones(m, dtype=bool)
        if i.size:
            viol = np.einsum("pd,pkd->pk", v[i], self.normals[j]) - self.offsets[j]
            inside = viol.max(axis=1) < 0.0
            free[i[inside]] = False
        return free


def _first_free(cands, free_test, candidate_filter):
    """Index of the first free candidate of ``cands`` (sorted nearest first), or -1.

    Chunks grow geometrically: the answer is usually among the first few candidates.
    """
    i, size = 0, CHUNK
    while i < cands.shape[0]:
        c = cands[i : i + size]
        free = free_test(c)
        if candidate_filter is not None and free.any():
            idx = np.flatnonzero(free)
            free[idx] = np.asarray(candidate_filter(c[idx]), dtype=bool).reshape(-1)
        if free.any():
            return i + int(np.argmax(free))
        i += size
        size *= 4
    return -1


def _sorted_by_distance(cands, v_d, region, limit=np.inf):
    """Reachable rows of cands nearer to v_d than ``limit``, nearest first."""
    cands = cands[np.all(np.isfinite(cands), axis=1)]
    d2 = np.sum((cands - v_d) ** 2, axis=1)
    keep = (d2 < limit * limit) & region.contains(cands)
    cands, d2 = cands[keep], d2[keep]
    order = np.argsort(d2, kind="stable")
    return cands[order]


def _segment_circle(a, e, nrm, radius):
    """Points where segments a + t e (t ∈ [0, 1]) cross the circle |v| = radius, pushed outside."""
    qa = np.sum(e * e, axis=1)
    qb = 2.0 * np.sum(a * e, axis=1)
    qc = np.sum(a * a, axis=1) - radius * radius
    disc = qb * qb - 4.0 * qa * qc
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    out = []
    for sign in (-1.0, 1.0):
        t = (-qb + sign * sq) / (2.0 * qa)
        good = ok & (t >= 0.0) & (t <= 1.0)
        out.append(np.where(good[:, None], a + t[:, None] * e + EPS * nrm, np.nan))
    return np.concatenate(out)


def _segment_pairs(a1, e1, n1, a2, e2, n2):
    """Intersections of every segment of set 1 with every segment of set 2, pushed outside both."""
    denom = _cross(e1[:, None], e2[None])  # (E1, E2)
    ok = np.abs(denom) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, denom, 1.0), 0.0)
    d = a2[None] - a1[:, None]  # (E1, E2, 2)
    t = _cross(d, e2[None]) * inv
    s = _cross(d, e1[:, None]) * inv
    ok &= (t >= 0.0) & (t <= 1.0) & (s >= 0.0) & (s <= 1.0)
    if not ok.any():
        return np.zeros((0, 2))
    i, j = np.nonzero(ok)
    push = n1[i] + n2[j]
    pn = np.hypot(push[:, 0], push[:, 1])
    push = push / np.where(pn > 0.0, pn, 1.0)[:, None]
    return a1[i] + t[i, j][:, None] * e1[i] + EPS * push


def time_to_collision(v, p_rel, v_o, radius):
    """(M, N) first t ≥ 0 with |p_rel − (v − v_o) t| = R; 0 when already within R and closing."""
    w = v[:, None, :] - v_o[None]  # (M, N, 2) relative velocity v_A|B
    pw = np.sum(w * p_rel[None], axis=2)
    ww = np.sum(w * w, axis=2)
    pp = np.sum(p_rel * p_rel, axis=1)[None]
    c = pp - radius[None] ** 2
    disc = pw * pw - ww * c
    hit = (disc >= 0.0) & (pw > 0.0) & (ww > 0.0)
    t = (pw - np.sqrt(np.where(hit, disc, 0.0))) / np.where(ww > 0.0, ww, 1.0)
    t = np.where(hit, np.maximum(t, 0.0), TTC_NEVER)
    return np.where((c <= 0.0) & (pw > 0.0), 0.0, t)


def _ring(region: _Region, v_d):
    if region.full:
        ang = region.heading + np.arange(0.0, 2.0 * math.pi, RING_STEP)
    else:
        k = max(2, int(math.ceil(2.0 * region.s / RING_STEP)) + 1)
        ang = region.heading + np.linspace(-region.s, region.s, k)
    speeds = np.array(RING_SPEEDS + (min(math.hypot(v_d[0], v_d[1]), 1.0 * region.u) / max(region.u, 1e-12),))
    r = region.u * speeds[:, None]
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1).reshape(-1, 2)


def select_velocity(
    v_d, obstacles, reachable: Reachable, candidate_filter: Callable[[np.ndarray], np.ndarray] | None = None
) -> Selection:
    """Eq 15: the free, reachable velocity nearest to v_d (v_d itself when it is free and reachable)."""
    v_d = np.asarray(v_d, dtype=float).reshape(2)
    region = _Region(reachable)
    n_all = obstacles.n
    # prune: the max half-plane distance of the origin is a lower bound on its distance to the polygon
    reach = np.max(-obstacles.offsets, axis=1, initial=-np.inf) <= region.u + REACH_TOL
    idx = np.flatnonzero(reach)
    normals, offsets = obstacles.normals[idx], obstacles.offsets[idx]
    free_test = _FreeTest(obstacles.vertices[idx], normals, offsets)
    n_cand = 1

    def done(v_r, boxed=False, ttc=None):
        v_r = np.asarray(v_r, dtype=float)
        sp = math.hypot(v_r[0], v_r[1])
        if sp > region.u > 0.0:
            v_r = v_r * (region.u / sp)
        active = np.zeros(n_all, dtype=bool)
        if idx.size:
            vv = _violation(np.stack([v_d, v_r]), normals, offsets)
            active[idx] = (vv[0] < 0.0) | (vv[1] < ON_BOUNDARY)
        if ttc is None:
            ttc = (
                float(time_to_collision(v_r[None], obstacles.p_rel, obstacles.v_o, obstacles.radius_sum).min())
                if n_all
                else math.inf
            )
        ttc = math.inf if ttc >= TTC_NEVER else ttc
        return Selection(v_r=v_r, active=active, boxed_in=boxed, candidates=n_cand, ttc=ttc)

    vd_ok = bool(region.contains(v_d[None])[0])
    if vd_ok and _first_free(v_d[None], free_test, candidate_filter) == 0:
        return done(v_d.copy())

    # ---- cheap exact candidates: projections, circle and sector crossings, reachable boundary
    verts = obstacles.vertices[idx].reshape(-1, 2)
    ev = (np.roll(obstacles.vertices[idx], -1, axis=1) - obstacles.vertices[idx]).reshape(-1, 2)
    en = normals.reshape(-1, 2)
    good = np.isfinite(offsets.reshape(-1))
    a, e, nrm = verts[good], ev[good], en[good]
    # drop edges that lie wholly outside the reachable disc
    ee = np.sum(e * e, axis=1)
    t0 = np.clip(-np.sum(a * e, axis=1) / ee, 0.0, 1.0)
    near0 = a + t0[:, None] * e
    inreach = np.sum(near0 * near0, axis=1) <= (region.u + REACH_TOL) ** 2
    a, e, nrm, ee = a[inreach], e[inreach], nrm[inreach], ee[inreach]
    t = np.clip(np.sum((v_d - a) * e, axis=1) / ee, 0.0, 1.0)
    foot = a + t[:, None] * e
    edge_dist = np.hypot(foot[:, 0] - v_d[0], foot[:, 1] - v_d[1])
    sa, se = region.segments()
    parts = [
        v_d[None],
        foot + EPS * nrm,
        _segment_circle(a, e, nrm, region.u),
        region.boundary_points(v_d),
    ]
    if sa.shape[0] and a.shape[0]:
        parts.append(_segment_pairs(a, e, nrm, sa, se, np.zeros_like(se)))
    cheap = np.concatenate(parts)
    n_cand = cheap.shape[0]
    cheap = _sorted_by_distance(cheap, v_d, region)
    k = _first_free(cheap, free_test, candidate_filter)
    best = cheap[k] if k >= 0 else None
    d_best = math.hypot(*(best - v_d)) if best is not None else math.inf

    # ---- pairwise edge intersections, only among edges nearer than the best so far
    near = np.flatnonzero(edge_dist < d_best)
    if near.size > MAX_PAIR_EDGES:
        near = near[np.argsort(edge_dist[near], kind="stable")[:MAX_PAIR_EDGES]]
    if near.size >= 2:
        pa, pe, pn = a[near], e[near], nrm[near]
        pts = _segment_pairs(pa, pe, pn, pa, pe, pn)
        n_cand += pts.shape[0]
        pts = _sorted_by_distance(pts, v_d, region, d_best)
        k = _first_free(pts, free_test, candidate_filter)
        if k >= 0:
            best = pts[k]
    if best is not None:
        return done(best)

    # ---- no exact candidate is free: sampled ring, then max time-to-collision (boxed in)
    ring = _ring(region, v_d)
    n_cand += ring.shape[0]
    ring_sorted = _sorted_by_distance(ring, v_d, region)
    k = _first_free(ring_sorted, free_test, candidate_filter)
    if k >= 0:
        return done(ring_sorted[k])
    pool = np.concatenate([ring_sorted, cheap[:MAX_PAIR_EDGES]])
    if candidate_filter is not None and pool.shape[0]:
        passing = np.asarray(candidate_filter(pool), dtype=bool).reshape(-1)
        if passing.any():  # obey the caller's filter where it leaves anything; safety first otherwise
            pool = pool[passing]
    if pool.shape[0] == 0:
        pool = np.zeros((1, 2))
    ttc = time_to_collision(pool, obstacles.p_rel, obstacles.v_o, obstacles.radius_sum).min(axis=1, initial=TTC_NEVER)
    dist = np.hypot(pool[:, 0] - v_d[0], pool[:, 1] - v_d[1])
    score = np.round(ttc, 6)
    pick = np.lexsort((dist, -score))[0]
    return done(pool[pick], boxed=True, ttc=float(ttc[pick]))


# ---------------------------------------------------------------- tvo.py

MODES = ("tvo", "vo", "vo-colregs")
CAP_SEGMENTS = 4  # far cap of the TVO polygon: 4 edges over the cone's opening 2λ < π
CAP_FACTOR = 1.25  # cap radius = CAP_FACTOR·(U_max + |V_B|max) (strictly beyond reachable |v_A|B|)
_EDGE_EPS = 1e-12  # edges shorter than this (m/s) carry no half-plane
_REL_EDGE = 1e-7  # edges shorter than this fraction of the polygon's size carry no half-plane
_TINY_RANGE = 1e-9  # m: centres closer than this coincide (p̂ := north)


@dataclass(frozen=True)
class Obstacles:
    """Expanded obstacles in own-velocity space: N convex CCW polygons of K vertices (padded).

    ``normals``/``offsets`` are the edge half-planes: v is inside obstacle j iff
    n_jk·v < c_jk for every k (degenerate edges have n = 0, c = +inf). ``tvo`` is the relative-velocity
    TVO polygon, ``vb`` the V_B polygon (a single vertex v_o when not expanded).
    """

    vertices: np.ndarray  # (N, K, 2)
    counts: np.ndarray  # (N,) int
    normals: np.ndarray  # (N, K, 2)
    offsets: np.ndarray  # (N, K)
    tvo: np.ndarray  # (N, KT, 2)
    vb: np.ndarray  # (N, KB, 2)
    vb_mag: np.ndarray  # (N, 2) [inner, outer] V_B magnitude, m/s
    delta_phi: np.ndarray  # (N,) Eq 14 direction expansion, rad
    p_rel: np.ndarray  # (N, 2)
    v_o: np.ndarray  # (N, 2)
    radius_sum: np.ndarray  # (N,)
    kappa: float

    @property
    def n(self) -> int:
        return int(self.vertices.shape[0])

    def inside(self, v) -> np.ndarray:
        """(M, N) bool: velocity rows of ``v`` (M, 2) strictly inside each obstacle."""
        v = np.asarray(v, dtype=float).reshape(-1, 2)
        viol = np.einsum("md,nkd->mnk", v, self.normals) - self.offsets[None]
        return viol.max(axis=2, initial=-np.inf) < 0.0


@dataclass(frozen=True)
class AvoidanceResult:
    v_r: np.ndarray  # (2,) chosen collision-free velocity over ground (north, east), m/s
    selection: Selection
    risk: Risk
    obstacles: Obstacles


def _frame(p_rel):
    """Unit p̂ along p_rel (north where p_rel = 0), its CCW normal, and |p_rel|."""
    d = np.hypot(p_rel[:, 0], p_rel[:, 1])
    safe = d > _TINY_RANGE
    inv = np.where(safe, 1.0 / np.where(safe, d, 1.0), 0.0)
    ux = np.where(safe, p_rel[:, 0] * inv, 1.0)
    uy = p_rel[:, 1] * inv
    return ux, uy, d


def tvo_polygons(p_rel, radius_sum, kappa, cap):
    """Eqs 9-11 with Fig 3a's chord: the truncated cone as a CCW polygon (N, 4 + CAP_SEGMENTS, 2).

    Vertices: chord end T−/κ, far-cap vertices from angle −λ to +λ about p̂ at cap/cos(δ/2), chord
    end T+/κ; λ = asin(R/D) the half cone angle, T± the tangent points at L = sqrt(D² − R²).
    """
    ux, uy, d = _frame(p_rel)
    far = d > _TINY_RANGE
    sin_l = np.where(far, np.minimum(radius_sum / np.where(far, d, 1.0), 1.0), 1.0)
    cos_l = np.sqrt(np.maximum(1.0 - sin_l * sin_l, 0.0))
    lam = np.arcsin(sin_l)
    chord_r = np.sqrt(np.maximum(d * d - radius_sum * radius_sum, 0.0)) / kappa  # |T±|/κ
    step = 2.0 * lam / CAP_SEGMENTS
    cap_r = np.maximum(cap, 2.0 * chord_r) / np.cos(0.5 * step)
    # a chord too short to have an accurate direction is dropped (apex kept: the polygon only grows)
    chord_r = np.where(chord_r < _REL_EDGE * cap_r, 0.0, chord_r)
    ang = -lam[:, None] + step[:, None] * np.arange(CAP_SEGMENTS + 1)  # (N, S+1) about p̂
    radii = np.concatenate([chord_r[:, None], np.broadcast_to(cap_r[:, None], ang.shape), chord_r[:, None]], axis=1)
    ca = np.concatenate([cos_l[:, None], np.cos(ang), cos_l[:, None]], axis=1)
    sa = np.concatenate([-sin_l[:, None], np.sin(ang), sin_l[:, None]], axis=1)
    # rotate (ca, sa) from the p̂ frame to NED: p̂ = (ux, uy), n̂ = (−uy, ux)
    x = radii * (ca * ux[:, None] - sa * uy[:, None])
    y = radii * (ca * uy[:, None] + sa * ux[:, None])
    return np.stack([x, y], axis=-1)


def magnitude_expansion(speed, mu, cfg: TVOConfig):
    """Eq 12: Δv_o = Λ1 |v_o| (1 − exp(−ρ1 μ_comp))."""
    return cfg.lambda1 * speed * (1.0 - np.exp(-cfg.rho1 * mu))


def velocity_range(speed, mu, cfg: TVOConfig):
    """Eq 13: |v'_o| ∈ [k1|v_o|, k1|v_o| + Δv_o], widened to contain |v_o| if include_reported_speed."""
    lo = cfg.k1 * speed
    hi = lo + magnitude_expansion(speed, mu, cfg)
    if cfg.include_reported_speed:
        lo = np.minimum(lo, speed)
        hi = np.maximum(hi, speed)
    return lo, hi


def direction_expansion(mu, chi, v_rel_norm, cfg: TVOConfig):
    """Eq 14: Δφ = Λ2 (|v_A|B| > c, |χ| ≤ b); 0 (|v_A|B| > c, |χ| > b); Λ2(1 + k2 μ) (|v_A|B| ≤ c).

    Capped at π so that the V_B polygon stays convex.
    """
    fast = np.where(np.abs(chi) <= cfg.b, cfg.lambda2, 0.0)
    dphi = np.where(v_rel_norm > cfg.c_mps, fast, cfg.lambda2 * (1.0 + cfg.k2 * mu))
    return np.minimum(dphi, math.pi)


def _arc_steps(cfg: TVOConfig) -> int:
    """Fixed number of outer-arc steps so that δ = Δφ/M ≤ arc_step for the largest Eq 14 value."""
    dphi_max = min(cfg.lambda2 * max(1.0, 1.0 + cfg.k2), math.pi)
    return max(1, math.ceil(dphi_max / cfg.arc_step - 1e-9))


def vb_polygons(v_o, lo, hi, dphi, steps):
    """Convex CCW polygon (N, steps + 3, 2) containing the annular sector V_B (Eqs 13-14).

    [lo∠φ, ρ∠φ, ρ∠(φ+δ), …, ρ∠(φ+Δφ), lo∠(φ+Δφ)] with ρ = hi/cos(δ/2), δ = Δφ/steps.
    """
    phi = np.arctan2(v_o[:, 1], v_o[:, 0])
    delta = dphi / steps
    rho = hi / np.cos(0.5 * delta)
    ang = phi[:, None] + delta[:, None] * np.arange(steps + 1)
    radii = np.concatenate([lo[:, None], np.broadcast_to(rho[:, None], ang.shape), lo[:, None]], axis=1)
    ang = np.concatenate([phi[:, None], ang, (phi + dphi)[:, None]], axis=1)
    return np.stack([radii * np.cos(ang), radii * np.sin(ang)], axis=-1)


def _next(poly):
    """poly[:, k + 1] cyclically (cheaper than np.roll)."""
    return np.concatenate([poly[:, 1:], poly[:, :1]], axis=1)


def _bottom(poly):
    """Index per row of the lowest (min y, then min x) vertex: where a CCW edge walk starts at angle 0."""
    y = poly[..., 1]
    low = y <= y.min(axis=1, keepdims=True)
    return np.argmin(np.where(low, poly[..., 0], np.inf), axis=1)


def minkowski_sum(a, b):
    """P ⊕ Q of convex CCW polygons, batched: (N, Ka, 2), (N, Kb, 2) -> (N, Ka + Kb, 2) CCW.

    Start at the sum of the two lowest vertices and walk all edges of both sorted by angle in [0, 2π).
    """
    n = a.shape[0]
    rows = np.arange(n)
    start = a[rows, _bottom(a)] + b[rows, _bottom(b)]
    edges = np.concatenate([_next(a) - a, _next(b) - b], axis=1)
    ang = np.mod(np.arctan2(edges[..., 1], edges[..., 0]), 2.0 * math.pi)
    order = np.argsort(ang, axis=1, kind="stable")
    edges = np.take_along_axis(edges, order[..., None], axis=1)
    out = np.empty_like(edges)
    out[:, 0] = start
    out[:, 1:] = start[:, None, :] + np.cumsum(edges[:, :-1], axis=1)
    return out


def half_planes(poly):
    """Outward unit normals (N, K, 2) and offsets (N, K) of the edges of CCW polygons.

    An edge shorter than 1e-7 of the polygon's extent has no accurate direction; it gets n = 0,
    c = +inf (no constraint): the polygon then extends to its neighbours' lines, never shrinks.
    """
    e = _next(poly) - poly
    length = np.hypot(e[..., 0], e[..., 1])
    size = np.abs(poly).max(axis=(1, 2), initial=0.0)[:, None]
    ok = length > np.maximum(_EDGE_EPS, _REL_EDGE * size)  # dropping a tiny edge only grows the polygon
    inv = np.where(ok, 1.0 / np.where(ok, length, 1.0), 0.0)
    normals = np.stack([e[..., 1] * inv, -e[..., 0] * inv], axis=-1)
    offsets = np.where(ok, np.einsum("nkd,nkd->nk", normals, poly), np.inf)
    return normals, offsets


def expanded_obstacles(
    p_rel, v_o, radius_sum, mu_comp, chi, v_rel_norm, cfg: TVOConfig, u_max, expand=True
) -> Obstacles:
    """Eqs 9-14: TVO_κ ⊕ V_B per target in own-velocity space (``expand=False``: TVO shifted by v_o)."""
    p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
    n = p_rel.shape[0]
    v_o = np.asarray(v_o, dtype=float).reshape(n, 2)
    radius_sum = np.broadcast_to(np.asarray(radius_sum, dtype=float), (n,))
    speed = np.hypot(v_o[:, 0], v_o[:, 1])
    kappa = float(cfg.kappa_s)
    if expand:
        mu = np.asarray(mu_comp, dtype=float).reshape(n)
        lo, hi = velocity_range(speed, mu, cfg)
        dphi = direction_expansion(mu, np.asarray(chi, dtype=float).reshape(n), np.asarray(v_rel_norm).reshape(n), cfg)
        steps = _arc_steps(cfg)
        vb = vb_polygons(v_o, lo, hi, dphi, steps)
        vb_max = hi / np.cos(0.5 * dphi / steps)
    else:
        lo = hi = speed
        dphi = np.zeros(n)
        vb = v_o[:, None, :]
        vb_max = speed
    cap = CAP_FACTOR * (float(u_max) + vb_max) + radius_sum / kappa
    tvo = tvo_polygons(p_rel, radius_sum, kappa, cap)
    verts = minkowski_sum(tvo, vb) if expand else tvo + v_o[:, None, :]
    normals, offsets = half_planes(verts)
    return Obstacles(
        vertices=verts,
        counts=np.full(n, verts.shape[1], dtype=np.int64),
        normals=normals,
        offsets=offsets,
        tvo=tvo,
        vb=vb,
        vb_mag=np.stack([np.broadcast_to(lo, (n,)), np.broadcast_to(hi, (n,))], axis=-1),
        delta_phi=dphi,
        p_rel=p_rel,
        v_o=v_o,
        radius_sum=np.array(radius_sum),
        kappa=kappa,
    )


def _finite(name, x):
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"avoid: {name} is not finite: {x!r}")
    return a


def avoid(
    own_p, own_v, own_psi, r_own, tgt, v_d, method_cfg: MethodConfig, u_max, mode="tvo", candidate_filter=None
) -> AvoidanceResult:
    """One avoidance step for all targets: risk (Eqs 1-8) -> obstacles (Eqs 9-14) -> selection (Eq 15).

    ``own_v`` is the current own velocity over ground (v_R in Eq 1's v_A|B = v_R − v_o), ``v_d`` the
    guidance velocity. ``mode``: "tvo" (expanded obstacles, Eq 14 COLREGS preference), "vo" (plain
    TVO shifted by v_o), "vo-colregs" (as "vo"; the caller passes the hard COLREGS ``candidate_filter``).
    A filter given with another mode is applied too. Raises ValueError on NaN/inf input or a bad mode.
    """
    if mode not in MODES:
        raise ValueError(f"avoid: mode {mode!r} is not one of {', '.join(MODES)}")
    own_p = np.asarray(own_p, dtype=float).reshape(2)
    own_v = np.asarray(own_v, dtype=float).reshape(2)
    v_d = np.asarray(v_d, dtype=float).reshape(2)
    own_psi, r_own, u_max = float(own_psi), float(r_own), float(u_max)
    tp = np.asarray(tgt.p, dtype=float).reshape(-1, 2)
    tv = np.asarray(tgt.v, dtype=float).reshape(-1, 2)
    tr = np.asarray(tgt.radius, dtype=float).reshape(-1)
    scalars = np.array([own_psi, r_own, u_max])
    if not (np.isfinite(scalars).all() and np.isfinite(own_p).all() and np.isfinite(own_v).all()
            and np.isfinite(v_d).all() and np.isfinite(tp).all() and np.isfinite(tv).all() and np.isfinite(tr).all()):
        for name, x in (("own_p", own_p), ("own_v", own_v), ("v_d", v_d), ("own_psi", own_psi), ("r_own", r_own),
                        ("u_max", u_max), ("targets.p", tp), ("targets.v", tv), ("targets.radius", tr)):
            _finite(name, x)
    if u_max < 0.0 or r_own < 0.0:
        raise ValueError(f"avoid: u_max and r_own must be >= 0 (got {u_max}, {r_own})")
    p_rel = tp - own_p
    v_rel = own_v - tv
    d1, d2 = d1_d2(r_own, tr, method_cfg.risk)
    risk = assess(p_rel, v_rel, d1, d2, method_cfg.risk)
    tcfg = method_cfg.tvo
    radius_sum = r_own + tr + tcfg.margin_m
    obstacles = expanded_obstacles(
        p_rel, tv, radius_sum, risk.mu_comp, risk.chi, risk.v_rel_norm, tcfg, u_max, expand=(mode == "tvo")
    )
    reachable = Reachable(u_max=u_max, heading=own_psi, sector_half_width=tcfg.sector)
    sel = select_velocity(v_d, obstacles, reachable, candidate_filter)
    return AvoidanceResult(v_r=sel.v_r, selection=sel, risk=risk, obstacles=obstacles)
