"""Controller (shaper + differentiators + SPAE + allocation) driving the SITL boat through a sensor model.

Both profiles, controller model m̂, Î at ±30 % (SPAEConfig.mass_scale / inertia_scale 0.7 and 1.3), a
constant disturbance τ_env, a speed step then a 45° heading step. The sensor helper below is deliberately
tiny (the full model is sitl/sensors.py): GNSS position + velocity at 10 Hz with seeded white noise
(0.02 m, 0.01 m/s), heading + yaw rate at 50 Hz (0.005 rad, 0.005 rad/s), each held between samples.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import load_boat, load_method
from companion.core.control import Controller
from companion.core.types import OwnState
from sitl.plant import SimBoat

DT_US = 10_000  # 100 Hz, the configured control period


class TinySensors:
    """GNSS 10 Hz (pos, vel), attitude 50 Hz (heading, yaw rate), white noise, zero-order hold."""

    def __init__(self, seed=0, pos_sigma=0.02, vel_sigma=0.01, psi_sigma=0.005, r_sigma=0.005):
        self.rng = np.random.default_rng(seed)
        self.s = (pos_sigma, vel_sigma, psi_sigma, r_sigma)
        self.pos = self.att = None

    def observe(self, t_us, boat: SimBoat) -> OwnState:
        sp, sv, sa, sr = self.s
        n = self.rng.normal
        if t_us % 100_000 == 0:
            v = boat.v_ground
            self.pos = (t_us, boat.p[0] + n(0, sp), boat.p[1] + n(0, sp), v[0] + n(0, sv), v[1] + n(0, sv))
        if t_us % 20_000 == 0:
            psi = math.remainder(boat.psi + n(0, sa), 2 * math.pi)
            self.att = (t_us, psi, boat.r + n(0, sr))
        tp, x, y, vn, ve = self.pos
        ta, psi, r = self.att
        return OwnState(t_us, x, y, vn, ve, psi, r, pos_t_us=tp, att_t_us=ta)


CASES = {
    # profile, u_c step, constant tau_env (X N, Y N, N N m) ~10-15 % of the thrust available
    "paper_usv": (0.5, (3.0, 1.0, 1.0)),
    "otter": (1.5, (15.0, 5.0, 6.0)),
}
PSI_STEP = math.radians(45.0)


def run(boat_name, scale, k=None, seconds=60.0, seed=0):
    method = load_method("paper")
    sp = replace(method.spae, mass_scale=scale, inertia_scale=scale)
    if k is not None:
        sp = replace(sp, k_u=k, k_psi=k)
    method = replace(method, spae=sp)
    prof = load_boat(boat_name)
    u_step, tau_env = CASES[boat_name]
    ctl = Controller(method, prof)
    boat = SimBoat(prof)
    sens = TinySensors(seed)
    rows = []
    for i in range(round(seconds * 1e6 / DT_US)):
        t_us = i * DT_US
        t = t_us / 1e6
        own = sens.observe(t_us, boat)
        u_c = u_step if t >= 1.0 else 0.0
        psi_c = PSI_STEP if t >= 20.0 else 0.0
        out = ctl.step(t_us, own, u_c, psi_c)
        boat.step(out.command.left, out.command.right, DT_US / 1e6, tau_env=tau_env)
        rows.append((t, boat.u - u_c, math.remainder(boat.psi - psi_c, 2 * math.pi), out.saturated))
    return np.array(rows)


def steady(rows, t0=45.0):
    """Mean |e_u|, mean |e_psi| after t0 (true errors against the raw commands)."""
    m = rows[:, 0] >= t0
    return float(np.mean(np.abs(rows[m, 1]))), float(np.mean(np.abs(rows[m, 2])))


@pytest.mark.parametrize("scale", [0.7, 1.3])
@pytest.mark.parametrize("boat_name", list(CASES))
def test_tracks_speed_and_heading_steps_and_the_estimator_removes_steady_error(boat_name, scale):
    rows = run(boat_name, scale)
    e_u, e_psi = steady(rows)
    u_step = CASES[boat_name][0]
    t = rows[:, 0]
    # converged: mean errors over the last 15 s (seen: |e_u| ~0.005 m/s, |e_psi| ~0.002 rad)
    assert e_u < 0.02  # m/s
    assert e_psi < math.radians(0.5)
    # settled: speed step (t = 1 s) by 19 s; heading step (t = 20 s) by 35 s, also holding speed
    assert np.max(np.abs(rows[(t >= 15.0) & (t < 20.0), 1])) < 0.03
    late = t >= 35.0
    assert np.max(np.abs(rows[late, 1])) < 0.03 and np.max(np.abs(rows[late, 2])) < math.radians(1.5)
    # through the turn speed is shed (yaw comes first) but not lost (seen: 21-23 % of u_c)
    assert np.max(np.abs(rows[t >= 20.0, 1])) < 0.3 * u_step
    # heading overshoot (seen: paper_usv <= 1.5 %; otter 9 % at 1.3, 20 % at 0.7 — its strong quadratic yaw
    # damping must all come through d_psi_hat, which lags ~0.5 s: SPAE has no damping model)
    assert np.max(rows[t >= 20.0, 2]) < 0.22 * PSI_STEP
    assert np.mean(rows[:, 3]) < 0.05  # allocation rarely saturated
    # the same without estimation (k_u = k_psi = 0): d_u, d_psi stay as steady errors
    e_u0, e_psi0 = steady(run(boat_name, scale, k=0.0))
    assert e_u0 > 0.1
    assert e_u0 > 8.0 * e_u
    assert e_psi0 > 3.0 * e_psi


def _own(t_us, x=0.0, vn=0.0, psi=0.0, r=0.0, pos_t=None, att_t=None):
    return OwnState(t_us, x, 0.0, vn, 0.0, psi, r, pos_t_us=pos_t, att_t_us=att_t)


def _ctl(boat="paper_usv"):
    return Controller(load_method("paper"), load_boat(boat))


def test_first_tick_without_a_fix_is_neutral_and_time_must_advance():
    c = _ctl()
    out = c.step(0, OwnState(0, float("nan"), 0.0, 0.0, 0.0, 0.0), 0.5, 0.0)
    assert out.command.left == 0.0 and out.command.right == 0.0
    a = c.step(10_000, _own(10_000), 0.5, 0.0)
    assert c.step(10_000, _own(10_000), 0.5, 0.0) is a  # same t_us: nothing recomputed
    assert c.spae.dt == pytest.approx(0.01)
    c.step(30_000, _own(30_000), 0.5, 0.0)  # 20 ms since the last tick: k scaled by dt / k_dt
    assert c.spae.dt == pytest.approx(0.02) and c.spae.k_u == pytest.approx(0.04)


def test_samples_are_held_until_their_time_stamp_changes():
    c = _ctl()
    c.step(0, _own(0, x=0.0, vn=0.5, pos_t=0, att_t=0), 0.5, 0.0)
    c.step(10_000, _own(10_000, x=9.0, vn=9.0, psi=1.0, pos_t=0, att_t=0), 0.5, 0.0)
    assert c._pos[0] == 0.0 and c._pos[2] == 0.5 and c._att[0] == 0.0  # same stamps: old samples kept
    psi_h, x_h, _ = c.held_inputs(10_000)
    assert x_h == pytest.approx(0.5 * 0.01)  # moved on by its own measured velocity
    assert psi_h == pytest.approx(0.0)
    c.step(20_000, _own(20_000, x=9.0, vn=9.0, psi=1.0, pos_t=20_000, att_t=20_000), 0.5, 0.0)
    assert c._pos[0] == 9.0 and c._att[0] == 1.0


def test_direct_measurements_are_used_and_sign_of_commands():
    c = _ctl()
    out = c.step(0, _own(0, vn=0.3, psi=0.0, r=0.05), 0.3, 0.0)
    assert out.u == pytest.approx(0.3) and out.r == pytest.approx(0.05)
    # heading short of a starboard command -> port thruster harder (left > right)
    for i in range(1, 300):
        out = c.step(i * 10_000, _own(i * 10_000, vn=0.3), 0.3, 1.0)
    assert out.tau_yaw > 0.0 and out.command.left > out.command.right
    assert out.psi_c <= 1.0 and out.e_psi < 0.0
    # no yaw rate source: the psi differentiator's x2 stands in
    c2 = _ctl()
    out = c2.step(0, _own(0, vn=0.3, r=float("nan")), 0.3, 0.0)
    assert math.isfinite(out.r)


def test_paper_route_through_positions_converges_on_perfect_sensors():
    # accel_from_rates = false: u_dot from x3 of x, y, psi_ddot from x3 of psi (the paper's route) —
    # fine with noise-free held samples (predict_held removes the staircase bias)
    method = load_method("paper")
    method = replace(method, differentiator=replace(method.differentiator, accel_from_rates=False))
    prof = load_boat("paper_usv")
    ctl = Controller(method, prof)
    boat = SimBoat(prof)
    sens = TinySensors(0, 0.0, 0.0, 0.0, 0.0)
    errs = []
    for i in range(3000):
        t_us = i * DT_US
        out = ctl.step(t_us, sens.observe(t_us, boat), 0.5, 0.3)
        boat.step(out.command.left, out.command.right, 0.01, tau_env=(3.0, 1.0, 1.0))
        if t_us >= 25_000_000:
            errs.append((abs(boat.u - 0.5), abs(boat.psi - 0.3)))
    e = np.max(errs, axis=0)
    assert e[0] < 0.01 and e[1] < 0.005


def test_slew_limit_by_hand_and_in_the_controller():
    from companion.core.control import slew_limit

    assert slew_limit(1.0, -1.0, (0.0, 0.0), 0.02) == (0.02, -0.02, True)
    assert slew_limit(0.01, 0.5, (0.0, 0.5), 0.02) == (0.01, 0.5, False)
    method = load_method("paper")
    slew = method.control.cmd_slew_per_s
    assert slew > 0.0
    ctl = Controller(method, load_boat("paper_usv"))
    prev = None
    for i in range(200):  # a 90 deg heading demand from rest asks for a big step in both commands
        out = ctl.step(i * DT_US, _own(i * DT_US), 0.5, math.pi / 2)
        cmd = (out.command.left, out.command.right)
        if prev is not None:
            assert max(abs(cmd[0] - prev[0]), abs(cmd[1] - prev[1])) <= slew * DT_US / 1e6 + 1e-12
        prev = cmd
