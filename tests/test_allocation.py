"""Two-thruster allocation: split, sign convention, yaw priority under saturation, inverse thrust curve."""

import math

import pytest

from companion.config import load_boat
from companion.core.allocation import allocate, command_to_thrust, thrust_to_command

THR = load_boat("paper_usv").thrusters  # l = 0.3 m, 20 N forward, 12 N reverse, n_max 100, k 0.002/0.0012


def test_pure_surge_splits_evenly():
    a = allocate(10.0, 0.0, THR)
    assert a.thrust_left == pytest.approx(5.0) and a.thrust_right == pytest.approx(5.0)
    # command = sqrt(5 / 0.002) / 100 = 0.5
    assert a.left == pytest.approx(0.5) and a.right == pytest.approx(0.5)
    assert not a.saturated


def test_pure_yaw_and_sign_convention():
    a = allocate(0.0, 1.2, THR)  # T_L - T_R = 1.2 / 0.3 = 4 N
    assert a.thrust_left == pytest.approx(2.0) and a.thrust_right == pytest.approx(-2.0)
    assert a.left > 0.0 > a.right  # tau_yaw > 0 (turn to starboard) -> port harder
    # reverse uses k_neg: sqrt(2 / 0.0012) / 100
    assert a.right == pytest.approx(-math.sqrt(2.0 / 0.0012) / 100.0)
    assert a.tau_yaw == pytest.approx(1.2)


def test_saturation_keeps_yaw_and_gives_up_surge():
    a = allocate(40.0, 3.0, THR)  # full surge wanted plus 10 N difference
    assert a.saturated and a.surge_limited and not a.yaw_limited
    assert a.tau_yaw == pytest.approx(3.0)
    assert a.thrust_left == pytest.approx(20.0) and a.thrust_right == pytest.approx(10.0)
    assert a.tau_surge == pytest.approx(30.0)
    b = allocate(-40.0, -3.0, THR)  # astern: both limited by 12 N reverse
    assert b.tau_yaw == pytest.approx(-3.0)
    assert b.thrust_right == pytest.approx(-2.0) and b.thrust_left == pytest.approx(-12.0)


def test_yaw_scaled_only_when_the_difference_itself_is_out_of_reach():
    a = allocate(5.0, 100.0, THR)
    assert a.yaw_limited and a.surge_limited
    assert a.thrust_left == pytest.approx(20.0) and a.thrust_right == pytest.approx(-12.0)
    assert a.tau_yaw == pytest.approx(32.0 * 0.3)


def test_thrusts_always_within_limits():
    for s in (-50.0, -10.0, 0.0, 7.0, 39.0, 60.0):
        for y in (-20.0, -4.0, 0.0, 2.5, 9.0, 20.0):
            a = allocate(s, y, THR)
            for t in (a.thrust_left, a.thrust_right):
                assert -THR.max_reverse_n - 1e-9 <= t <= THR.max_forward_n + 1e-9
            assert -1.0 <= a.left <= 1.0 and -1.0 <= a.right <= 1.0


def test_inverse_thrust_curve_round_trip_and_dead_band():
    for t in (-12.0, -3.0, 0.5, 8.0, 20.0):
        assert command_to_thrust(thrust_to_command(t, THR), THR) == pytest.approx(t)
    db = THR.dead_band  # 0.02 -> smallest thrust 0.002 * 2^2 = 0.008 N
    tiny = 0.002 * (0.4 * db * 100.0) ** 2  # command 0.4 db -> rounds to 0
    small = 0.002 * (0.8 * db * 100.0) ** 2  # command 0.8 db -> rounds up to db
    assert thrust_to_command(tiny, THR) == 0.0
    assert thrust_to_command(small, THR) == pytest.approx(db)
    assert thrust_to_command(-small * 0.6, THR) == pytest.approx(-db)


def test_non_finite_demand_is_an_error():
    with pytest.raises(ValueError):
        allocate(float("nan"), 0.0, THR)
