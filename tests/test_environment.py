"""sitl/environment.py: seeded Gauss-Markov disturbances, zeros when disabled, stationarity."""

import math

import numpy as np
import pytest

from sitl.environment import Environment, EnvironmentConfig, GaussMarkov

ON = EnvironmentConfig(
    enabled=True,
    current_speed_mps=0.3,
    current_dir_deg=90.0,
    current_sigma_mps=0.05,
    current_tau_s=20.0,
    wind_speed_mps=8.0,
    wind_dir_deg=315.0,
    wind_speed_sigma_mps=1.5,
    wind_dir_sigma_deg=10.0,
    wind_tau_s=5.0,
    wind_cx_ns2pm2=0.15,
    wind_cy_ns2pm2=0.49,
    wind_cn_ns2pm=0.12,
    wave_drift_n=5.0,
    wave_drift_sigma_n=2.0,
    wave_drift_tau_s=10.0,
    wave_dir_deg=135.0,
    wave_yaw_nm=1.0,
)


def _run(env: Environment, n: int, dt: float = 0.1):
    cur, tau = [], []
    for _ in range(n):
        env.step(dt)
        cur.append(env.current_ne())
        tau.append(env.tau_env(0.3, (1.0, 0.1, 0.0)))
    return np.array(cur), np.array(tau)


def test_deterministic_per_seed():
    a = _run(Environment(ON, 7), 500)
    b = _run(Environment(ON, 7), 500)
    c = _run(Environment(ON, 8), 500)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_disabled_is_exactly_zero():
    cfg = EnvironmentConfig(**{**ON.__dict__, "enabled": False})
    env = Environment(cfg, 1)
    for _ in range(100):
        env.step(0.1)
        assert np.array_equal(env.current_ne(), np.zeros(2))
        assert np.array_equal(env.tau_env(1.0, (2.0, 0.5, 0.1)), np.zeros(3))
    assert np.array_equal(Environment().current_ne(), np.zeros(2))  # default config is off


def test_current_mean_direction_and_stationary_std():
    env = Environment(ON, 3)
    cur, _ = _run(env, 40_000, dt=0.5)  # 20,000 s = 1000 time constants
    mean = cur.mean(axis=0)
    assert mean == pytest.approx([0.0, 0.3], abs=0.01)  # sets towards the east
    assert cur.std(axis=0) == pytest.approx([0.05, 0.05], rel=0.1)


def test_gauss_markov_exact_discretisation_is_stationary_and_correlated():
    rng = np.random.default_rng(0)
    gm = GaussMarkov(2.0, 10.0, rng, n=2000)  # 2000 independent processes from the stationary start
    assert gm.x.std() == pytest.approx(2.0, rel=0.05)
    x0 = gm.x.copy()
    for _ in range(100):
        gm.step(0.1)  # 10 s = one time constant
    assert gm.x.std() == pytest.approx(2.0, rel=0.07)  # stays stationary
    corr = np.corrcoef(x0, gm.x)[0, 1]
    assert corr == pytest.approx(math.exp(-1.0), abs=0.05)


def test_wind_force_pushes_downwind_in_body_frame():
    cfg = EnvironmentConfig(enabled=True, wind_speed_mps=10.0, wind_dir_deg=0.0, wind_cx_ns2pm2=0.2,
                            wind_cy_ns2pm2=0.5, wind_cn_ns2pm=0.1)
    env = Environment(cfg, 0)
    # head wind (from the north, boat heading north, at rest): force astern, no side force
    x, y, n = env.tau_env(0.0, (0.0, 0.0, 0.0))
    assert x == pytest.approx(-0.2 * 100.0) and y == pytest.approx(0.0, abs=1e-9)
    # beam wind from port (boat heading east, wind from the north): pushed to starboard (+Y)
    x, y, n = env.tau_env(math.pi / 2, (0.0, 0.0, 0.0))
    assert y == pytest.approx(0.5 * 100.0) and x == pytest.approx(0.0, abs=1e-9)
    # moving into still air gives drag
    calm = Environment(EnvironmentConfig(enabled=True, wind_cx_ns2pm2=0.2), 0)
    assert calm.tau_env(0.0, (3.0, 0.0, 0.0))[0] == pytest.approx(-0.2 * 9.0)


def test_wave_drift_along_wave_direction():
    cfg = EnvironmentConfig(enabled=True, wave_drift_n=5.0, wave_dir_deg=90.0)
    env = Environment(cfg, 0)
    x, y, n = env.tau_env(0.0, (0.0, 0.0, 0.0))  # heading north, waves travel east: pushed to starboard
    assert (x, y) == pytest.approx((0.0, 5.0), abs=1e-9)
    x, y, n = env.tau_env(math.pi / 2, (0.0, 0.0, 0.0))  # heading east: pushed ahead
    assert (x, y) == pytest.approx((5.0, 0.0), abs=1e-9)
