"""One tick of the whole pipeline: rates, diagnostics, baselines and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_boat, load_method
from companion.core.guidance import Route
from companion.core.pipeline import Pipeline
from companion.core.types import OwnState, TargetSet

METHOD = load_method("paper")
BOAT = load_boat("paper_usv")
US = 1_000_000


def _route():
    return Route(np.array([[0.0, 0.0], [0.0, 200.0]]))  # due east


def _own(t_us, x=0.0, y=0.0, psi=math.pi / 2, speed=0.5):
    return OwnState(t_us=t_us, x=x, y=y, vn=speed * math.cos(psi), ve=speed * math.sin(psi), psi=psi, r=0.0,
                    pos_t_us=t_us, att_t_us=t_us)


def _head_on(dist=14.0, speed=0.3):
    return TargetSet.of([257000001], [[0.0, dist]], [[0.0, -speed]], [2.0])


def test_free_route_commands_the_guidance_velocity():
    pipe = Pipeline(METHOD, BOAT, _route())
    tick = pipe.step(_own(0), TargetSet.empty())
    d = tick.diagnostics
    assert d.avoidance_ran and not d.boxed_in
    assert tick.u_c == pytest.approx(METHOD.guidance.u_d_mps)
    assert tick.psi_c == pytest.approx(math.pi / 2, abs=1e-6)
    assert d.v_r == pytest.approx(d.v_d)
    assert -1.0 <= tick.command.left <= 1.0 and -1.0 <= tick.command.right <= 1.0


def test_head_on_target_gives_a_starboard_decision_with_diagnostics():
    pipe = Pipeline(METHOD, BOAT, _route())
    tick = pipe.step(_own(0), _head_on())
    d = tick.diagnostics
    assert d.target_ids.tolist() == [257000001]
    assert d.mu_comp.shape == (1,) and 0.0 < d.mu_comp[0] <= 1.0
    assert d.tcpa[0] > 0.0 and d.dcpa[0] == pytest.approx(0.0, abs=1e-9)
    assert d.active.tolist() == [True]
    assert d.encounter == ("head_on",)
    # starboard = clockwise = commanded heading larger than the route's 90 deg (east), by a clear margin;
    # slowing alone, or a port turn with slowing, fails
    assert math.pi / 2 + math.radians(5.0) < tick.psi_c < math.pi


def test_avoidance_runs_at_its_own_rate():
    """10 Hz avoidance inside a 100 Hz control loop: decisions are recomputed every 10th tick only."""
    pipe = Pipeline(METHOD, BOAT, _route())
    dt_us = round(METHOD.control.dt_s * US)
    ran = [pipe.step(_own(k * dt_us), _head_on()).diagnostics.avoidance_ran for k in range(30)]
    assert [k for k, r in enumerate(ran) if r] == [0, 10, 20]


def test_avoidance_at_control_rate():
    fast = dataclasses.replace(METHOD, control=dataclasses.replace(METHOD.control, avoidance_rate_hz=100.0))
    pipe = Pipeline(fast, BOAT, _route())
    dt_us = round(fast.control.dt_s * US)
    assert all(pipe.step(_own(k * dt_us), _head_on()).diagnostics.avoidance_ran for k in range(10))


def test_held_decision_between_avoidance_ticks():
    pipe = Pipeline(METHOD, BOAT, _route())
    first = pipe.step(_own(0), _head_on())
    # between avoidance ticks the targets passed are not looked at: the decision is held
    later = pipe.step(_own(10_000), TargetSet.empty())
    assert later.psi_c == first.psi_c and later.u_c == first.u_c
    assert later.diagnostics.target_ids.tolist() == [257000001]


def test_baselines_differ_from_the_method():
    """vo trusts the reported velocity exactly; the paper method expands it (Eqs 12-14)."""
    own = _own(0)
    tgt = TargetSet.of([7], [[3.0, 12.0]], [[0.0, -0.3]], [2.0])
    res = {m: Pipeline(METHOD, BOAT, _route(), mode=m).step(own, tgt) for m in ("tvo", "vo", "vo-colregs")}
    assert res["tvo"].diagnostics.v_r != res["vo"].diagnostics.v_r
    for tick in res.values():
        assert math.isfinite(tick.u_c) and math.isfinite(tick.psi_c)


def test_unknown_mode_is_an_error():
    with pytest.raises(ValueError, match="mode"):
        Pipeline(METHOD, BOAT, _route(), mode="rvo")


def test_nan_own_state_is_rejected():
    pipe = Pipeline(METHOD, BOAT, _route())
    with pytest.raises(ValueError, match="non-finite"):
        pipe.step(dataclasses.replace(_own(0), x=float("nan")), TargetSet.empty())


def test_saturation_is_reported():
    """A full reversal of course asks for more yaw moment than the thrusters give: allocation saturates."""
    route = Route(np.array([[0.0, 0.0], [0.0, -200.0]]))  # due west while heading east
    pipe = Pipeline(METHOD, BOAT, route)
    dt_us = round(METHOD.control.dt_s * US)
    sat = [pipe.step(_own(k * dt_us, speed=0.8), TargetSet.empty()).diagnostics.saturated for k in range(300)]
    assert any(sat)


def test_exit_class_port_starboard_and_under_the_truncation():
    # target 20 m north, stopped, R = 4.5: lambda = asin(0.225) ~ 13 deg
    from types import SimpleNamespace

    from companion.core.pipeline import exit_class

    obs = SimpleNamespace(p_rel=np.array([[20.0, 0.0]]), v_o=np.zeros((1, 2)), radius_sum=np.array([4.5]))
    v = np.array([[0.5, 0.0], [0.5, 0.3], [0.5, -0.3], [0.0, 0.0], [0.5, 0.01]])
    assert exit_class(v, obs)[:, 0].tolist() == [0, 1, -1, 0, 0]
    assert exit_class(v, SimpleNamespace(p_rel=np.zeros((0, 2)), v_o=np.zeros((0, 2)),
                                         radius_sum=np.zeros(0))).shape == (5, 0)


def _from_port(d):
    """Target d m north and d m east of own (heading east), southbound at 0.5 m/s: collision at TCPA = d/0.5 s."""
    return TargetSet.of([42], [[d, d]], [[-0.5, 0.0]], [2.5])


def _d1():
    return BOAT.hull.radius_m + 2.5 + METHOD.risk.d1_extra_m


def _from_port_left(left_s):
    """``_from_port`` placed so that standing on (own at v_d, 0.5 m/s east) reaches d1 in ``left_s`` seconds.

    Closing at 0.5·√2 m/s on the diagonal: time to d1 = TCPA − d1/(0.5·√2) = 2d − √2·d1.
    """
    return _from_port(0.5 * (left_s + math.sqrt(2.0) * _d1()))


def test_time_left_to_act_is_the_earlier_of_tcpa_and_close_quarters():
    from companion.core import colregs

    c = METHOD.colregs
    p, v_own, v_o = np.array([[10.0, 10.0]]), np.array([[0.0, 0.5]]), np.array([[-0.5, 0.0]])
    tcpa = 20.0
    cq = tcpa - math.sqrt(2.0) * _d1()
    assert colregs.time_left_to_act(p, v_own, v_o, _d1(), c)[0] == pytest.approx(cq)
    assert colregs.time_left_to_act(p, v_own, v_o, _d1(), dataclasses.replace(c, t_act_measure="tcpa"))[0] == (
        pytest.approx(tcpa))
    # passing wide of d1: TCPA; already inside d1 and closing: 0; opening: TCPA < 0; no relative motion: inf
    assert colregs.time_left_to_act([[10.0, 30.0]], v_own, v_o, _d1(), c)[0] == pytest.approx(40.0)
    assert colregs.time_left_to_act([[2.0, 2.0]], v_own, v_o, _d1(), c)[0] == 0.0
    assert colregs.time_left_to_act([[-2.0, -2.0]], v_own, v_o, _d1(), c)[0] < 0.0
    assert colregs.time_left_to_act(p, v_o, v_o, _d1(), c)[0] == math.inf


def test_stand_on_keeps_v_d_until_t_act_then_acts():
    """Rule 17: a crossing stand-on target whose obstacle holds v_d is stood on while time left > t_act (docs/design.md §5)."""
    # a danger horizon shorter than the time to contact, so only the t_act rule is exercised here; t_act 15 s so
    # that the plain VO's obstacle (truncated by a chord, R with the margin) already holds v_d while tvo stands on
    method = dataclasses.replace(METHOD, colregs=dataclasses.replace(METHOD.colregs, standon_danger_s=10.0,
                                                                     t_act_s=15.0))
    c = method.colregs
    left0 = c.t_act_s  # estimate + guard above t_act; contact within kappa: the obstacle holds v_d
    for mode, stands_on in (("vo", False), ("tvo", True)):
        pipe = Pipeline(method, BOAT, _route(), mode=mode)
        d = pipe.step(_own(0), _from_port_left(left0)).diagnostics
        assert d.encounter == ("crossing_stand_on",)
        assert d.tcpa[0] == pytest.approx(left0 + math.sqrt(2.0) * _d1())  # TCPA itself is later
        assert (d.v_r == pytest.approx(d.v_d)) is stands_on, mode
        assert d.active.tolist() == [not stands_on]
        if mode == "tvo":
            assert pipe.encounters.standing_on([42]).tolist() == [True]
    # TCPA <= t_act: released (latched), the obstacle moves v_d again
    d = pipe.step(_own(US), _from_port(0.25 * c.t_act_s)).diagnostics
    assert d.active.tolist() == [True] and d.v_r != pytest.approx(d.v_d)
    assert pipe.encounters.open[42].released_by == "t_act"


def test_stand_on_is_abandoned_when_dangerous():
    danger = dataclasses.replace(METHOD, colregs=dataclasses.replace(METHOD.colregs, standon_danger_s=30.0))
    pipe = Pipeline(danger, BOAT, _route())
    d = pipe.step(_own(0), _from_port_left(METHOD.colregs.t_act_s + METHOD.colregs.standon_guard_s)).diagnostics
    assert d.encounter == ("crossing_stand_on",) and d.active.tolist() == [True]
    assert pipe.encounters.open[42].released_by == "danger"


def test_stand_on_releases_at_close_quarters_before_tcpa_reaches_t_act():
    """A slow closing target is at d1 long before its TCPA reaches t_act: own may act by the time left."""
    c = METHOD.colregs
    pipe = Pipeline(METHOD, BOAT, _route())
    d = pipe.step(_own(0), _from_port_left(c.t_act_s - c.standon_guard_s - 1.0)).diagnostics
    assert d.tcpa[0] > c.t_act_s and d.active.tolist() == [True]
    assert pipe.encounters.open[42].released_by == "t_act"
    tcpa_only = dataclasses.replace(METHOD, colregs=dataclasses.replace(c, t_act_measure="tcpa", standon_danger_s=0.0))
    pipe = Pipeline(tcpa_only, BOAT, _route())
    d = pipe.step(_own(0), _from_port_left(c.t_act_s - c.standon_guard_s - 1.0)).diagnostics
    assert pipe.encounters.standing_on([42]).tolist() == [True] and d.v_r == pytest.approx(d.v_d)


def test_stand_on_does_not_stop_avoiding_a_give_way_target():
    """v_d must move for a head-on target anyway: then the stood-on target's obstacle counts as well."""
    pipe = Pipeline(METHOD, BOAT, _route())
    d0 = 0.5 * (METHOD.colregs.t_act_s + METHOD.colregs.standon_guard_s)
    both = TargetSet.of([42, 43], [[d0, d0], [0.0, 14.0]], [[-0.5, 0.0], [0.0, -0.3]], [2.5, 2.0])
    d = pipe.step(_own(0), both).diagnostics
    assert d.encounter == ("crossing_stand_on", "head_on")
    assert d.v_r != pytest.approx(d.v_d) and d.active[1]


def _sector(deg):
    return dataclasses.replace(METHOD, tvo=dataclasses.replace(METHOD.tvo, sector_deg=deg))


def test_stopped_with_the_route_astern_pivots_instead_of_holding_the_heading():
    """±90° sector, v_d dead astern: Eq 15 inside the sector is a crawl; the heading must still come round.

    Holding the heading there (docs/design.md §4 as written) never turns the sector, so own ship stays put."""
    pipe = Pipeline(_sector(90.0), BOAT, _route())
    tick = pipe.step(_own(0, psi=-math.pi / 2, speed=0.0), TargetSet.empty())
    assert tick.u_c < METHOD.tvo.min_heading_speed_mps  # the sector allows only a crawl
    assert tick.psi_c == pytest.approx(math.pi / 2, abs=1e-6)  # ... while turning to the route (east)
    assert abs(tick.command.left - tick.command.right) > 0.1  # differential thrust: a turn on the spot


def test_stopped_with_the_route_ahead_holds_the_heading():
    """v_d inside the sector: a small v_R is a deliberate wait, its meaningless direction is not followed."""
    pipe = Pipeline(_sector(90.0), BOAT, _route())
    # a target crossing ahead from port at 0.4 m/s: Eq 15's answer is a crawl on the route (0.08 m/s)
    tgt = TargetSet.of([257000001], [[6.0, 6.0]], [[-0.4, 0.0]], [2.0])
    tick = pipe.step(_own(0, psi=math.pi / 2 + 0.3, speed=0.1), tgt)
    assert tick.u_c < METHOD.tvo.min_heading_speed_mps
    assert tick.psi_c == pytest.approx(math.pi / 2 + 0.3, abs=1e-9)


def test_whole_disc_sector_takes_the_route_astern_directly():
    pipe = Pipeline(_sector(180.0), BOAT, _route())
    tick = pipe.step(_own(0, psi=-math.pi / 2, speed=0.0), TargetSet.empty())
    assert tick.u_c == pytest.approx(METHOD.guidance.u_d_mps)
    assert tick.psi_c == pytest.approx(math.pi / 2, abs=1e-6)
