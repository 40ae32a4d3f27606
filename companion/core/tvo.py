"""Truncated velocity obstacles, Eqs 9-14 of Qu & Cai (2022), and the avoidance step (Eq 15).

All targets at once: every target j gives one convex polygon in own-velocity space (padded arrays of a
fixed vertex count), built without a Python loop over targets.

TVO (Eqs 9-11), in relative-velocity space v_A|B: the cone with apex at the origin tangent to the disc
H(p_rel, R) (R = r_R + r_o + margin, passed in as ``radius_sum``), truncated at κ by the CHORD between
the tangent points of the scaled disc H(p_rel/κ, R/κ) (Fig 3a), and closed by a far cap of radius
≥ U_max + |V_B|max (DESIGN §4: a 10 m/s ship meets a 3 m/s USV at 13-19 m/s relative). The chord
leaves out the cap between chord and arc: a velocity there touches the disc no earlier than
κ·D/(D + R) (≥ κ/2) and at t = κ penetrates it by at most κ·sagitta = R(1 − R/D).

Overlapping discs (|p_rel| ≤ R, already closer than R): the obstacle is the half-disc of relative
velocities with a positive closing component, {w : w·p̂ > 0, |w| < cap}: every velocity that does not
reduce the range is allowed. It is the limit of the cone as D → R (λ → π/2, the chord shrinks to the
apex), so the obstacle changes continuously as the discs meet. At D = 0, p̂ := north.

Expansion (Eqs 12-14): V_B = {r∠θ : r ∈ [k1|v_o|, k1|v_o| + Δv_o], θ ∈ [φ_o, φ_o + Δφ]} (clockwise =
increasing course). Its containing convex polygon has the outer arc vertices at r_out/cos(δ/2) (step
δ ≤ arc_step) and the inner ones at the inner arc's ends (the inner chord). The obstacle is
(TVO ⊕ V_B), computed exactly as the Minkowski sum of two convex polygons by merging edges sorted by
angle (batched argsort).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import MethodConfig, TVOConfig

from . import jit
from .risk import Risk, assess, d1_d2, risk_params
from .selection import _RING_SPEEDS, Reachable, Selection, ring_offsets, select_velocity

__all__ = [
    "Obstacles",
    "AvoidanceResult",
    "tvo_polygons",
    "magnitude_expansion",
    "velocity_range",
    "direction_expansion",
    "vb_polygons",
    "minkowski_sum",
    "half_planes",
    "expanded_obstacles",
    "avoid",
    "Reachable",
    "Selection",
    "select_velocity",
    "MODES",
]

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
    px, py = p_rel[:, 0], p_rel[:, 1]
    d = np.hypot(px, py)
    safe = d > _TINY_RANGE
    if safe.all():
        inv = 1.0 / d
        return px * inv, py * inv, d
    inv = np.where(safe, 1.0 / np.where(safe, d, 1.0), 0.0)
    ux = np.where(safe, px * inv, 1.0)
    uy = py * inv
    return ux, uy, d


def _as_xy(z):
    """(N, K) complex -> (N, K, 2) float view (x north = real, y east = imaginary)."""
    return z.view(np.float64).reshape(z.shape + (2,))


def _as_complex(poly):
    """(N, K, 2) float -> (N, K) complex (a view when contiguous)."""
    poly = np.ascontiguousarray(poly, dtype=float)
    return poly.view(np.complex128)[..., 0]


def _tvo_complex(p_rel, radius_sum, kappa, cap):
    """tvo_polygons as (N, 4 + CAP_SEGMENTS) complex vertices."""
    ux, uy, d = _frame(p_rel)
    n = d.shape[0]
    far = d > _TINY_RANGE
    if far.all():
        sin_l = np.minimum(radius_sum / d, 1.0)
    else:
        sin_l = np.where(far, np.minimum(radius_sum / np.where(far, d, 1.0), 1.0), 1.0)
    cos_l = np.sqrt(np.maximum(1.0 - sin_l * sin_l, 0.0))
    lam = np.arcsin(sin_l)
    chord_r = np.sqrt(np.maximum(d * d - radius_sum * radius_sum, 0.0)) / kappa  # |T±|/κ
    step = (2.0 / CAP_SEGMENTS) * lam
    cap_r = np.maximum(cap, 2.0 * chord_r) / np.cos(0.5 * step)
    # a chord too short to have an accurate direction is dropped (apex kept: the polygon only grows)
    chord_r[chord_r < _REL_EDGE * cap_r] = 0.0
    k = CAP_SEGMENTS + 3
    ang = step[:, None] * _arange(CAP_SEGMENTS + 1) - lam[:, None]  # (N, S+1) about p̂
    ca, sa, radii = np.empty((n, k)), np.empty((n, k)), np.empty((n, k))
    ca[:, 1:-1] = np.cos(ang)
    sa[:, 1:-1] = np.sin(ang)
    ca[:, 0] = ca[:, -1] = cos_l
    sa[:, -1] = sin_l
    sa[:, 0] = -sin_l
    radii[:, 1:-1] = cap_r[:, None]
    radii[:, 0] = radii[:, -1] = chord_r
    # rotate (ca, sa) from the p̂ frame to NED: p̂ = (ux, uy), n̂ = (−uy, ux)
    ux, uy = ux[:, None], uy[:, None]
    z = np.empty((n, k), dtype=np.complex128)
    z.real = radii * (ca * ux - sa * uy)
    z.imag = radii * (ca * uy + sa * ux)
    return z


def tvo_polygons(p_rel, radius_sum, kappa, cap):
    """Eqs 9-11 with Fig 3a's chord: the truncated cone as a CCW polygon (N, 4 + CAP_SEGMENTS, 2).

    Vertices: chord end T−/κ, far-cap vertices from angle −λ to +λ about p̂ at cap/cos(δ/2), chord
    end T+/κ; λ = asin(R/D) the half cone angle, T± the tangent points at L = sqrt(D² − R²).
    """
    p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
    return _as_xy(_tvo_complex(p_rel, np.asarray(radius_sum, dtype=float), kappa, np.asarray(cap, dtype=float)))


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


def _vb_complex(phi, lo, hi, dphi, steps):
    """vb_polygons as (N, steps + 3) complex vertices, from the reported course φ."""
    n = phi.shape[0]
    delta = dphi / steps
    ang = np.empty((n, steps + 3))
    ang[:, 1:-1] = phi[:, None] + delta[:, None] * _arange(steps + 1)
    ang[:, 0] = phi
    ang[:, -1] = phi + dphi
    radii = np.empty((n, steps + 3))
    radii[:, 1:-1] = (hi / np.cos(0.5 * delta))[:, None]
    radii[:, 0] = lo
    radii[:, -1] = lo
    z = np.empty((n, steps + 3), dtype=np.complex128)
    z.real = radii * np.cos(ang)
    z.imag = radii * np.sin(ang)
    return z


def vb_polygons(v_o, lo, hi, dphi, steps):
    """Convex CCW polygon (N, steps + 3, 2) containing the annular sector V_B (Eqs 13-14).

    [lo∠φ, ρ∠φ, ρ∠(φ+δ), …, ρ∠(φ+Δφ), lo∠(φ+Δφ)] with ρ = hi/cos(δ/2), δ = Δφ/steps.
    """
    v_o = np.asarray(v_o, dtype=float).reshape(-1, 2)
    phi = np.arctan2(v_o[:, 1], v_o[:, 0])
    n = phi.shape[0]
    lo, hi, dphi = (np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (lo, hi, dphi))
    return _as_xy(_vb_complex(phi, lo, hi, dphi, steps))


_ARANGE = {}


def _arange(k):
    """Cached float np.arange(k) (read only)."""
    a = _ARANGE.get(k)
    if a is None:
        a = _ARANGE[k] = np.arange(k, dtype=float)
        a.flags.writeable = False
    return a


def _next(poly):
    """poly[:, k + 1] cyclically (cheaper than np.roll)."""
    return np.concatenate([poly[:, 1:], poly[:, :1]], axis=1)


def _bottom(z):
    """Index per row of the lowest (min y, then min x) vertex of complex rows: where a CCW edge walk starts."""
    y = z.imag
    low = y <= y.min(axis=1, keepdims=True)
    return np.argmin(np.where(low, z.real, np.inf), axis=1)


def _minkowski_complex(a, b):
    """minkowski_sum on (N, Ka), (N, Kb) complex vertex rows."""
    n = a.shape[0]
    rows = np.arange(n)
    start = a[rows, _bottom(a)] + b[rows, _bottom(b)]
    edges = np.concatenate([a[:, 1:], a[:, :1], b[:, 1:], b[:, :1]], axis=1)
    edges[:, : a.shape[1]] -= a
    edges[:, a.shape[1] :] -= b
    ang = np.angle(edges)
    ang[ang < 0.0] += 2.0 * math.pi  # [0, 2π) like np.mod(·, 2π)
    order = np.argsort(ang, axis=1, kind="stable")
    edges = np.take_along_axis(edges, order, axis=1)
    out = np.empty_like(edges)
    out[:, 0] = start
    np.add(start[:, None], np.cumsum(edges[:, :-1], axis=1), out=out[:, 1:])
    return out


def minkowski_sum(a, b):
    """P ⊕ Q of convex CCW polygons, batched: (N, Ka, 2), (N, Kb, 2) -> (N, Ka + Kb, 2) CCW.

    Start at the sum of the two lowest vertices and walk all edges of both sorted by angle in [0, 2π).
    """
    return _as_xy(_minkowski_complex(_as_complex(a), _as_complex(b)))


def _half_planes_complex(z):
    """half_planes on (N, K) complex rows: normals (N, K) complex, offsets (N, K)."""
    e = np.concatenate([z[:, 1:], z[:, :1]], axis=1)
    e -= z
    length = np.abs(e)
    xy = _as_xy(z)
    size = np.abs(xy).max(axis=(1, 2), initial=0.0)[:, None]
    ok = length > np.maximum(_EDGE_EPS, _REL_EDGE * size)  # dropping a tiny edge only grows the polygon
    if ok.all():
        inv = 1.0 / length
    else:
        inv = np.where(ok, 1.0 / np.where(ok, length, 1.0), 0.0)
    e *= -1j
    e *= inv  # (e_y, −e_x)/|e|
    offsets = (e.conj() * z).real
    if not ok.all():
        offsets[~ok] = np.inf
    return e, offsets


def half_planes(poly):
    """Outward unit normals (N, K, 2) and offsets (N, K) of the edges of CCW polygons.

    An edge shorter than 1e-7 of the polygon's extent has no accurate direction; it gets n = 0,
    c = +inf (no constraint): the polygon then extends to its neighbours' lines, never shrinks.
    """
    normals, offsets = _half_planes_complex(_as_complex(poly))
    return _as_xy(normals), offsets


_PARAMS: dict = {}


def tvo_params(cfg: TVOConfig) -> np.ndarray:
    """The kernels' TVO parameter vector of ``cfg`` (jit.P_* slots), cached per config object."""
    hit = _PARAMS.get(id(cfg))
    if hit is None or hit[0] is not cfg:
        k = jit
        prm = np.zeros(17)
        for slot, value in ((k.P_KAPPA, cfg.kappa_s), (k.P_K1, cfg.k1), (k.P_LAMBDA1, cfg.lambda1),
                            (k.P_RHO1, cfg.rho1), (k.P_INCLUDE, float(bool(cfg.include_reported_speed))),
                            (k.P_LAMBDA2, cfg.lambda2), (k.P_K2, cfg.k2), (k.P_B, cfg.b), (k.P_C, cfg.c_mps),
                            (k.P_STEPS, _arc_steps(cfg)), (k.P_MARGIN, cfg.margin_m), (k.P_SECTOR, cfg.sector),
                            (k.P_CAP_SEGMENTS, CAP_SEGMENTS), (k.P_CAP_FACTOR, CAP_FACTOR), (k.P_TINY, _TINY_RANGE),
                            (k.P_REL_EDGE, _REL_EDGE), (k.P_EDGE_EPS, _EDGE_EPS)):
            prm[slot] = value
        hit = _PARAMS[id(cfg)] = (cfg, prm)
    return hit[1]


def expanded_obstacles(
    p_rel, v_o, radius_sum, mu_comp, chi, v_rel_norm, cfg: TVOConfig, u_max, expand=True
) -> Obstacles:
    """Eqs 9-14: TVO_κ ⊕ V_B per target in own-velocity space (``expand=False``: TVO shifted by v_o)."""
    p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
    n = p_rel.shape[0]
    v_o = np.asarray(v_o, dtype=float).reshape(n, 2)
    radius_sum = np.asarray(radius_sum, dtype=float)
    radius_sum = radius_sum.reshape(n) if radius_sum.size == n else np.full(n, float(radius_sum))
    kappa = float(cfg.kappa_s)
    if jit.ENABLED:  # the same construction fused per target (kernels.obstacles_kernel)
        f64 = jit.f64
        if expand:
            mu, chi, vrn = f64(mu_comp, (n,)), f64(chi, (n,)), f64(v_rel_norm, (n,))
        else:
            mu = chi = vrn = np.zeros(n)
        p_rel, v_o, radius_sum = f64(p_rel), f64(v_o), f64(radius_sum)
        verts, normals, offsets, tvo, vb, vb_mag, dphi = jit.kernels().obstacles_kernel(
            p_rel, v_o, radius_sum, mu, chi, vrn, tvo_params(cfg), float(u_max), bool(expand))
        return Obstacles(vertices=verts, counts=np.full(n, verts.shape[1], dtype=np.int64), normals=normals,
                         offsets=offsets, tvo=tvo, vb=vb, vb_mag=vb_mag, delta_phi=dphi, p_rel=p_rel, v_o=v_o,
                         radius_sum=radius_sum.copy(), kappa=kappa)
    vox, voy = v_o[:, 0], v_o[:, 1]
    speed = np.hypot(vox, voy)
    if expand:
        mu = np.asarray(mu_comp, dtype=float).reshape(n)
        lo, hi = velocity_range(speed, mu, cfg)
        dphi = direction_expansion(mu, np.asarray(chi, dtype=float).reshape(n), np.asarray(v_rel_norm).reshape(n), cfg)
        steps = _arc_steps(cfg)
        vb_z = _vb_complex(np.arctan2(voy, vox), lo, hi, dphi, steps)
        vb_max = hi / np.cos(0.5 * dphi / steps)
    else:
        lo = hi = speed
        dphi = np.zeros(n)
        vb_z = (vox + 1j * voy)[:, None]
        vb_max = speed
    cap = CAP_FACTOR * (float(u_max) + vb_max) + radius_sum / kappa
    tvo_z = _tvo_complex(p_rel, radius_sum, kappa, cap)
    verts_z = _minkowski_complex(tvo_z, vb_z) if expand else tvo_z + vb_z
    normals_z, offsets = _half_planes_complex(verts_z)
    vb_mag = np.empty((n, 2))
    vb_mag[:, 0] = lo
    vb_mag[:, 1] = hi
    return Obstacles(
        vertices=_as_xy(verts_z),
        counts=np.full(n, verts_z.shape[1], dtype=np.int64),
        normals=_as_xy(normals_z),
        offsets=offsets,
        tvo=_as_xy(tvo_z),
        vb=_as_xy(vb_z),
        vb_mag=vb_mag,
        delta_phi=dphi,
        p_rel=p_rel,
        v_o=v_o,
        radius_sum=radius_sum.copy(),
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
    if candidate_filter is None and jit.ENABLED:
        res = _avoid_compiled(own_p, own_v, own_psi, r_own, tgt, v_d, method_cfg, u_max, mode)
        if res is not None:
            return res
    own_p = np.asarray(own_p, dtype=float).reshape(2)
    own_v = np.asarray(own_v, dtype=float).reshape(2)
    v_d = np.asarray(v_d, dtype=float).reshape(2)
    own_psi, r_own, u_max = float(own_psi), float(r_own), float(u_max)
    tp = np.asarray(tgt.p, dtype=float).reshape(-1, 2)
    tv = np.asarray(tgt.v, dtype=float).reshape(-1, 2)
    tr = np.asarray(tgt.radius, dtype=float).reshape(-1)
    if not (math.isfinite(own_psi + r_own + u_max) and np.isfinite(np.concatenate([own_p, own_v, v_d, tr])).all()
            and np.isfinite(tp).all() and np.isfinite(tv).all()):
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


def _avoid_compiled(own_p, own_v, own_psi, r_own, tgt, v_d, method_cfg: MethodConfig, u_max, mode):
    """avoid() without a candidate filter in one compiled call (kernels.avoid_kernel); None on bad input.

    The numpy path then reports the bad input with its error message.
    """
    f64 = jit.f64
    own_psi, r_own, u_max = float(own_psi), float(r_own), float(u_max)
    if u_max < 0.0 or r_own < 0.0:
        return None
    tp = f64(tgt.p).reshape(-1, 2)
    n = tp.shape[0]
    tv, tr = f64(tgt.v, (n, 2)), f64(tgt.radius, (n,))
    tcfg = method_cfg.tvo
    (finite, p_rel, radius_sum, risk, verts, normals, offsets, tvo_, vb, vb_mag, dphi, v_r, active, boxed, n_cand,
     ttc) = jit.kernels().avoid_kernel(f64(own_p, (2,)), f64(own_v, (2,)), f64(v_d, (2,)), own_psi, r_own, u_max, tp, tv,
                                 tr, risk_params(method_cfg.risk), tvo_params(tcfg), mode == "tvo",
                                 ring_offsets(tcfg.sector), _RING_SPEEDS)
    if not finite:
        return None
    risk = Risk(chi=risk[0], dcpa=risk[1], tcpa=risk[2], mu_dcpa=risk[3], mu_tcpa=risk[4], t1=risk[5], t2=risk[6],
                mu_comp=risk[7], v_rel_norm=risk[8])
    obstacles = Obstacles(vertices=verts, counts=np.full(n, verts.shape[1], dtype=np.int64), normals=normals,
                          offsets=offsets, tvo=tvo_, vb=vb, vb_mag=vb_mag, delta_phi=dphi, p_rel=p_rel, v_o=tv,
                          radius_sum=radius_sum, kappa=float(tcfg.kappa_s))
    sel = Selection(v_r=v_r, active=active, boxed_in=bool(boxed), candidates=int(n_cand), ttc=float(ttc))
    return AvoidanceResult(v_r=v_r, selection=sel, risk=risk, obstacles=obstacles)
