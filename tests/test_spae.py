"""Eqs 26-31 by hand, the Δt scaling of k, anti-windup, and the reference shaper."""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import load_boat, load_method
from companion.core.differentiator import Differentiator
from companion.core.spae import (
    SPAE,
    RefShaper,
    planned_surge_acc,
    planned_yaw_acc,
    scaled_gain,
    surge_estimate,
    surge_law,
    yaw_estimate,
    yaw_law,
)

CFG = load_method("paper").spae  # t_u = t_psi = 2 s, k_u = k_psi = 0.02 at 0.01 s


def test_equations_by_hand():
    assert planned_surge_acc(0.1, 0.4, 2.0) == pytest.approx(0.1 - 0.2)  # Eq 26
    assert planned_yaw_acc(0.05, 0.2, 0.1, 2.0) == pytest.approx(0.05 - 0.3 - 0.2)  # Eq 27
    assert surge_law(44.0, -0.1, 3.0) == pytest.approx(-4.4 + 3.0)  # Eq 28
    assert yaw_law(34.56, -0.45, 1.0) == pytest.approx(-15.552 + 1.0)  # Eq 29
    assert surge_estimate(3.0, 0.02, 44.0, -0.1, 0.2) == pytest.approx(3.0 + 0.02 * 44 * -0.3)  # Eq 30
    assert yaw_estimate(1.0, 0.02, 34.56, -0.45, -0.5) == pytest.approx(1.0 + 0.02 * 34.56 * 0.05)  # Eq 31


def test_controller_uses_previous_estimate_then_updates():
    s = SPAE(CFG, 44.0, 34.56, 0.01)
    s.reset(d_u_hat=3.0, d_psi_hat=1.0)
    tau_s, tau_y = s.command(e_u=0.4, u_c_dot=0.1, e_psi=0.2, e_psi_dot=0.1, psi_c_ddot=0.05)
    assert tau_s == pytest.approx(44.0 * -0.1 + 3.0)
    assert tau_y == pytest.approx(34.56 * -0.45 + 1.0)
    s.update_estimates(u_dot_meas=0.2, psi_ddot_meas=-0.5, saturated=False)
    assert s.d_u_hat == pytest.approx(3.0 + 0.02 * 44 * (-0.1 - 0.2))
    assert s.d_psi_hat == pytest.approx(1.0 + 0.02 * 34.56 * (-0.45 + 0.5))


def test_yaw_error_is_wrapped():
    s = SPAE(CFG, 44.0, 34.56, 0.01)
    _, a = s.command(0.0, 0.0, e_psi=2 * math.pi - 0.1, e_psi_dot=0.0, psi_c_ddot=0.0)
    _, b = s.command(0.0, 0.0, e_psi=-0.1, e_psi_dot=0.0, psi_c_ddot=0.0)
    assert a == pytest.approx(b)
    assert b > 0.0  # heading 0.1 rad short -> turn clockwise (positive moment)


def test_estimates_frozen_while_saturated_and_per_axis():
    s = SPAE(CFG, 44.0, 34.56, 0.01)
    s.command(0.4, 0.0, 0.2, 0.0, 0.0)
    s.update_estimates(1.0, 1.0, saturated=True)
    assert s.d_u_hat == 0.0 and s.d_psi_hat == 0.0
    s.update_estimates(1.0, 1.0, saturated=True, surge_saturated=True, yaw_saturated=False)
    assert s.d_u_hat == 0.0 and s.d_psi_hat != 0.0
    s.update_estimates(float("nan"), 1.0)  # no measurement -> no update
    assert s.d_u_hat == 0.0


def test_k_scales_with_the_period_and_is_capped():
    assert scaled_gain(0.02, 0.01, 0.01) == pytest.approx(0.02)
    assert scaled_gain(0.02, 0.02, 0.01) == pytest.approx(0.04)  # k/Δt of Eq 34 kept
    assert scaled_gain(0.02, 0.005, 0.01) == pytest.approx(0.01)
    assert scaled_gain(0.5, 0.05, 0.01) == 1.0
    s = SPAE(CFG, 44.0, 34.56, 0.05)
    assert s.k_u == pytest.approx(0.1) and s.k_psi == pytest.approx(0.1)
    s.set_dt(0.01)
    assert s.k_u == pytest.approx(0.02)


def test_discrete_surge_loop_on_eq18_removes_constant_disturbance():
    # Eq 18 with m_u = 44, d_u = 10 N, m_hat 30 % low: e_u -> 0 (and k = 0 leaves e_u = -t_u d_u / m_hat)
    def run(k):
        s = SPAE(replace(CFG, k_u=k), 0.7 * 44.0, 34.56, 0.01)
        u = 0.0
        for _ in range(3000):
            tau, _ = s.command(u - 0.5, 0.0, 0.0, 0.0, 0.0)
            u_dot = (tau - 10.0) / 44.0
            s.update_estimates(u_dot, 0.0)
            u += u_dot * 0.01
        return u - 0.5

    assert abs(run(0.02)) < 1e-3
    assert run(0.0) == pytest.approx(-2.0 * 10.0 / (0.7 * 44.0), rel=0.02)


LIM = load_boat("paper_usv").limits


def shape(psi_c, u_c=0.0, seconds=20.0, psi0=0.0, dt=0.01):
    sh = RefShaper(LIM)
    sh.reset(0.0, psi0)
    out = []
    for _ in range(round(seconds / dt)):
        out.append(sh.step(u_c, psi_c, dt))
    return out


def test_shaper_limits_rate_and_acceleration_without_overshoot():
    dt = 0.01
    out = shape(math.pi / 2, seconds=20.0)
    psi = [p for _, p in out]
    rate = [(b - a) / dt for a, b in zip(psi, psi[1:], strict=False)]
    acc = [(b - a) / dt for a, b in zip(rate, rate[1:], strict=False)]
    assert max(abs(r) for r in rate) <= LIM.max_yaw_rate_rps + 1e-9
    # the limit holds on every tick but the arrival tick (it lands exactly on target: within 10 %)
    assert sorted(abs(a) for a in acc)[-2] <= LIM.max_yaw_acc_rps2 + 1e-6
    assert max(abs(a) for a in acc) <= 1.1 * LIM.max_yaw_acc_rps2
    assert max(psi) <= math.pi / 2 + 1e-9
    assert psi[-1] == pytest.approx(math.pi / 2)


def test_shaper_turns_the_short_way_through_pi():
    out = shape(-3.0, psi0=3.0, seconds=15.0)  # 0.28 rad clockwise through +-pi, not 6 rad back
    psis = [p for _, p in out]
    assert psis[-1] == pytest.approx(-3.0)
    assert all(abs(p) > 2.9 for p in psis)


def test_shaper_limits_surge_rate_and_range():
    out = shape(0.0, u_c=5.0, seconds=10.0)
    us = [u for u, _ in out]
    assert us[99] == pytest.approx(LIM.max_surge_acc_mps2 * 1.0)
    assert us[-1] == pytest.approx(LIM.top_speed_mps)


def test_shaped_step_keeps_psi_c_ddot_small_where_raw_step_does_not():
    # docs/design.md §4: a raw 90 deg step through the Table 1 differentiator peaks at ~140 rad/s^2
    dc = load_method("paper").differentiator
    raw = Differentiator([dc.eps_psi_c], dc, angle_mask=[True])
    shp = Differentiator([dc.eps_psi_c], dc, angle_mask=[True])
    raw.reset([0.0])
    shp.reset([0.0])
    sh = RefShaper(LIM)
    sh.reset(0.0, 0.0)
    peak_raw = peak_shaped = 0.0
    for _ in range(2000):
        peak_raw = max(peak_raw, abs(raw.update([math.pi / 2], 0.01)[2][0]))
        _, p = sh.step(0.0, math.pi / 2, 0.01)
        peak_shaped = max(peak_shaped, abs(shp.update([p], 0.01)[2][0]))
    assert 100.0 < peak_raw < 200.0
    assert peak_shaped < 2.0 * LIM.max_yaw_acc_rps2


def _shape_tc(step, tc, seconds, dt=0.01):
    sh = RefShaper(LIM, psi_tc_s=tc)
    sh.reset(0.0, 0.0)
    psi = [0.0] + [sh.step(0.0, step, dt)[1] for _ in range(round(seconds / dt))]
    rate = np.diff(psi) / dt
    return np.array(psi), rate, np.diff(rate) / dt


def test_shaper_linear_zone_closes_small_errors_gently_and_big_ones_within_the_limits():
    tc, dt = 2.0, 0.01
    # a 1 deg jitter (LOS on a noisy GNSS fix): time-optimal answers with the full max_yaw_acc ...
    h = math.radians(1.0)
    _, _, acc0 = _shape_tc(h, 0.0, 10.0)
    assert np.max(np.abs(acc0)) >= LIM.max_yaw_acc_rps2 * (1 - 1e-6)
    # ... the linear zone with at most h * 4/tc^2 (first tick), no overshoot, settled to 1 % within 5 tc
    psi, rate, acc = _shape_tc(h, tc, 30.0)
    assert np.max(np.abs(acc)) <= h * 4.0 / tc**2 * (1 + 1e-6)
    assert np.max(psi) <= h * (1 + 1e-9)
    assert abs(psi[round(5 * tc / dt)] - h) < 0.01 * h
    # a 90 deg turn: rate and acceleration limits hold, no overshoot, arrives within 1 % by 20 s
    big = math.pi / 2
    psi, rate, acc = _shape_tc(big, tc, 40.0)
    assert np.max(np.abs(rate)) <= LIM.max_yaw_rate_rps + 1e-9
    assert np.max(np.abs(acc)) <= LIM.max_yaw_acc_rps2 + 1e-6
    assert np.max(psi) <= big + 1e-9
    assert abs(psi[round(20.0 / dt)] - big) < 0.01 * big
