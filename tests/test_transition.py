"""The transition check: own ship's turn to a candidate velocity, against nearby targets (core/transition.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import load_boat
from companion.core.transition import TransitionCheck, heading_swept, transition_paths

LIMITS = load_boat("paper_usv").limits  # r_max 0.25 rad/s, yaw acc 0.08 rad/s^2, surge acc 0.3 m/s^2


def _v(speed, deg):
    return speed * np.array([[math.cos(math.radians(deg)), math.sin(math.radians(deg))]])


def test_heading_swept_ramps_then_turns_at_the_rate_limit_and_stops_at_the_course():
    a, r = LIMITS.max_yaw_acc_rps2, LIMITS.max_yaw_rate_rps
    t_ramp = r / a
    assert heading_swept(0.5 * t_ramp, 10.0, LIMITS) == pytest.approx(0.5 * a * (0.5 * t_ramp) ** 2)
    assert heading_swept(t_ramp + 2.0, 10.0, LIMITS) == pytest.approx(0.5 * r * t_ramp + 2.0 * r)
    assert heading_swept(100.0, 1.0, LIMITS) == pytest.approx(1.0)


def test_no_turn_at_the_same_speed_is_the_straight_line():
    c = _v(0.4, 30.0)
    q, t = transition_paths(math.radians(30.0), 0.4, c, LIMITS, 0.15, 0.25, 5.0)
    assert q.shape == (1, 20, 2) and t[-1] == pytest.approx(5.0)
    assert q[0] == pytest.approx(t[:, None] * c[0])


def test_a_turn_first_carries_own_ship_on_along_its_heading():
    q, _ = transition_paths(0.0, 0.5, _v(0.5, 90.0), LIMITS, 0.15, 0.25, 2.0)
    assert q[0, -1, 0] > 0.9 and q[0, -1, 1] < 0.2  # still mostly north after 2 s of a 90 deg turn to east
    # below the heading speed the heading is held: the way there is along the current heading
    q, _ = transition_paths(0.0, 0.5, _v(0.1, 90.0), LIMITS, 0.15, 0.25, 2.0)
    assert np.all(np.abs(q[0, :, 1]) < 1e-12)


def test_a_turn_across_a_close_target_is_rejected_though_the_velocity_itself_clears_it():
    """The star's collision (seed 0, ~2114 s): own at 103 deg, 0.3 m/s, the target 8.3 m off on its port bow."""
    psi0, u0 = math.radians(103.0), 0.30
    p = 8.3 * np.array([[math.cos(math.radians(63.0)), math.sin(math.radians(63.0))]])
    v_o = _v(0.42, 162.0)
    radius = np.array([7.0])
    allowed = TransitionCheck(p, v_o, radius, psi0, u0, LIMITS, 0.15, 0.25, 20.0)
    back_to_route = _v(0.5, 20.0)
    # taken at once it would pass 7.2 m off (outside R = 7): the obstacle allows it ...
    t = 0.25 * np.arange(1, 81)
    straight = p[0] + t[:, None] * (v_o[0] - back_to_route[0])
    assert np.min(np.hypot(straight[:, 0], straight[:, 1])) > radius[0]
    # ... but the 83 deg turn there sweeps across the target's bow
    assert not allowed(back_to_route)[0]
    # a target far away does not constrain any way there
    far = TransitionCheck(p * 20.0, v_o, radius, psi0, u0, LIMITS, 0.15, 0.25, 20.0)
    assert far(np.vstack([back_to_route, _v(0.5, 180.0), _v(0.0, 0.0)])).all()


def test_keeping_the_current_velocity_is_judged_as_the_obstacle_judged_it():
    """No transition, nothing to add: the current velocity passes even on a collision course (the obstacle's call,
    chord and all); the check only adds what the way there adds."""
    p = np.array([[10.0, 0.0]])
    check = TransitionCheck(p, np.zeros((1, 2)), np.array([5.0]), 0.0, 0.5, LIMITS, 0.15, 0.25, 20.0)
    assert check(_v(0.5, 0.0))[0] and check.blocking(_v(0.5, 0.0)).tolist() == [[False]]


def test_reach_blocks_waiting_beside_a_close_target_and_keeps_an_escape():
    """The star's remaining collision (seed 2, ~2710 s): own stopped, the target passing 2 m off its
    port quarter at 0.6 m/s, then turning onto it. Straight-line motion says waiting is free; the target's
    reach (anywhere within |v_o| t had it turned at once) says it is not, while running ahead still is."""
    psi0 = math.radians(-72.0)
    p = 9.5 * np.array([[math.cos(math.radians(-72.0 + 240.0)), math.sin(math.radians(-72.0 + 240.0))]])
    v_o = _v(0.6, -54.0)
    radius = np.array([8.0])  # r_R + r_o + margin = 2 + 5.5 + 0.5
    wait, ahead = _v(0.0, 0.0), _v(0.95, -72.0)
    plain = TransitionCheck(p, v_o, radius, psi0, 0.0, LIMITS, 0.15, 0.25, 20.0)
    assert plain(np.vstack([wait, ahead])).tolist() == [True, True]
    reach = TransitionCheck(p, v_o, radius, psi0, 0.0, LIMITS, 0.15, 0.25, 20.0, reach_s=8.0, reach_slack_m=1.0,
                            u_max=0.95)
    assert reach(np.vstack([wait, ahead])).tolist() == [False, True]
    # a target that cannot reach own ship's disc within the horizon adds nothing
    far = TransitionCheck(p * 3.0, v_o, radius, psi0, 0.0, LIMITS, 0.15, 0.25, 20.0, reach_s=8.0, u_max=0.95)
    assert far(np.vstack([wait, ahead])).all()


# fig08_overtake_near at 42.8 s (old filterpy tracker): own ship at 0.434 m/s on 89.74 deg, already on (nearly)
# the candidate's velocity; the target 8.9 m ahead, 1.7 m to port. Taken at once or by the way there, the closest
# approach within the horizon is the same 3.8465 m (at the horizon's end) up to ~1e-14 m.
_FIG08_P = np.array([[1.660346641415618, 8.81054799896784]])
_FIG08_V_O = np.array([[0.01063764825524389, 0.16180872670800633]])
_FIG08_PSI, _FIG08_U = 1.5662521050858755, 0.4341706374645806
_FIG08_CAND = np.array([[0.0020610252749898, 0.43322170701804746]])


def _fig08_check(p=_FIG08_P, psi=_FIG08_PSI, u=_FIG08_U):
    return TransitionCheck(p, _FIG08_V_O, np.array([4.5]), psi, u, LIMITS, 0.15, 0.25, 20.0, 8.0, 1.0, 0.95)


def test_a_way_there_as_close_as_the_candidate_up_to_rounding_does_not_block_it():
    """The way there blocks only when it comes closer than the candidate taken at once by more than
    WAY_TOL_M: equal up to rounding is the transition adding nothing. A strict ``<`` decided this candidate
    (and with it the rest of the run) on the tracker's last bits: scaling the state by 1 ± 1e-13
    flipped it."""
    results = set()
    for k in range(-5, 6):
        s = 1.0 + k * 1e-13
        results.add(bool(_fig08_check(p=_FIG08_P * s, u=_FIG08_U * s)(_FIG08_CAND)[0]))
    assert results == {True}


def test_a_turn_toward_the_target_that_adds_real_closeness_still_blocks():
    # the same scene, but own ship now heading 20 deg to port of the candidate (toward the target, 1.7 m to port):
    # the way there, on along the heading while it turns back, comes ~9 cm closer than the candidate taken at once
    check = _fig08_check(psi=_FIG08_PSI - math.radians(20.0))
    q = check._paths(_FIG08_CAND)[0]
    way = np.min(np.hypot(*(check.tgt[:, 0, :] - q).T))
    at_once = np.min(np.hypot(*(check.tgt[:, 0, :] - check.t[:, None] * _FIG08_CAND[0]).T))
    assert way < at_once - 0.05 and way < 4.5
    assert not check(_FIG08_CAND)[0]
