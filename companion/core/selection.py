"""Collision-free velocity selection, Eq 15 of Qu & Cai (2022): v_R = v_d + Δv_R, |Δv_R| minimal.

The free set is the reachable set (speeds [0, u_max], courses within ±sector of the heading) minus the
union of the open obstacle polygons. Its point nearest to v_d is v_d itself, the foot of v_d on a
boundary piece, or a vertex of the arrangement, so the exact candidates are (DESIGN §4):

- v_d;
- v_d projected onto every obstacle edge (clamped to the segment, pushed ``EPS`` outside);
- obstacle edges ∩ top-speed circle, obstacle edges ∩ sector edges;
- v_d projected onto the reachable set's boundary (circle, sector edges) and its corners;
- pairwise intersections of obstacle edges, only for edges nearer to v_d than the best free candidate
  of the kinds above (a nearer intersection must lie on two such edges), at most ``MAX_PAIR_EDGES``
  of the nearest edges (only crowded boxed-in scenes reach that bound).

Candidates are checked nearest first, in chunks, against all obstacles that can be reached at all
(an obstacle whose half-planes put it farther than u_max from the origin is pruned first). When no
candidate is free, a ring of sampled reachable velocities is tried; if none is free either the
selection is ``boxed_in`` and takes the candidate with the largest time to first contact with the
reported target motion (closed form), ties to the one nearest v_d.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import jit

__all__ = ["Reachable", "Selection", "select_velocity", "time_to_collision", "EPS"]

EPS = 1e-7  # m/s: candidates on an obstacle boundary are pushed this far outside it
REACH_TOL = 1e-6  # m/s: tolerance on the reachable set's boundary
ON_BOUNDARY = 1e-5  # m/s: v_r this close to an obstacle's boundary marks it active
CHUNK = 16  # candidates in the first vectorised free test (then x4 per round)
MAX_PAIR_EDGES = 256  # bound on edges entering the O(E²) pairwise intersections
RING_SPEEDS = (1.0, 0.75, 0.5, 0.25)  # fractions of u_max sampled when no exact candidate is free
RING_STEP = math.radians(5.0)
TTC_NEVER = 1e9  # s: "no contact" in the boxed-in score
DISC_SLACK = 1e-9  # m/s: a half-plane farther than u_max + REACH_TOL + this never excludes a candidate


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
    """Vectorised "outside every obstacle" test for velocities within the reachable disc.

    Only half-planes whose line comes within the disc (offset c ≤ u_max + REACH_TOL + DISC_SLACK) can be
    violated by such a velocity; the others always hold and are dropped. An obstacle left with none
    contains the whole disc. The rest are tested in one matmul (M, 2) @ (2, H) and reduced per obstacle.
    """

    def __init__(self, normals, offsets, radius):
        n = offsets.shape[0]
        rel = offsets <= radius + DISC_SLACK  # (n, K); +inf (degenerate edge) never
        cnt = np.count_nonzero(rel, axis=1)
        self.flat = np.flatnonzero(rel)  # relevant edges, in (obstacle, edge) order
        self.nrm = normals.reshape(-1, 2)[self.flat]
        self.off = offsets.reshape(-1)[self.flat]
        self.covered = n > 0 and bool(np.any(cnt == 0))  # some obstacle contains the whole disc
        self.single = bool(np.all(cnt <= 1))
        ends = np.cumsum(cnt)
        self.starts = (ends - cnt)[cnt > 0]
        self.nrm_t = np.ascontiguousarray(self.nrm.T)
        self.csr = np.append(self.starts, self.flat.size).astype(np.int64) if jit.ENABLED else None

    def __call__(self, v):
        """(M,) bool: rows of v outside (or on the boundary of) every obstacle."""
        m = v.shape[0]
        if self.covered:
            return np.zeros(m, dtype=bool)
        if self.flat.size == 0 or m == 0:
            return np.ones(m, dtype=bool)
        if self.csr is not None:  # the same test, compiled with an early exit per candidate
            return jit.kernels().free_mask_kernel(jit.f64(v), self.nrm, self.off, self.csr, False)
        viol = v @ self.nrm_t
        viol -= self.off
        if not self.single:
            viol = np.maximum.reduceat(viol, self.starts, axis=1)
        return ~np.any(viol < 0.0, axis=1)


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
    """Reachable rows of cands nearer to v_d than ``limit``, nearest first (NaN rows never qualify)."""
    dx = cands[:, 0] - v_d[0]
    dy = cands[:, 1] - v_d[1]
    d2 = dx * dx + dy * dy
    keep = np.flatnonzero((d2 < limit * limit) & region.contains(cands))
    order = keep[np.argsort(d2[keep], kind="stable")]
    return cands[order]


def _segment_circle(a, e, nrm, radius):
    """Points where segments a + t e (t ∈ [0, 1]) cross the circle |v| = radius, pushed outside."""
    ax, ay, ex, ey = a[:, 0], a[:, 1], e[:, 0], e[:, 1]
    qa = ex * ex + ey * ey
    qb = 2.0 * (ax * ex + ay * ey)
    qc = (ax * ax + ay * ay) - radius * radius
    disc = qb * qb - 4.0 * qa * qc
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t = np.stack([-qb - sq, -qb + sq]) / (2.0 * qa)  # (2, E)
    t[~((t >= 0.0) & (t <= 1.0) & ok)] = np.nan
    base = a + EPS * nrm
    return (base[None] + t[..., None] * e[None]).reshape(-1, 2)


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


def _edge_pairs(a, e, nrm):
    """Intersections of every pair i < j of segments a + t e (t ∈ [0, 1]) with each other, pushed outside both.

    The test is antisymmetric in (i, j) bit for bit, so the (j, i) twin of each point is left out; the
    second value counts the ordered pairs (both twins) as candidates.
    """
    ax, ay, ex, ey = a[:, 0], a[:, 1], e[:, 0], e[:, 1]
    denom = ex[:, None] * ey[None] - ey[:, None] * ex[None]  # (E, E) cross(e_i, e_j)
    dx = ax[None] - ax[:, None]
    dy = ay[None] - ay[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom
        t = (dx * ey[None] - dy * ex[None]) * inv
        s = (dx * ey[:, None] - dy * ex[:, None]) * inv
    ok = np.triu(np.abs(denom) > 1e-15, 1) & (t >= 0.0) & (t <= 1.0) & (s >= 0.0) & (s <= 1.0)
    i, j = np.nonzero(ok)
    if i.size == 0:
        return np.zeros((0, 2)), 0
    push = nrm[i] + nrm[j]
    pn = np.hypot(push[:, 0], push[:, 1])
    push /= np.where(pn > 0.0, pn, 1.0)[:, None]
    return a[i] + t[i, j][:, None] * e[i] + EPS * push, 2 * i.size


def time_to_collision(v, p_rel, v_o, radius):
    """(M, N) first t ≥ 0 with |p_rel − (v − v_o) t| = R; 0 when already within R and closing."""
    wx = v[:, 0:1] - v_o[:, 0]  # (M, N) relative velocity v_A|B
    wy = v[:, 1:2] - v_o[:, 1]
    px, py = p_rel[:, 0], p_rel[:, 1]
    pw = wx * px
    pw += wy * py
    ww = wx * wx
    ww += wy * wy
    c = (px * px + py * py) - radius * radius
    disc = pw * pw - ww * c
    pos = ww > 0.0
    hit = (disc >= 0.0) & (pw > 0.0) & pos
    t = (pw - np.sqrt(np.maximum(disc, 0.0))) / np.where(pos, ww, 1.0)
    t = np.where(hit, np.maximum(t, 0.0), TTC_NEVER)
    t[(c <= 0.0) & (pw > 0.0)] = 0.0
    return t


def _may_hit(p_rel, v_o, radius, speed):
    """(N,) bool: some own velocity |v| ≤ speed can reach target j's disc at all (closing, inside its cone).

    The relative velocities v − v_o form the disc H(−v_o, speed); it must come within the collision cone
    (apex 0, axis p̂, half angle λ = asin(R/D)) with a slack far above rounding. Overlapping discs are
    always kept. A target left out has time_to_collision = TTC_NEVER for every such v.
    """
    px, py = p_rel[:, 0], p_rel[:, 1]
    d = np.hypot(px, py)
    qx, qy = -v_o[:, 0], -v_o[:, 1]
    far = d > radius * (1.0 + 1e-9) + 1e-9
    inv = 1.0 / np.where(far, d, 1.0)
    sin_l = np.where(far, radius * inv, 1.0)
    cos_l = np.sqrt(np.maximum(1.0 - sin_l * sin_l, 0.0))
    along = (qx * px + qy * py) * inv
    perp = np.abs(qx * py - qy * px) * inv
    q = np.hypot(qx, qy)
    gap = np.where(along * cos_l + perp * sin_l > 0.0, perp * cos_l - along * sin_l, q)
    return ~far | (gap <= speed + 1e-6 * (1.0 + q + speed))


def _ring(region: _Region, v_d):
    if region.full:
        ang = region.heading + np.arange(0.0, 2.0 * math.pi, RING_STEP)
    else:
        k = max(2, int(math.ceil(2.0 * region.s / RING_STEP)) + 1)
        ang = region.heading + np.linspace(-region.s, region.s, k)
    speeds = np.array(RING_SPEEDS + (min(math.hypot(v_d[0], v_d[1]), 1.0 * region.u) / max(region.u, 1e-12),))
    r = region.u * speeds[:, None]
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1).reshape(-1, 2)


_RING_Y = {}
_RING_SPEEDS = np.array(RING_SPEEDS)


def ring_offsets(sector_half_width: float) -> np.ndarray:
    """The fallback ring's course offsets from the heading, exactly as ``_ring`` builds them (cached)."""
    y = _RING_Y.get(sector_half_width)
    if y is None:
        s = float(sector_half_width)
        if s >= math.pi:
            y = np.arange(0.0, 2.0 * math.pi, RING_STEP)
        else:
            k = max(2, int(math.ceil(2.0 * s / RING_STEP)) + 1)
            y = np.linspace(-s, s, k)
        y = _RING_Y[sector_half_width] = np.ascontiguousarray(y, dtype=float)
    return y


def _select_compiled(v_d, obstacles, reachable: Reachable) -> Selection:
    """select_velocity without a candidate filter, in one compiled kernel (kernels.select_kernel): same answers."""
    f64 = jit.f64
    n = obstacles.n
    v_r, active, boxed, n_cand, ttc = jit.kernels().select_kernel(
        f64(v_d), f64(obstacles.vertices), f64(obstacles.normals), f64(obstacles.offsets),
        f64(obstacles.p_rel, (n, 2)), f64(obstacles.v_o, (n, 2)), f64(obstacles.radius_sum, (n,)),
        float(reachable.u_max), float(reachable.heading), float(reachable.sector_half_width),
        ring_offsets(reachable.sector_half_width), _RING_SPEEDS)
    return Selection(v_r=v_r, active=active, boxed_in=bool(boxed), candidates=int(n_cand), ttc=float(ttc))


def select_velocity(
    v_d, obstacles, reachable: Reachable, candidate_filter: Callable[[np.ndarray], np.ndarray] | None = None
) -> Selection:
    """Eq 15: the free, reachable velocity nearest to v_d (v_d itself when it is free and reachable)."""
    v_d = np.asarray(v_d, dtype=float).reshape(2)
    if candidate_filter is None and jit.ENABLED:
        return _select_compiled(v_d, obstacles, reachable)
    region = _Region(reachable)
    n_all = obstacles.n
    # prune: the max half-plane distance of the origin is a lower bound on its distance to the polygon
    reach = obstacles.offsets.min(axis=1, initial=np.inf) >= -(region.u + REACH_TOL)
    if reach.all():
        idx = None
        vertices, normals, offsets = obstacles.vertices, obstacles.normals, obstacles.offsets
    else:
        idx = np.flatnonzero(reach)
        vertices, normals, offsets = obstacles.vertices[idx], obstacles.normals[idx], obstacles.offsets[idx]
    free_test = _FreeTest(normals, offsets, region.u + REACH_TOL)
    n_cand = 1

    def done(v_r, boxed=False, ttc=None):
        v_r = np.asarray(v_r, dtype=float)
        sp = math.hypot(v_r[0], v_r[1])
        if sp > region.u > 0.0:
            v_r = v_r * (region.u / sp)
        active = np.zeros(n_all, dtype=bool)
        if offsets.shape[0]:
            vv = _violation(np.stack([v_d, v_r]), normals, offsets)
            act = (vv[0] < 0.0) | (vv[1] < ON_BOUNDARY)
            if idx is None:
                active = act
            else:
                active[idx] = act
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
    # only edges whose line comes within the reachable disc can; of those, drop the segments wholly outside
    k_v = vertices.shape[1]
    flat = free_test.flat
    a = vertices.reshape(-1, 2)[flat]
    nxt = flat + 1
    nxt[flat % k_v == k_v - 1] -= k_v
    e = vertices.reshape(-1, 2)[nxt] - a
    nrm = free_test.nrm
    ax, ay, ex, ey = a[:, 0], a[:, 1], e[:, 0], e[:, 1]
    ee = ex * ex + ey * ey
    t0 = np.clip(-(ax * ex + ay * ey) / ee, 0.0, 1.0)
    nx0, ny0 = ax + t0 * ex, ay + t0 * ey
    inreach = np.flatnonzero(nx0 * nx0 + ny0 * ny0 <= (region.u + REACH_TOL) ** 2)
    if inreach.size < flat.size:
        a, e, nrm, ee = a[inreach], e[inreach], nrm[inreach], ee[inreach]
        ax, ay, ex, ey = a[:, 0], a[:, 1], e[:, 0], e[:, 1]
    t = np.clip(((v_d[0] - ax) * ex + (v_d[1] - ay) * ey) / ee, 0.0, 1.0)
    foot = a + t[:, None] * e
    edge_dist = np.hypot(foot[:, 0] - v_d[0], foot[:, 1] - v_d[1])
    foot += EPS * nrm
    sa, se = region.segments()
    parts = [
        v_d[None],
        foot,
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
        pts, n_pairs = _edge_pairs(a[near], e[near], nrm[near])
        n_cand += n_pairs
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
    hits = _may_hit(obstacles.p_rel, obstacles.v_o, obstacles.radius_sum, region.u + REACH_TOL)
    ttc = time_to_collision(pool, obstacles.p_rel[hits], obstacles.v_o[hits], obstacles.radius_sum[hits]).min(
        axis=1, initial=TTC_NEVER
    )
    dist = np.hypot(pool[:, 0] - v_d[0], pool[:, 1] - v_d[1])
    score = np.round(ttc, 6)
    pick = np.lexsort((dist, -score))[0]
    return done(pool[pick], boxed=True, ttc=float(ttc[pick]))
