"""SITL thrusters and the 3-DOF plant (Eqs 16-17): curve, lag, matrices, top speed, turning sign, current."""

import math

import numpy as np
import pytest

from companion.config import load_boat
from sitl.plant import Plant, SimBoat, coriolis, damping_force, mass_matrix
from sitl.profile import main, profile_report, top_speed_analytic
from sitl.thrusters import Thrusters

PAPER = load_boat("paper_usv")
OTTER = load_boat("otter")


def test_thruster_lag_curve_dead_band_and_saturation():
    thr = OTTER.thrusters  # tau 0.1 s, n_max 103.9
    t = Thrusters(thr)
    t.step(1.0, -1.0, 0.1)  # one time constant
    assert t.n[0] == pytest.approx((1 - math.exp(-1)) * thr.n_max_rps)
    for _ in range(200):
        tl, tr = t.step(3.0, -1.0, 0.01)  # 3.0 saturates at full
    assert tl == pytest.approx(thr.max_forward_n, rel=1e-6)  # k_pos n^2 = 119.6 N
    assert tr == pytest.approx(-thr.max_reverse_n, rel=1e-6)  # k_neg n^2 = 66.6 N
    for _ in range(200):
        tl, tr = t.step(0.5 * thr.dead_band, -0.5 * thr.dead_band, 0.01)
    assert abs(tl) < 1e-9 and abs(tr) < 1e-9


def test_thruster_nan_command_is_zero_and_counted():
    t = Thrusters(PAPER.thrusters)
    for _ in range(100):
        tl, tr = t.step(float("nan"), 0.5, 0.01)
    assert tl == pytest.approx(0.0) and math.isfinite(tr) and tr > 0.0
    assert t.nan_commands == 100


def test_tau_sign_convention():
    t = Thrusters(PAPER.thrusters)
    x, y, n = t.tau(10.0, 4.0)
    assert (x, y, n) == pytest.approx((14.0, 0.0, 6.0 * 0.3))


def test_mass_matrix_and_coriolis_properties():
    h = OTTER.hull
    m = mass_matrix(h)
    assert np.diag(m) == pytest.approx([85.5, 162.5, 42.65])
    rng = np.random.default_rng(0)
    for _ in range(20):
        nu = rng.normal(size=3)
        assert nu @ coriolis(h, nu) @ nu == pytest.approx(0.0, abs=1e-9)  # C does no work
        assert nu @ damping_force(h, nu) > 0.0  # D dissipates


def test_scalar_rhs_matches_the_matrix_form():
    for prof in (PAPER, OTTER):
        h = prof.hull
        p = Plant(h)
        rng = np.random.default_rng(1)
        for _ in range(10):
            nu = rng.normal(size=3)
            tau = rng.normal(size=3) * 10
            _, nu_dot = p.derivatives(np.array([0.0, 0.0, 0.3]), nu, tau, (0.0, 0.0))
            expected = np.linalg.solve(mass_matrix(h), tau - coriolis(h, nu) @ nu - damping_force(h, nu))
            np.testing.assert_allclose(nu_dot, expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("prof", [PAPER, OTTER], ids=lambda p: p.name)
def test_straight_line_top_speed_matches_the_analytical_balance(prof):
    boat = SimBoat(prof)
    for _ in range(4000):
        boat.step(1.0, 1.0, 0.01)
    # X = 2 T_max = -X_u u - X_uu u|u|
    assert boat.u == pytest.approx(top_speed_analytic(prof), rel=2e-3)
    assert abs(boat.r) < 1e-12 and abs(boat.p[1]) < 1e-9
    h = prof.hull
    u = top_speed_analytic(prof)
    assert -h.x_u * u - h.x_uu * u * u == pytest.approx(2 * prof.thrusters.max_forward_n)


@pytest.mark.parametrize("prof", [PAPER, OTTER], ids=lambda p: p.name)
def test_port_thruster_harder_turns_to_starboard(prof):
    boat = SimBoat(prof)
    for _ in range(500):
        boat.step(1.0, 0.3, 0.01)
    assert boat.r > 0.0 and boat.psi > 0.0  # clockwise, towards east
    assert boat.p[1] > 0.0  # and the track bends east


def test_current_drifts_the_boat_while_water_relative_velocity_goes_to_zero():
    vc = (0.3, -0.2)
    boat = SimBoat(PAPER, eta0=(0.0, 0.0, 0.7))
    for _ in range(6000):  # 60 s, no thrust
        boat.step(0.0, 0.0, 0.01, current_ne=vc)
    np.testing.assert_allclose(boat.v_ground, vc, atol=1e-3)
    psi = boat.psi
    c, s = math.cos(psi), math.sin(psi)
    nu_c = np.array([c * vc[0] + s * vc[1], -s * vc[0] + c * vc[1]])
    np.testing.assert_allclose(boat.nu[:2] - nu_c, [0.0, 0.0], atol=1e-3)  # nu_r -> 0
    assert boat.p[0] == pytest.approx(vc[0] * 60.0, rel=0.1)  # over ground it moved with the water
    assert boat.p[1] == pytest.approx(vc[1] * 60.0, rel=0.1)
    # (starting at rest over ground it was pushed through the water at first: the Munk moment turned it)
    # already moving with the water: exact drift, nothing turns
    c, s = math.cos(0.7), math.sin(0.7)
    nu0 = (c * vc[0] + s * vc[1], -s * vc[0] + c * vc[1], 0.0)
    boat = SimBoat(PAPER, eta0=(0.0, 0.0, 0.7), nu0=nu0)
    for _ in range(1000):
        boat.step(0.0, 0.0, 0.01, current_ne=vc)
    np.testing.assert_allclose(boat.p, [vc[0] * 10.0, vc[1] * 10.0], atol=1e-9)
    assert boat.psi == pytest.approx(0.7, abs=1e-12)


def test_tau_env_and_ground_velocity_rotation():
    boat = SimBoat(PAPER, eta0=(0.0, 0.0, math.pi / 2), nu0=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(boat.v_ground, [0.0, 1.0], atol=1e-12)  # heading east
    b = SimBoat(PAPER)
    for _ in range(3000):
        b.step(0.0, 0.0, 0.01, tau_env=(10.0, 0.0, 0.0))
    assert b.u == pytest.approx((-10 + math.sqrt(100 + 1200)) / 60, rel=1e-3)  # 10 N = 10 u + 30 u^2


def test_rk4_is_converged_at_the_default_step_and_sub_steps_long_ones():
    tau = (150.0, 0.0, 30.0)
    a, b, c = Plant(OTTER.hull), Plant(OTTER.hull), Plant(OTTER.hull)
    for _ in range(1000):  # 10 s of a hard turn at 0.01 s
        a.step(tau, 0.01, current_ne=(0.2, 0.1))
    for _ in range(10000):  # reference at 0.001 s
        b.step(tau, 0.001, current_ne=(0.2, 0.1))
    for _ in range(100):  # 0.1 s steps are sub-stepped to 0.01 s: same as a
        c.step(tau, 0.1, current_ne=(0.2, 0.1))
    np.testing.assert_allclose(a.eta, b.eta, atol=1e-6)
    np.testing.assert_allclose(a.nu, b.nu, atol=1e-7)
    np.testing.assert_allclose(c.eta, a.eta, atol=1e-9)


def test_profile_report_is_consistent_with_the_profiles_limits(capsys):
    for prof in (PAPER, OTTER):
        rep = profile_report(prof, seconds=40.0)
        lim = prof.limits
        assert rep["top_speed_mps"] == pytest.approx(rep["top_speed_analytic_mps"], rel=5e-3)
        assert 0.9 * rep["top_speed_mps"] <= lim.top_speed_mps <= rep["top_speed_mps"]
        assert lim.max_yaw_rate_rps <= rep["turn_yaw_rate_rps"]  # reachable even at full speed
        assert lim.max_yaw_acc_rps2 <= 0.5 * rep["peak_yaw_acc_rps2"] + 1e-9
        assert lim.max_surge_acc_mps2 <= 0.5 * rep["peak_surge_acc_mps2"]
        # yaw damping at the max rate + I_z * max acc within the full differential moment
        h, t = prof.hull, prof.thrusters
        r = lim.max_yaw_rate_rps
        need = -h.n_r * r - h.n_rr * r * r + h.i_z * lim.max_yaw_acc_rps2
        assert need <= 0.9 * (t.max_forward_n + t.max_reverse_n) * t.y_offset_m
    p = profile_report(PAPER, seconds=40.0)
    assert 0.9 <= p["top_speed_mps"] <= 1.1  # paper scenarios at 0.3-0.5 m/s are mid-range
    assert 2.0 <= p["turning_diameter_m"] <= 6.0  # a few metres
    assert main(["paper_usv", "--seconds", "5"]) == 0
    assert "top_speed_mps" in capsys.readouterr().out
