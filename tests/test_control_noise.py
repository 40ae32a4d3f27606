"""Thruster chatter through the SITL sensor model, and tracking kept while it is removed.

The Controller drives the SITL boat (thrusters, 3-DOF plant) through sitl.sensors.SensorModel with the
noise, rates and latency of the sea-scale and paper-scale scenarios (sea_head_on_ship: Otter, GNSS 5 Hz
0.5 m / 0.05 m/s / 0.2 s, attitude 25 Hz 0.5° / 0.3°/s; fig08_head_on: paper USV, GNSS 10 Hz 0.1 m /
0.02 m/s / 0.1 s, attitude 50 Hz 0.3° / 0.2°/s). ψ_c comes from LOS (look-ahead of the method config) on
the *measured* position, as in the pipeline: that is what jitters ψ_c by ~1° per GNSS fix. The boat starts
off the line and off heading, so convergence is tested too.

Chatter metrics (core/control.command_chatter): total variation per second of the commands and the fraction
of ticks at which a thruster reverses. Tracking: RMS of ψ − ψ_c (LOS on truth) and u − u_d on the straight
run after 40 s, and the cross-track error at the end.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import load_boat, load_method
from companion.core.control import Controller, command_chatter, tracking_rms
from sitl.plant import SimBoat
from sitl.sensors import AttitudeConfig, GnssConfig, SensorConfig, SensorModel

DT_US = 10_000

SENSORS = {
    "otter": SensorConfig(
        gnss=GnssConfig(rate_hz=5.0, pos_sigma_m=0.5, vel_sigma_mps=0.05, latency_s=0.2),
        attitude=AttitudeConfig(rate_hz=25.0, heading_sigma_deg=0.5, yaw_rate_sigma_dps=0.3, latency_s=0.04),
    ),
    "paper_usv": SensorConfig(
        gnss=GnssConfig(rate_hz=10.0, pos_sigma_m=0.1, vel_sigma_mps=0.02, latency_s=0.1),
        attitude=AttitudeConfig(rate_hz=50.0, heading_sigma_deg=0.3, yaw_rate_sigma_dps=0.2, latency_s=0.02),
    ),
}
CASES = {  # boat -> method, cruise speed (m/s), initial cross-track offset (m, east of a northward line)
    "otter": ("default", 2.0, 10.0),
    "paper_usv": ("paper", 0.5, 2.0),
}


def unfiltered(method):
    """The method with the noise handling switched off (the controller before tests/test_control_noise.py)."""
    return replace(
        method,
        spae=replace(method.spae, ref_psi_tc_s=0.0, accel_tc_s=0.0),
        control=replace(method.control, cmd_slew_per_s=0.0),
    )


def run(boat_name, method=None, seconds=120.0, seed=1):
    mname, u_d, y0 = CASES[boat_name]
    method = method or load_method(mname)
    lookahead = method.guidance.lookahead_m
    prof = load_boat(boat_name)
    ctl = Controller(method, prof)
    boat = SimBoat(prof, eta0=(0.0, y0, math.radians(-20.0)), nu0=(u_d, 0.0, 0.0))
    sens = SensorModel(SENSORS[boat_name], seed=seed)
    rows = []
    for i in range(round(seconds * 1e6 / DT_US) + 1):
        t_us = i * DT_US
        x, y, psi, vn, ve, r = boat.state()
        sens.observe(t_us, (x, y), (vn, ve), psi, r)
        own = sens.own_state(t_us)
        if own is None:
            left = right = 0.0
        else:
            psi_c = -math.atan(own.y / lookahead)  # LOS onto the line y = 0, heading north (Eq 20)
            out = ctl.step(t_us, own, u_d, psi_c)
            left, right = out.command.left, out.command.right
        boat.step(left, right, DT_US / 1e6)
        rows.append((t_us / 1e6, left, right, psi - (-math.atan(y / lookahead)), boat.u - u_d, y))
    return np.array(rows)


def measure(rows, t0=40.0):
    m = rows[:, 0] >= t0
    ch = command_chatter(rows[m, 0], rows[m, 1:3])
    e_psi, e_u = tracking_rms(rows[m, 3], rows[m, 4])
    return ch, e_psi, e_u, abs(rows[-1, 5])


def test_metrics_by_hand():
    t = np.arange(5) * 0.5  # 2 s
    cmd = np.array([[0.0, 0.5], [1.0, 0.5], [-1.0, 0.5], [1.0, 0.5], [1.0, 0.5]])
    ch = command_chatter(t, cmd)
    assert ch["tv_per_s"] == pytest.approx((1 + 2 + 2) / 2.0 / 2.0)  # left 5 in 2 s, right 0: mean 1.25/s
    assert ch["reversal_frac"] == pytest.approx(2 / 4 / 2)  # left reverses at 2 of 4 steps
    assert ch["slope_reversal_frac"] == pytest.approx(2 / 3 / 2)
    e_psi, e_u = tracking_rms([2 * math.pi + 0.1, -0.1], [0.3, -0.3])
    assert e_psi == pytest.approx(0.1) and e_u == pytest.approx(0.3)


# Measured (seeds 1-3, 120 s, after 40 s), noise handling on / off:
#   otter:     tv 0.23-0.24 / 1.11-1.19 per s, reversals 0 / 0,         RMS e_psi 0.30-0.33 / 1.0-1.1 deg,
#              RMS e_u 0.033-0.036 / 0.032 m/s, |y| at end <= 0.05 m
#   paper_usv: tv 1.29-1.30 / 8.3-8.4 per s,   reversals 0 / 0.063-0.065, RMS e_psi 0.15-0.18 / 0.54-0.60 deg,
#              RMS e_u 0.008-0.009 / 0.010 m/s, |y| at end <= 0.01 m
# Bounds: ~1.6x the chatter seen, ~3x the tracking errors seen.
BOUNDS = {  # boat -> max tv (1/s), max reversal fraction, max RMS e_psi (deg), max RMS e_u (m/s), max |y| at end (m)
    "otter": (0.4, 0.002, 1.0, 0.06, 1.0),
    "paper_usv": (2.0, 0.005, 0.5, 0.025, 0.3),
}


@pytest.mark.parametrize("boat_name", list(CASES))
def test_commands_do_not_chatter_and_tracking_converges(boat_name):
    tv_max, rev_max, psi_max, u_max, y_max = BOUNDS[boat_name]
    ch, e_psi, e_u, y_end = measure(run(boat_name))
    assert ch["tv_per_s"] < tv_max
    assert ch["reversal_frac"] < rev_max
    assert math.degrees(e_psi) < psi_max
    assert e_u < u_max
    assert y_end < y_max  # converged onto the line from 10 m (otter) / 2 m (paper USV) off
    # the same run without the noise handling chatters at least twice as much (seen 4.8x, 6.5x) and tracks
    # the heading worse (it chases the LOS jitter)
    ch0, e_psi0, _, _ = measure(run(boat_name, unfiltered(load_method(CASES[boat_name][0]))))
    assert ch0["tv_per_s"] > 2.0 * ch["tv_per_s"]
    assert e_psi0 > e_psi
