"""Property tests of the avoidance geometry with an INDEPENDENT oracle (docs/design.md §9).

The oracle never looks at the polygons: for target velocities v' sampled from the annular sector V_B
(Eqs 13-14: magnitude in [lo, hi], course in [φ_o, φ_o + Δφ]) it computes in closed form the closest
approach of the chosen v_R, |p − (v_R − v') t| over t ∈ [0, T].

Chord tolerance (Fig 3a). The TVO is truncated by the chord between the tangent points of the scaled
disc H(p/κ, R/κ), not by its arc, so velocities in the cap between chord and arc are treated as free
though they touch the disc just before κ. Worked out for D = |p| > R:
  - along any ray, the first contact of a velocity on or before the chord is no earlier than the
    chord midpoint's, κ·D/(D + R) (≥ κ/2): so over [0, κ·D/(D + R)] the distance must stay ≥ R;
  - at t = κ the chord's cap penetrates the disc by at most κ·sagitta = κ·(R/κ)(1 − R/D) = R(1 − R/D):
    so over [0, κ] the distance must stay ≥ R − R(1 − R/D) = R²/D.
Both are exact bounds (only 1e-6 numerical slack), tighter than a fixed chord_tolerance_mps·κ. For
overlapping discs (D ≤ R) the obstacle forbids closing: the range must not decrease below D.
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import load_method
from companion.core.selection import Reachable, select_velocity
from companion.core.tvo import avoid, expanded_obstacles, half_planes, minkowski_sum
from companion.core.types import TargetSet

CFGS = {"paper": load_method("paper"), "default": load_method("default")}
SCALE = {"paper": (0.5, 30.0, 2.0), "default": (3.0, 600.0, 10.0)}  # u_max, range, radius scale
SLACK = 1e-6
SETTINGS = settings(max_examples=200, deadline=None)


def min_distance(p, w, t_end):
    """Closed-form min over t ∈ [0, t_end] of |p − w t| for rows of p, w (M, 2)."""
    ww = np.sum(w * w, axis=-1)
    t = np.clip(np.sum(p * w, axis=-1) / np.where(ww > 0, ww, 1.0), 0.0, t_end)
    d = p - w * t[..., None]
    return np.hypot(d[..., 0], d[..., 1])


def sample_vb(obs, j, rng, n=64):
    """Target velocities from the annular sector V_B of target j (not from its polygon)."""
    lo, hi = obs.vb_mag[j]
    phi = math.atan2(obs.v_o[j, 1], obs.v_o[j, 0])
    r = rng.uniform(lo, hi, n)
    a = phi + rng.uniform(0.0, obs.delta_phi[j], n)
    r[:4] = [lo, hi, lo, hi]
    a[:4] = [phi, phi, phi + obs.delta_phi[j], phi + obs.delta_phi[j]]
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def check_oracle(res, rng, expand):
    obs = res.obstacles
    kappa = obs.kappa
    for j in range(obs.n):
        p, R = obs.p_rel[j], obs.radius_sum[j]
        D = math.hypot(*p)
        vb = sample_vb(obs, j, rng) if expand else obs.v_o[j][None]
        w = res.v_r[None] - vb
        P = np.broadcast_to(p, w.shape)
        if D > R:
            early = min_distance(P, w, kappa * D / (D + R))
            assert early.min() >= R - SLACK * max(1.0, R), (j, early.min(), R, D)
            late = min_distance(P, w, kappa)
            assert late.min() >= R * R / D - SLACK * max(1.0, R), (j, late.min(), R * R / D)
        else:
            # overlapping: the range must not decrease
            assert np.all(w @ p <= SLACK * max(1.0, D)), (j, (w @ p).max())


targets_st = st.lists(
    st.tuples(
        st.floats(0.02, 0.7),  # range as a fraction of the scale
        st.floats(-math.pi, math.pi),  # bearing
        st.floats(0.0, 2.0),  # target speed as a multiple of u_max
        st.floats(-math.pi, math.pi),  # target course (or offset from "towards own ship", scaled by 0.3)
        st.floats(0.3, 1.5),  # radius as a multiple of the radius scale
        st.booleans(),  # heading roughly towards own ship: most examples then need avoidance
    ),
    min_size=1,
    max_size=4,
)


def build(cfg_name, tg_list, own_speed, own_psi, vd_speed, vd_dpsi):
    u_max, rng_scale, rad_scale = SCALE[cfg_name]
    p = np.array([[f * rng_scale * math.cos(b), f * rng_scale * math.sin(b)] for f, b, *_ in tg_list])
    crs = [b + math.pi + 0.3 * c if toward else c for _, b, _, c, _, toward in tg_list]
    v = np.array([[t[2] * u_max * math.cos(c), t[2] * u_max * math.sin(c)] for t, c in zip(tg_list, crs, strict=True)])
    r = np.array([t[4] * rad_scale for t in tg_list])
    tg = TargetSet.of(np.arange(len(tg_list)), p, v, r)
    own_v = own_speed * u_max * np.array([math.cos(own_psi), math.sin(own_psi)])
    psi_d = own_psi + vd_dpsi
    v_d = vd_speed * u_max * np.array([math.cos(psi_d), math.sin(psi_d)])
    return tg, own_v, v_d, u_max


@SETTINGS
@given(
    cfg_name=st.sampled_from(["paper", "default"]),
    mode=st.sampled_from(["tvo", "vo"]),
    tg_list=targets_st,
    own_speed=st.floats(0.0, 1.0),
    own_psi=st.floats(-math.pi, math.pi),
    vd_speed=st.floats(0.0, 1.2),
    vd_dpsi=st.floats(-2.0, 2.0),
    seed=st.integers(0, 2**16),
)
def test_chosen_velocity_clears_every_target_velocity_in_vb(cfg_name, mode, tg_list, own_speed, own_psi, vd_speed, vd_dpsi, seed):
    cfg = CFGS[cfg_name]
    tg, own_v, v_d, u_max = build(cfg_name, tg_list, own_speed, own_psi, vd_speed, vd_dpsi)
    r_own = SCALE[cfg_name][2] * 0.5
    res = avoid(np.zeros(2), own_v, own_psi, r_own, tg, v_d, cfg, u_max, mode)
    sel = res.selection
    assert np.all(np.isfinite(res.v_r))
    assert math.hypot(*res.v_r) <= u_max + 1e-6
    assert sel.active.shape == (len(tg),)
    if sel.boxed_in:
        return
    # reachable: within the course sector about the heading (the selection's tolerance is 1e-6 m/s in
    # distance, so the course of a near-zero velocity is not checked)
    if math.hypot(*res.v_r) > 1e-4:
        dev = (math.atan2(res.v_r[1], res.v_r[0]) - own_psi + math.pi) % (2 * math.pi) - math.pi
        assert abs(dev) <= cfg.tvo.sector + 1e-4
    check_oracle(res, np.random.default_rng(seed), expand=(mode == "tvo"))
    # Eq 15: v_R = v_d whenever v_d is free and reachable (free by the obstacles themselves)
    vd_free = not res.obstacles.inside(v_d[None]).any()
    vd_reach = math.hypot(*v_d) <= u_max and abs(((math.atan2(v_d[1], v_d[0]) - own_psi + math.pi) % (2 * math.pi)) - math.pi) <= cfg.tvo.sector
    if vd_free and vd_reach:
        assert np.array_equal(res.v_r, v_d)
    # and v_R is free of the obstacles it was chosen against
    assert not res.obstacles.inside(res.v_r[None]).any()


@SETTINGS
@given(
    cfg_name=st.sampled_from(["paper", "default"]),
    tg_list=targets_st,
    own_psi=st.floats(-math.pi, math.pi),
    vd_speed=st.floats(0.0, 1.0),
    vd_dpsi=st.floats(-1.4, 1.4),
)
def test_selection_is_the_nearest_free_velocity(cfg_name, tg_list, own_psi, vd_speed, vd_dpsi):
    """No sampled free reachable velocity is nearer to v_d than the chosen one (exact candidates)."""
    cfg = CFGS[cfg_name]
    tg, own_v, v_d, u_max = build(cfg_name, tg_list, 0.6, own_psi, vd_speed, vd_dpsi)
    res = avoid(np.zeros(2), own_v, own_psi, SCALE[cfg_name][2] * 0.5, tg, v_d, cfg, u_max, "tvo")
    r = np.sqrt(np.linspace(0.0, 1.0, 40)) * u_max
    a = own_psi + np.linspace(-cfg.tvo.sector, cfg.tvo.sector, 73)
    grid = (r[:, None, None] * np.stack([np.cos(a), np.sin(a)], axis=-1)[None]).reshape(-1, 2)
    free = ~res.obstacles.inside(grid).any(axis=1)
    if res.selection.boxed_in:  # boxed in only when no reachable velocity is free
        assert not free.any()
        return
    d_best = math.hypot(*(res.v_r - v_d))
    if free.any():
        assert d_best <= np.hypot(*(grid[free] - v_d).T).min() + 1e-6


@SETTINGS
@given(
    lo=st.floats(0.0, 5.0),
    extra=st.floats(0.0, 5.0),
    phi=st.floats(-math.pi, math.pi),
    mu=st.floats(0.0, 1.0),
    chi=st.floats(-math.pi, math.pi),
    vrn=st.floats(0.0, 3.0),
    cfg_name=st.sampled_from(["paper", "default"]),
    seed=st.integers(0, 2**16),
)
def test_vb_polygon_contains_the_annular_sector(lo, extra, phi, mu, chi, vrn, cfg_name, seed):
    cfg = CFGS[cfg_name].tvo
    speed = lo + extra
    v_o = np.array([[speed * math.cos(phi), speed * math.sin(phi)]])
    obs = expanded_obstacles(np.array([[50.0, 0.0]]), v_o, np.array([5.0]), np.array([mu]), np.array([chi]),
                             np.array([vrn]), cfg, 3.0)
    n, c = half_planes(obs.vb)
    pts = sample_vb(obs, 0, np.random.default_rng(seed), 200)
    scale = max(1.0, speed)
    assert np.all((pts @ n[0].T - c[0]).max(axis=1, initial=-np.inf) <= 1e-9 * scale)
    if cfg.include_reported_speed and obs.delta_phi[0] >= 0:
        assert obs.vb_mag[0, 0] <= speed + 1e-12 <= obs.vb_mag[0, 1] + 2e-12


@SETTINGS
@given(
    d=st.floats(0.5, 200.0),
    rr=st.floats(0.5, 30.0),
    brg=st.floats(-math.pi, math.pi),
    v_o=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    mu=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
)
def test_minkowski_sum_contains_all_vertex_sums(d, rr, brg, v_o, mu, seed):
    cfg = CFGS["default"].tvo
    p = np.array([[d * math.cos(brg), d * math.sin(brg)]])
    obs = expanded_obstacles(p, np.array([v_o]), np.array([rr]), np.array([mu]), np.zeros(1), np.ones(1), cfg, 3.0)
    sums = (obs.tvo[0][:, None, :] + obs.vb[0][None, :, :]).reshape(-1, 2)
    scale = max(1.0, np.abs(sums).max())
    viol = (sums @ obs.normals[0].T - obs.offsets[0]).max(axis=1, initial=-np.inf)
    assert np.all(viol <= 1e-9 * scale)
    # convex and counter-clockwise: no right turns
    s = obs.vertices[0]
    e = np.roll(s, -1, axis=0) - s
    turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    assert np.all(turn >= -1e-9 * scale * scale)
    assert minkowski_sum(obs.tvo, obs.vb).shape == obs.vertices.shape


@SETTINGS
@given(
    speed=st.floats(0.0, 1.0),
    psi=st.floats(-math.pi, math.pi),
    d=st.floats(0.0, 6.0),
    brg=st.floats(-math.pi, math.pi),
    tspeed=st.floats(0.0, 1.0),
    same_v=st.booleans(),
)
def test_degenerate_geometry_never_crashes(speed, psi, d, brg, tspeed, same_v):
    """Overlapping discs, zero relative speed, zero target speed: a finite, reachable answer."""
    cfg = CFGS["paper"]
    own_v = speed * np.array([math.cos(psi), math.sin(psi)])
    tv = own_v.copy() if same_v else tspeed * np.array([math.cos(brg), math.sin(brg)])
    tg = TargetSet.of([1], [[d * math.cos(brg), d * math.sin(brg)]], [tv], [2.0])
    res = avoid(np.zeros(2), own_v, psi, 2.0, tg, own_v, cfg, 1.0, "tvo")
    assert np.all(np.isfinite(res.v_r)) and math.hypot(*res.v_r) <= 1.0 + 1e-6
    if d < 4.5 and not res.selection.boxed_in:  # overlapping: must not close the range
        assert res.v_r @ tg.p[0] - tv @ tg.p[0] <= 1e-6 * max(d, 1.0)


def test_reachable_sector_wider_than_half_disc():
    """sector > 90° (non-convex reachable set) still gives reachable answers."""
    from tests.test_tvo import _custom, rect  # noqa: PLC0415

    obs = _custom([rect(-0.5, 5, -5, 5)])
    s = select_velocity(np.array([1.0, 0.0]), obs, Reachable(2.0, 0.0, math.radians(135)))
    assert s.v_r[0] <= -0.5 + 1e-6 and not s.boxed_in
    ang = math.degrees(math.atan2(s.v_r[1], s.v_r[0]))
    assert abs(ang) <= 135 + 1e-3
