"""core/tvo.py + core/selection.py: Eqs 9-15 on hand-worked geometries and the intended behaviour."""

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_method
from companion.core.selection import Reachable, select_velocity, time_to_collision
from companion.core.tvo import (
    Obstacles,
    avoid,
    direction_expansion,
    expanded_obstacles,
    half_planes,
    magnitude_expansion,
    minkowski_sum,
    tvo_polygons,
    velocity_range,
)
from companion.core.types import TargetSet

PAPER = load_method("paper")
DEFAULT = load_method("default")
deg = math.degrees


def course(v):
    return math.atan2(v[1], v[0])


def test_eq12_eq13_magnitude_expansion():
    # |v_o| = 0.5, μ = 1: Δv_o = 1 · 0.5 · (1 − e^−2) = 0.5 · 0.864665 = 0.432332
    # Eq 13: [0.7 · 0.5, 0.35 + 0.432332] = [0.35, 0.782332]
    t = PAPER.tvo
    assert magnitude_expansion(0.5, 1.0, t) == pytest.approx(0.5 * (1 - math.exp(-2)))
    lo, hi = velocity_range(np.array([0.5, 0.5]), np.array([1.0, 0.0]), t)
    np.testing.assert_allclose(lo, [0.35, 0.35])
    np.testing.assert_allclose(hi, [0.782332, 0.35], atol=1e-6)  # μ = 0: V_B = {k1 v_o} (docs/design.md §4)
    # default widens to contain |v_o|: μ = 0 -> [0.35, 0.5]
    lo, hi = velocity_range(np.array([0.5]), np.array([0.0]), DEFAULT.tvo)
    np.testing.assert_allclose([lo[0], hi[0]], [0.35, 0.5])


def test_eq14_direction_expansion():
    t = PAPER.tvo  # Λ2 = 30°, b = 30°, c = 0.2 m/s, k2 = 2
    # |v| = 1 > c, |χ| = 0.1 ≤ b -> Λ2;  |χ| = 1 rad > b -> 0;  |v| = 0.1 ≤ c, μ = 0.5 -> 30°(1 + 2 · 0.5) = 60°
    # |v| ≤ c, μ = 1 -> 90°
    out = direction_expansion(np.array([0.3, 0.3, 0.5, 1.0]), np.array([0.1, 1.0, 2.0, 0.0]),
                              np.array([1.0, 1.0, 0.1, 0.0]), t)
    np.testing.assert_allclose(np.degrees(out), [30.0, 0.0, 60.0, 90.0])


def test_tvo_polygon_chord_and_legs():
    # p = (10, 0), R = 5, κ = 10: λ = asin(5/10) = 30°, L = sqrt(100 − 25) = 8.660
    # chord ends T±/κ = 0.8660 ∠ ±30° = (0.75, ±0.433); chord at x = (D² − R²)/(D κ) = 75/100 = 0.75
    poly = tvo_polygons(np.array([[10.0, 0.0]]), np.array([5.0]), 10.0, np.array([3.0]))
    np.testing.assert_allclose(poly[0, 0], [0.75, -0.4330127], atol=1e-6)
    np.testing.assert_allclose(poly[0, -1], [0.75, 0.4330127], atol=1e-6)
    n, c = half_planes(poly)
    inside = lambda v: bool(np.all(n[0] @ np.asarray(v) < c[0]))  # noqa: E731
    # scaled disc H((1, 0), 0.5): its near point (0.5, 0) is in the exact TVO; the chord drops the cap
    # [0.5, 0.75) (sagitta 0.5 · (1 − 5/10) = 0.25 m/s), as the paper does (Fig 3a)
    assert not inside((0.6, 0.0)) and inside((0.8, 0.0))
    assert inside((1.0, 0.55))  # 28.8° < 30°: inside the cone
    assert not inside((1.0, 0.6))  # 31.0°: outside
    assert inside((2.9, 0.0)) and not inside((3.2, 0.0))  # far cap at ≥ 3 m/s


def test_overlapping_discs_give_the_closing_half_disc():
    # |p| = 3 < R = 5: obstacle = {w : w·p̂ > 0}: closing is forbidden, opening or tangent is free
    obs = expanded_obstacles(np.array([[3.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([5.0]), np.zeros(1),
                             np.zeros(1), np.ones(1), PAPER.tvo, 1.0, expand=False)
    v_o = np.array([0.0, 1.0])
    assert obs.inside(v_o + [0.1, 0.0])[0, 0]
    assert not obs.inside(v_o + [-0.1, 0.0])[0, 0]
    assert not obs.inside(v_o + [0.0, 0.5])[0, 0]
    # p = 0 (centres coincide): p̂ := north
    obs = expanded_obstacles(np.zeros((1, 2)), np.zeros((1, 2)), np.array([5.0]), np.zeros(1), np.zeros(1),
                             np.zeros(1), PAPER.tvo, 1.0)
    assert obs.inside([[0.1, 0.0]])[0, 0] and not obs.inside([[-0.1, 0.0]])[0, 0]


def test_minkowski_sum_of_squares():
    # unit square ⊕ square of side 2 = square of side 3
    a = np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], float)
    b = np.array([[[0, 0], [2, 0], [2, 2], [0, 2]]], float)
    s = minkowski_sum(a, b)[0]
    assert s.shape == (8, 2)
    np.testing.assert_allclose(s.min(axis=0), [0, 0])
    np.testing.assert_allclose(s.max(axis=0), [3, 3])
    area = 0.5 * np.sum(s[:, 0] * np.roll(s[:, 1], -1) - np.roll(s[:, 0], -1) * s[:, 1])
    assert area == pytest.approx(9.0)


def test_vo_obstacle_is_tvo_shifted_by_v_o():
    p, v_o, r = np.array([[10.0, 0.0]]), np.array([[0.0, -0.3]]), np.array([5.0])
    obs = expanded_obstacles(p, v_o, r, np.ones(1), np.zeros(1), np.ones(1), PAPER.tvo, 1.0, expand=False)
    np.testing.assert_allclose(obs.vertices, obs.tvo + v_o[:, None, :])
    assert obs.delta_phi[0] == 0.0


def test_expanded_contains_vo_obstacle_when_vb_contains_v_o():
    # default.toml keeps v_o in V_B, so TVO ⊕ V_B ⊇ TVO + v_o
    p, v_o, r = np.array([[300.0, 40.0]]), np.array([[-6.0, 1.0]]), np.array([20.0])
    plain = expanded_obstacles(p, v_o, r, np.ones(1), np.zeros(1), np.ones(1), DEFAULT.tvo, 3.0, expand=False)
    big = expanded_obstacles(p, v_o, r, np.full(1, 0.6), np.zeros(1), np.full(1, 7.0), DEFAULT.tvo, 3.0)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-12, 12, (4000, 2))
    assert np.all(big.inside(pts)[plain.inside(pts)[:, 0], 0])


# ----------------------------------------------------------------------------- selection, unit level


def _custom(polys, p_rel=None, v_o=None, radius=None):
    """Obstacles from explicit CCW polygons (for selection unit tests)."""
    verts = np.asarray(polys, float)
    n = verts.shape[0]
    nn, cc = half_planes(verts)
    return Obstacles(vertices=verts, counts=np.full(n, verts.shape[1]), normals=nn, offsets=cc, tvo=verts,
                     vb=np.zeros((n, 1, 2)), vb_mag=np.zeros((n, 2)), delta_phi=np.zeros(n),
                     p_rel=np.full((n, 2), 100.0) if p_rel is None else np.asarray(p_rel, float),
                     v_o=np.zeros((n, 2)) if v_o is None else np.asarray(v_o, float),
                     radius_sum=np.ones(n) if radius is None else np.asarray(radius, float), kappa=10.0)


def rect(x0, x1, y0, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


FULL = Reachable(u_max=10.0, heading=0.0, sector_half_width=math.pi)


def test_free_v_d_is_returned_exactly():
    obs = _custom([rect(2, 3, 2, 3)])
    v_d = np.array([0.3, -0.7])
    s = select_velocity(v_d, obs, FULL)
    assert np.array_equal(s.v_r, v_d) and not s.boxed_in and not s.active[0] and s.candidates == 1


def test_projection_onto_nearest_edge():
    # v_d = (0, 0.2) inside [−1, 1] × [−1, 1]... nearest edge y = 1 at 0.8, x = ±1 at 1.0, y = −1 at 1.2
    obs = _custom([rect(-1, 1, -1, 1)])
    s = select_velocity(np.array([0.0, 0.2]), obs, FULL)
    np.testing.assert_allclose(s.v_r, [0.0, 1.0], atol=1e-6)
    assert s.active[0] and not s.boxed_in


def test_pairwise_edge_intersection_is_a_candidate():
    # A = [−5, 0.5] × [−5, 5], B = [−5, 5] × [−5, 0.5]; v_d = 0 in both. Free: x ≥ 0.5 and y ≥ 0.5 (or
    # beyond ±5). Projections (0.5, 0) ∈ B and (0, 0.5) ∈ A are not free; the corner (0.5, 0.5) at
    # distance 0.7071 is the intersection of A's right and B's top edge.
    obs = _custom([rect(-5, 0.5, -5, 5), rect(-5, 5, -5, 0.5)])
    s = select_velocity(np.zeros(2), obs, FULL)
    np.testing.assert_allclose(s.v_r, [0.5, 0.5], atol=1e-6)
    assert s.active.tolist() == [True, True]


def test_reachable_sector_and_top_speed():
    # obstacle [−1, 4] × [−3, 1] around v_d = (1, 0); reachable: |v| ≤ 2, course within ±90° of north.
    # Free reachable points: y ≥ 1 (nearest (1, 1), distance 1) — the x < −1 side is out of the sector.
    obs = _custom([rect(-1, 4, -3, 1)])
    s = select_velocity(np.array([1.0, 0.0]), obs, Reachable(2.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(s.v_r, [1.0, 1.0], atol=1e-6)
    # v_d beyond top speed but free: projected onto the circle
    s = select_velocity(np.array([0.0, -3.0]), _custom([rect(5, 6, 5, 6)]), Reachable(2.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(s.v_r, [0.0, -2.0], atol=1e-6)
    # v_d astern (outside ±90°): nearest reachable point on the sector edge
    s = select_velocity(np.array([-1.0, 0.5]), _custom([rect(5, 6, 5, 6)]), Reachable(2.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(s.v_r, [0.0, 0.5], atol=1e-6)


def test_circle_intersection_candidate():
    # reachable disc |v| ≤ 1 (full), obstacle x ∈ [−5, 0.6]; v_d = (0, 0); free reachable: x ≥ 0.6
    # nearest (0.6, 0): projection. Add a second obstacle y ∈ [−5, 0.9] for x ≥ 0 -> free must have
    # x ≥ 0.6 and y ≥ 0.9 and |v| ≤ 1: none (0.6² + 0.9² = 1.17 > 1) -> boxed in.
    obs = _custom([rect(-5, 0.6, -5, 5), rect(0, 5, -5, 0.9)])
    s = select_velocity(np.zeros(2), obs, Reachable(1.0, 0.0, math.pi))
    assert s.boxed_in
    # with y-limit 0.7: free corner region x ≥ 0.6, y ≥ 0.7, |v| ≤ 1 is non-empty; nearest is (0.6, 0.7)
    obs = _custom([rect(-5, 0.6, -5, 5), rect(0, 5, -5, 0.7)])
    s = select_velocity(np.zeros(2), obs, Reachable(1.0, 0.0, math.pi))
    np.testing.assert_allclose(s.v_r, [0.6, 0.7], atol=1e-6)
    # with the disc at 0.8 only the circle crossings remain: x ≥ 0.6, y ≥ 0.5, |v| ≤ 0.8 -> (0.6, 0.529)
    obs = _custom([rect(-5, 0.6, -5, 5), rect(0, 5, -5, 0.5)])
    s = select_velocity(np.array([0.0, 0.0]), obs, Reachable(0.8, 0.0, math.pi))
    np.testing.assert_allclose(s.v_r, [0.6, 0.5], atol=1e-6)


def test_boxed_in_takes_max_time_to_collision():
    # one target 10 m north, R = 2, not moving; obstacle covers the whole reachable disc (|v| ≤ 1)
    obs = _custom([rect(-5, 5, -5, 5)], p_rel=[[10.0, 0.0]], v_o=[[0.0, 0.0]], radius=[2.0])
    s = select_velocity(np.array([1.0, 0.0]), obs, Reachable(1.0, 0.0, math.pi / 2))
    assert s.boxed_in and s.active[0]
    # every velocity not heading at the target never touches it: TTC = inf, nearest such to v_d
    assert math.isinf(s.ttc)
    tt = time_to_collision(s.v_r[None], np.array([[10.0, 0.0]]), np.zeros((1, 2)), np.array([2.0]))
    assert tt[0, 0] >= 1e9
    assert abs(s.v_r[1]) > 0.1


def test_time_to_collision_closed_form():
    # |p − w t| = R with p = (10, 0), w = (1, 0), R = 2 -> t = 8; w = (0, 1) -> never; inside and closing -> 0
    t = time_to_collision(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[10.0, 0.0], [1.0, 0.0]]),
                          np.zeros((2, 2)), np.array([2.0, 2.0]))
    assert t[0, 0] == pytest.approx(8.0)
    assert t[1, 0] >= 1e9
    assert t[0, 1] == 0.0 and t[1, 1] >= 1e9


def test_candidate_filter_is_obeyed():
    # [−1, 1]² around v_d = (0, 0.2): nearest exit is y = 1; forbid y > 0 -> the x = ±1 or y = −1 edges
    obs = _custom([rect(-1, 1, -1, 1)])
    s = select_velocity(np.array([0.0, 0.2]), obs, FULL, candidate_filter=lambda c: c[:, 1] <= 0.0)
    assert s.v_r[1] <= 0.0 and not s.boxed_in
    assert not obs.inside(s.v_r[None])[0, 0]
    # the filter's own boundary (y = 0) is unknown to the selection: the nearest passing exact candidate
    # is the projection on y = −1, (0, −1) at 1.2 (the closer (±1, 0) lies on the filter's edge only)
    assert np.hypot(*(s.v_r - [0.0, 0.2])) == pytest.approx(1.2, abs=1e-6)


def test_far_targets_are_pruned_and_inactive():
    obs = _custom([rect(-1, 1, -1, 1), rect(50, 60, 50, 60)])
    s = select_velocity(np.array([0.0, 0.2]), obs, FULL)
    assert s.active.tolist() == [True, False]


# ----------------------------------------------------------------------------- avoid(): behaviour


def run(cfg, own_v, tgt_p, tgt_v, r_o, u_max, mode="tvo", psi=0.0, v_d=None, r_own=2.0, **kw):
    tg = TargetSet.of(np.arange(len(tgt_p)), tgt_p, tgt_v, r_o)
    own_v = np.asarray(own_v, float)
    return avoid(np.zeros(2), own_v, psi, r_own, tg, own_v if v_d is None else v_d, cfg, u_max, mode, **kw)


def test_head_on_turns_to_starboard_paper():
    # paper scale: own 0.5 m/s north, target 15 m ahead at 0.5 m/s south; collision in (15 − 4.5)/1 = 10.5 s < κ
    for mode in ("tvo", "vo"):
        res = run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8, mode)
        assert not res.selection.boxed_in and res.selection.active[0]
        if mode == "tvo":
            # Eq 14 (|χ| = 0 ≤ b): V_B turns clockwise by Λ2 = 30°, so the port side is blocked further
            assert res.obstacles.delta_phi[0] == pytest.approx(math.radians(30))
            assert course(res.v_r) > 0.0, deg(course(res.v_r))  # starboard = clockwise = ψ_c > ψ_d


def test_fast_ship_head_on_default_is_free_and_starboard():
    # 3 m/s USV (r 1.5 m) vs a 10 m/s ship (r_o 10 m) head-on 500 m ahead: R = 1.5 + 10 + 5 = 16.5,
    # relative speed 12 m/s -> contact in (500 − 16.5)/12 = 40 s < κ = 60 s. Relative velocities reach
    # 3 + 17 = 20 m/s, so the far cap must lie beyond that (docs/design.md §4) or this obstacle vanishes.
    res = run(DEFAULT, [2.0, 0.0], [[500.0, 0.0]], [[-10.0, 0.0]], 10.0, 3.0, r_own=1.5)
    sel = res.selection
    assert not sel.boxed_in and sel.active[0]
    assert course(res.v_r) > 0.0
    assert np.hypot(*res.v_r) <= 3.0 + 1e-9
    # the reported-motion closest approach clears R
    w = res.v_r - np.array([-10.0, 0.0])
    p = np.array([500.0, 0.0])
    t = max(p @ w / (w @ w), 0.0)
    assert np.hypot(*(p - w * t)) >= 16.5 - 1e-6
    # without the far cap fix the desired velocity (2, 0) would be "free": here it is not
    assert res.obstacles.inside(np.array([[2.0, 0.0]]))[0, 0]


def test_crossing_from_starboard_slow_usv_passes_astern():
    # give-way: target crosses from starboard (east) to port at 0.5 m/s; own 0.3 m/s north, both reach
    # (5.4, 0) at t = 18 s. Eq 12 stretches V_B along the target's course (|v'| up to 0.78 m/s), so the
    # bow crossing is blocked and v_R slows / turns to pass astern.
    t_c = 18.0
    res = run(PAPER, [0.3, 0.0], [[0.3 * t_c, 0.5 * t_c]], [[0.0, -0.5]], 2.0, 0.6)
    sel = res.selection
    assert not sel.boxed_in and sel.active[0]
    p, v_o = np.array([0.3 * t_c, 0.5 * t_c]), np.array([0.0, -0.5])
    w = res.v_r - v_o
    t = max(p @ w / (w @ w), 0.0)
    own_minus_tgt = -(p - w * t)  # own position relative to the target at closest approach
    assert own_minus_tgt @ v_o < 0.0  # behind the target's bow: astern
    assert np.hypot(*own_minus_tgt) >= 4.5 - 1e-6
    # and the chosen velocity never aims ahead of the target: v_R is not to port of the desired course
    assert res.v_r[1] >= -1e-9


def test_opening_target_leaves_v_d():
    # target astern moving away
    res = run(PAPER, [0.5, 0.0], [[-10.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8)
    assert np.array_equal(res.v_r, np.array([0.5, 0.0]))
    assert not res.selection.active[0] and res.risk.tcpa[0] <= 0.0


def test_vo_colregs_filter_passed_through():
    # the filter forbids port courses: head-on answer must be starboard even for the symmetric vo obstacle
    res = run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8, "vo-colregs",
              candidate_filter=lambda c: c[:, 1] >= 0.0)
    assert res.v_r[1] >= 0.0 and not res.selection.boxed_in


def test_avoid_rejects_nan_and_bad_mode():
    with pytest.raises(ValueError):
        run(PAPER, [0.5, float("nan")], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8)
    with pytest.raises(ValueError):
        run(PAPER, [0.5, 0.0], [[15.0, float("nan")]], [[-0.5, 0.0]], 2.0, 0.8)
    with pytest.raises(ValueError):
        run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], float("inf"), 0.8)
    with pytest.raises(ValueError):
        run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8, v_d=np.array([np.nan, 0.0]))
    with pytest.raises(ValueError):
        run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.8, mode="rvo")


def test_degenerate_inputs_do_not_crash():
    tg0 = TargetSet.empty()
    r = avoid(np.zeros(2), np.array([0.5, 0.0]), 0.0, 2.0, tg0, np.array([0.5, 0.0]), PAPER, 0.8)
    assert np.array_equal(r.v_r, [0.5, 0.0]) and r.selection.active.shape == (0,)
    cases = [
        ([0.5, 0.0], [[10.0, 0.0]], [[0.5, 0.0]]),  # zero relative speed
        ([0.0, 0.0], [[10.0, 0.0]], [[0.0, 0.0]]),  # both stopped, zero target speed
        ([0.5, 0.0], [[2.0, 1.0]], [[-0.5, 0.0]]),  # overlapping discs
        ([0.5, 0.0], [[0.0, 0.0]], [[0.0, 0.0]]),  # same position
        ([0.0, 0.0], [[8.0, 0.0]], [[-0.2, 0.0]]),  # own stopped
    ]
    for mode in ("tvo", "vo"):
        for own_v, p, v in cases:
            res = run(PAPER, own_v, p, v, 2.0, 0.8, mode, v_d=np.array([0.5, 0.0]))
            assert np.all(np.isfinite(res.v_r)) and np.hypot(*res.v_r) <= 0.8 + 1e-6
            for f in dataclasses.fields(res.risk):
                assert np.all(np.isfinite(getattr(res.risk, f.name)))
    # u_max = 0: only v = 0 is reachable
    res = run(PAPER, [0.5, 0.0], [[15.0, 0.0]], [[-0.5, 0.0]], 2.0, 0.0)
    assert np.allclose(res.v_r, 0.0)


def test_overlap_answer_opens_the_range():
    # discs already overlap (|p| = 3 < R = 4.5): v_R must not close the range
    res = run(PAPER, [0.5, 0.0], [[3.0, 0.0]], [[0.0, 0.0]], 2.0, 0.8)
    assert not res.selection.boxed_in
    assert res.v_r @ np.array([3.0, 0.0]) <= 1e-6


def test_bench_main_prints_json(capsys):
    """companion/bench.py times Pipeline.decide and the bare selection (timings are never asserted: docs/design.md §9)."""
    import json

    from companion import bench

    assert bench.main(["--json", "--ticks", "12", "--sizes", "1", "10"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"decide", "control"}
    assert [(r["targets"], r["scene"]) for r in out["decide"]] == [(1, "close"), (1, "far"), (10, "close"), (10, "far")]
    for r in out["decide"]:
        assert {"median_us", "p99_us", "us_per_target", "candidates", "selection"} <= set(r)
        # the close scenes do reach close quarters (the transition check runs), the far ones do not
        assert (r["close_quarters_frac"] > 0.5) == (r["scene"] == "close"), r
    assert isinstance(out["control"], dict)
