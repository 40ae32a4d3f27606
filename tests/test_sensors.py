"""sitl/sensors.py: rates, latency, noise statistics, held samples, determinism, perfect config."""

import math

import numpy as np
import pytest

from companion.core.types import US
from sitl.sensors import AttitudeConfig, GnssConfig, SensorConfig, SensorModel, perfect

DT_US = 10_000  # 100 Hz sim


def _truth(t_us):
    t = t_us / US
    return np.array([t, 2.0 * t]), np.array([1.0, 2.0]), 0.1 * t, 0.1


def _drive(model, seconds=5.0):
    out = []
    for k in range(round(seconds * US / DT_US) + 1):
        t = k * DT_US
        p, v, psi, r = _truth(t)
        model.observe(t, p, v, psi, r)
        out.append(model.own_state(t))
    return out


QUIET = SensorConfig(
    gnss=GnssConfig(rate_hz=10.0, pos_sigma_m=0.0, vel_sigma_mps=0.0, latency_s=0.1),
    attitude=AttitudeConfig(rate_hz=50.0, heading_sigma_deg=0.0, yaw_rate_sigma_dps=0.0, latency_s=0.02),
)


def test_rates_and_sample_times():
    m = SensorModel(QUIET, 0)
    states = _drive(m, 5.0)
    assert m.gnss_samples == 51 and m.attitude_samples == 251  # t = 0 .. 5 s inclusive
    pos_times = {s.pos_t_us for s in states if s is not None}
    att_times = {s.att_t_us for s in states if s is not None}
    assert all(t % 100_000 == 0 for t in pos_times)
    assert all(t % 20_000 == 0 for t in att_times)


def test_latency_and_held_samples():
    m = SensorModel(QUIET, 0)
    states = _drive(m, 2.0)
    # nothing until the first GNSS sample (t = 0) is delivered at 0.1 s
    first = next(i for i, s in enumerate(states) if s is not None)
    assert first * DT_US == 100_000
    for k, s in enumerate(states):
        if s is None:
            continue
        t = k * DT_US
        assert t - s.pos_t_us >= 100_000 and t - s.pos_t_us < 200_000  # latency + held up to one period
        assert t - s.att_t_us >= 20_000 and t - s.att_t_us < 40_000
        p, v, psi, r = _truth(s.pos_t_us)
        assert (s.x, s.y) == pytest.approx(tuple(p))  # the value of the sample time, not of now
        assert s.psi == pytest.approx(_truth(s.att_t_us)[2])
        assert s.t_us == t


def test_noise_statistics():
    cfg = SensorConfig(
        gnss=GnssConfig(rate_hz=10.0, pos_sigma_m=0.5, vel_sigma_mps=0.05, latency_s=0.0),
        attitude=AttitudeConfig(rate_hz=50.0, heading_sigma_deg=2.0, yaw_rate_sigma_dps=1.0, latency_s=0.0),
    )
    m = SensorModel(cfg, 4)
    ex, ev, eh, er = [], [], [], []
    seen = set()
    for k in range(0, 200 * US // DT_US):
        t = k * DT_US
        m.observe(t, (10.0, -5.0), (1.0, 0.0), 3.1, 0.0)  # heading near +pi: noise wraps
        s = m.own_state(t)
        if s is not None and s.pos_t_us not in seen:
            seen.add(s.pos_t_us)
            ex += [s.x - 10.0, s.y + 5.0]
            ev += [s.vn - 1.0, s.ve]
        if s is not None and k % 2 == 0:
            eh.append(math.remainder(s.psi - 3.1, 2 * math.pi))
            er.append(s.r)
            assert -math.pi < s.psi <= math.pi
    assert np.std(ex) == pytest.approx(0.5, rel=0.1) and abs(np.mean(ex)) < 0.05
    assert np.std(ev) == pytest.approx(0.05, rel=0.1)
    assert np.std(eh) == pytest.approx(math.radians(2.0), rel=0.1)
    assert np.std(er) == pytest.approx(math.radians(1.0), rel=0.1)


def test_deterministic_per_seed():
    cfg = SensorConfig()  # defaults: noisy
    a = [s for s in _drive(SensorModel(cfg, 11), 2.0) if s is not None]
    b = [s for s in _drive(SensorModel(cfg, 11), 2.0) if s is not None]
    c = [s for s in _drive(SensorModel(cfg, 12), 2.0) if s is not None]
    assert a == b
    assert a != c


def test_perfect_is_truth_every_step():
    for cfg in (perfect(), SensorConfig(perfect=True)):
        m = SensorModel(cfg, 0)
        for k in range(50):
            t = k * DT_US
            p, v, psi, r = _truth(t)
            m.observe(t, p, v, psi, r)
            s = m.own_state(t)
            assert s is not None and s.pos_t_us == t and s.att_t_us == t
            assert (s.x, s.y, s.vn, s.ve, s.psi, s.r) == (p[0], p[1], v[0], v[1], psi, r)


def test_sim_step_slower_than_sensor_rate():
    cfg = SensorConfig(gnss=GnssConfig(rate_hz=10.0, pos_sigma_m=0, vel_sigma_mps=0, latency_s=0),
                       attitude=AttitudeConfig(rate_hz=50.0, heading_sigma_deg=0, yaw_rate_sigma_dps=0,
                                               latency_s=0))
    m = SensorModel(cfg, 0)
    for k in range(11):  # 0.25 s steps for 2.5 s: one sample per call, never a burst of stale ones
        m.observe(k * 250_000, (0, 0), (0, 0), 0.0, 0.0)
    assert m.gnss_samples == 11 and m.attitude_samples == 11
