"""LOS guidance (Eqs 20-22): values worked by hand, leg switching, done, loop routes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_method
from companion.core.guidance import LOSGuidance, Route, circle_route

CFG = load_method("paper").guidance  # lookahead 8 m, u_d 0.5 m/s, acceptance 2 m


def test_cross_track_sign_and_eq20_north_leg():
    g = LOSGuidance(Route([[0, 0], [100, 0]]), CFG)
    out = g.step([10.0, 5.0])  # 5 m east of a north-going leg: starboard
    assert out.cross_track == pytest.approx(5.0)
    # Eq 20: psi_d = 0 - atan(5/8) = -0.558599 rad (-32.005 deg): steer to port, back to the path
    assert out.psi_d == pytest.approx(-math.atan(5 / 8)) and out.psi_d == pytest.approx(-0.5585993153)
    # Eq 21
    assert out.v_d == pytest.approx([0.5 * math.cos(out.psi_d), 0.5 * math.sin(out.psi_d)])
    assert out.u_d == 0.5 and out.leg == 0 and not out.done
    assert out.theta == pytest.approx(0.1)
    out = g.step([20.0, -5.0])  # port of the path
    assert out.cross_track == pytest.approx(-5.0) and out.psi_d == pytest.approx(math.atan(5 / 8))


def test_eq20_east_and_south_west_legs():
    g = LOSGuidance(Route([[0, 0], [0, 100]]), CFG)
    out = g.step([5.0, 10.0])  # north of an east-going leg = port side
    assert out.cross_track == pytest.approx(-5.0)
    assert out.psi_d == pytest.approx(math.pi / 2 + math.atan(5 / 8))
    # south-going leg, boat 3 m west of it (= starboard when facing south), psi_d wrapped to (-pi, pi]
    g = LOSGuidance(Route([[0, 0], [-100, 0]]), CFG)
    out = g.step([-10.0, -3.0])
    assert out.cross_track == pytest.approx(3.0)
    assert out.psi_d == pytest.approx(math.pi - math.atan(3 / 8))
    out = g.step([-10.0, 3.0])  # east of a south-going leg = port: psi_d = pi + atan(3/8) wraps negative
    assert out.psi_d == pytest.approx(-math.pi + math.atan(3 / 8))


def test_leg_switching_along_track_and_acceptance_radius():
    route = Route([[0, 0], [100, 0], [100, 100]])
    g = LOSGuidance(route, CFG)
    assert g.step([97.0, 0.0]).leg == 0  # 3 m short, outside 2 m acceptance
    out = g.step([99.0, -1.0])  # within 2 m of the waypoint; 1 m south of the east-going leg 1 = starboard
    assert out.leg == 1 and out.cross_track == pytest.approx(1.0)
    assert out.psi_d == pytest.approx(math.pi / 2 - math.atan(1 / 8))
    assert out.theta == pytest.approx(1.0)  # along-track -1 m on leg 1 clips to the leg start
    g = LOSGuidance(route, CFG)
    out = g.step([105.0, 30.0])  # overshot the end of leg 0 far outside the radius: along-track passes it
    assert out.leg == 1 and out.theta == pytest.approx(1.3) and out.cross_track == pytest.approx(-5.0)  # port


def test_done_at_last_waypoint_is_sticky():
    g = LOSGuidance(Route([[0, 0], [100, 0], [100, 100]]), CFG)
    g.step([100.0, 10.0])
    out = g.step([100.5, 98.5])
    assert out.done and out.u_d == 0.0 and out.v_d.tolist() == [0.0, 0.0]
    assert out.theta == 2.0 and out.leg == 1  # theta = j at the final waypoint
    out = g.step([150.0, 50.0])
    assert out.done and out.u_d == 0.0
    g.reset()
    assert not g.step([0.0, 0.0]).done


def test_loop_route_wraps():
    square = [[0, 0], [50, 0], [50, 50], [0, 50]]
    r = Route(square, loop=True)
    assert r.n_legs == 4 and r.lengths.tolist() == [50.0] * 4
    g = LOSGuidance(r, CFG, leg=3)  # closing leg (0,50) -> (0,0), heading west
    out = g.step([0.5, 10.0])  # north of a west-going leg = starboard
    assert out.leg == 3 and out.cross_track == pytest.approx(0.5)
    assert out.psi_d == pytest.approx(-math.pi / 2 - math.atan(0.5 / 8))
    out = g.step([1.0, 0.5])  # at the first waypoint: back to leg 0, never done
    assert out.leg == 0 and not out.done and out.u_d == CFG.u_d_mps and out.theta < 1.0
    # a closed list (first point repeated) is accepted for a loop
    assert Route([*square, [0, 0]], loop=True).n_legs == 4


def test_circle_route_direction_and_closed_loop_following():
    center = np.array([10.0, -20.0])
    r = circle_route(center, 20.0, 36, anticlockwise=True)
    assert r.loop and r.n_legs == 36
    assert np.allclose(np.hypot(*(r.waypoints - center).T), 20.0)
    assert r.waypoints[0] == pytest.approx(center + [20.0, 0.0])
    assert np.sin(r.headings[0]) < 0  # from the north point anticlockwise = heading west
    assert np.all(np.diff(np.unwrap(r.headings)) < 0)  # heading keeps decreasing
    rc = circle_route(center, 20.0, 36, anticlockwise=False)
    assert np.all(np.diff(np.unwrap(rc.headings)) > 0)
    # a point boat that follows v_d exactly converges to the circle and goes round it
    g = LOSGuidance(r, CFG)
    p = center + np.array([0.0, 30.0])
    dt = 0.2
    dist, legs = [], set()
    for _ in range(int(400 / dt)):
        out = g.step(p)
        p = p + out.v_d * dt
        dist.append(np.hypot(*(p - center)) - 20.0)
        legs.add(out.leg)
    # 3.5 m legs with a 2 m acceptance radius cut each corner a little: within 1 m of the circle
    assert np.max(np.abs(dist[-500:])) < 1.0
    assert len(legs) == 36  # 400 s at 0.5 m/s is 1.6 laps of 126 m


def test_straight_leg_convergence_from_offset():
    g = LOSGuidance(Route([[0, 0], [200, 0]]), dataclasses.replace(CFG, u_d_mps=1.0))
    p = np.array([0.0, 20.0])
    for _ in range(1500):
        out = g.step(p)
        p = p + out.v_d * 0.1
    assert abs(out.cross_track) < 0.05 and out.psi_d == pytest.approx(0.0, abs=0.01)


def test_validation_errors():
    with pytest.raises(ValueError, match="at least 2"):
        Route([[0, 0]])
    with pytest.raises(ValueError, match="finite"):
        Route([[0, 0], [np.nan, 1]])
    with pytest.raises(ValueError, match="zero length"):
        Route([[0, 0], [10, 0], [10, 0]])
    with pytest.raises(ValueError, match=r"\(W, 2\)"):
        Route([0, 1, 2])
    with pytest.raises(ValueError):
        circle_route([0, 0], 0.0, 10)
    with pytest.raises(ValueError):
        circle_route([0, 0], 5.0, 2)
    g = LOSGuidance(Route([[0, 0], [10, 0]]), CFG)
    with pytest.raises(ValueError, match="finite"):
        g.step([np.nan, 0.0])
    with pytest.raises(ValueError):
        LOSGuidance(Route([[0, 0], [10, 0]]), CFG, leg=1)
