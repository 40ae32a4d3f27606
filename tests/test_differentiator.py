"""Eqs 23-25: the third-order differentiator, per equation and on signals (docs/design.md §4 numbers)."""

import math

import numpy as np
import pytest

from companion.config import load_method
from companion.core.differentiator import Differentiator, correction_terms

CFG = load_method("paper").differentiator  # Table 1: eps 0.1, alpha 0.6, sigma (6, 12, 6)


def run_sine(dt, seconds=20.0, max_substep=None, hold_every=1, noise=0.0, seed=0, t_from=5.0):
    """Max |error| of (x1, x2, x3) against (sin, cos, -sin) after t_from."""
    rng = np.random.default_rng(seed)
    d = Differentiator([0.1], CFG, max_substep=max_substep)
    d.reset([0.0], [1.0], [0.0])
    err = np.zeros(3)
    y = 0.0
    for i in range(1, round(seconds / dt) + 1):
        t = i * dt
        if i % hold_every == 0:
            y = math.sin(t) + (rng.normal(0.0, noise) if noise else 0.0)
        x1, x2, x3 = d.update([y], dt)
        if t > t_from:
            err = np.maximum(err, np.abs([x1[0] - math.sin(t), x2[0] - math.cos(t), x3[0] + math.sin(t)]))
    return err


def test_one_explicit_step_by_hand():
    # x = (0, 0, 0), y_m = 1, dt = 0.01 -> e = -1, |e|^p = 1 for every power:
    # Eq 23: x1 = 0 + 0.01 (0 + 6/0.1)      = 0.6
    # Eq 24: x2 = 0 + 0.01 (0 + 12/0.01)    = 12
    # Eq 25: x3 = 0 + 0.01 (6/0.001)        = 60
    d = Differentiator([0.1], CFG)
    d.reset([0.0])
    x1, x2, x3 = d.update([1.0], 0.01)
    assert x1[0] == pytest.approx(0.6)
    assert x2[0] == pytest.approx(12.0)
    assert x3[0] == pytest.approx(60.0)


def test_correction_terms_powers_by_hand():
    # e = 8: (a+2)/3 = 0.8667, (2a+1)/3 = 0.7333, a = 0.6 with eps = 1
    c1, c2, c3 = correction_terms(np.array([8.0]), 1.0, CFG)
    assert c1[0] == pytest.approx(6 * 8 ** (2.6 / 3))
    assert c2[0] == pytest.approx(12 * 8 ** (2.2 / 3))
    assert c3[0] == pytest.approx(6 * 8**0.6)
    n1, _, _ = correction_terms(np.array([-8.0]), 1.0, CFG)
    assert n1[0] == pytest.approx(-c1[0])


def test_design_numbers_explicit_update_needs_small_dt():
    # docs/design.md §4: unit sine, acceleration error ~55 at 0.05 s, 0.4 at 0.02 s, 0.02 at 0.01 s (no sub-steps)
    e05 = run_sine(0.05, max_substep=1.0)[2]
    e02 = run_sine(0.02, max_substep=1.0)[2]
    e01 = run_sine(0.01, max_substep=1.0)[2]
    assert 30.0 < e05 < 100.0
    assert 0.2 < e02 < 0.8
    assert e01 < 0.05


def test_substeps_remove_the_explicit_update_error_of_a_slow_loop():
    # 20 Hz loop sub-stepped to 0.01 s: the explicit-update error (55) goes; what is left (~10) is that of
    # a 20 Hz sample held for 5 sub-steps, i.e. the input rate, not the integration
    sub = run_sine(0.05)[2]
    assert sub < 0.3 * run_sine(0.05, max_substep=1.0)[2]
    assert sub == pytest.approx(run_sine(0.01, hold_every=5)[2], rel=0.2)
    # and one 0.05 s update equals five 0.01 s updates with the sample held
    a = Differentiator([0.1], CFG)
    b = Differentiator([0.1], CFG)
    a.reset([0.0])
    b.reset([0.0])
    a.update([0.3], 0.05)
    for _ in range(5):
        b.update([0.3], 0.01)
    np.testing.assert_allclose([a.x1, a.x2, a.x3], [b.x1, b.x2, b.x3])


def test_converges_on_a_sine_at_the_configured_rate():
    dt = load_method("paper").control.dt_s
    assert dt == 0.01
    e = run_sine(dt)
    assert e[0] < 0.015 and e[1] < 0.02 and e[2] < 0.05


def test_converges_on_a_step_in_finite_time():
    d = Differentiator([0.1], CFG)
    d.reset([0.0])
    for _ in range(100):  # 1 s
        x1, x2, x3 = d.update([1.0], 0.01)
    assert abs(x1[0] - 1.0) < 1e-5
    assert abs(x2[0]) < 1e-3
    assert abs(x3[0]) < 0.02  # residual chattering of the explicit update


def test_held_samples_work_with_bounded_error():
    # 10 Hz sine held at a 100 Hz loop: docs/design.md §4 quotes acceleration error 13 (1.9 at 50 Hz)
    e10 = run_sine(0.01, hold_every=10)
    e50 = run_sine(0.01, hold_every=2)
    assert e10[0] < 0.12 and e10[1] < 2.5 and 5.0 < e10[2] < 20.0
    assert e50[1] < 0.3 and e50[2] < 3.0


def test_noisy_samples_bounded_error():
    # white noise sigma 0.001 on a unit sine at 100 Hz: position error < 0.02, velocity < 0.3, accel < 4
    e = run_sine(0.01, noise=0.001)
    assert e[0] < 0.02 and e[1] < 0.3 and e[2] < 4.0
    # sigma 0.01: velocity < 2, acceleration < 20 (why the controller differentiates rates, not positions)
    e = run_sine(0.01, noise=0.01)
    assert e[1] < 2.0 and e[2] < 20.0


def test_angle_channel_unwraps_and_returns_x1_unwrapped():
    d = Differentiator([0.1, 0.1], CFG, angle_mask=[True, False])
    psi0 = 3.0
    d.reset([psi0, psi0], [0.5, 0.5])
    dt = 0.01
    for i in range(1, 401):  # 4 s at 0.5 rad/s crosses +pi once
        a = psi0 + 0.5 * i * dt
        wrapped = math.atan2(math.sin(a), math.cos(a))
        x1, x2, _ = d.update([wrapped, a], dt)
    assert x1[0] == pytest.approx(psi0 + 2.0, abs=1e-2)  # unwrapped, beyond pi
    assert x2[0] == pytest.approx(0.5, abs=1e-3)
    assert x1[1] == pytest.approx(x1[0])  # same as the channel fed the continuous angle


def test_channels_are_independent_and_vectorised():
    v = Differentiator([0.1, 0.3], CFG)
    a = Differentiator([0.1], CFG)
    b = Differentiator([0.3], CFG)
    for d in (v, a, b):
        d.reset(np.zeros(d.n))
    for i in range(50):
        y = [math.sin(0.1 * i), math.cos(0.1 * i)]
        v.update(y, 0.01)
        a.update(y[:1], 0.01)
        b.update(y[1:], 0.01)
    np.testing.assert_allclose(v.x3, [a.x3[0], b.x3[0]])


def test_first_update_initialises_at_the_measurement():
    d = Differentiator([0.1], CFG)
    x1, x2, x3 = d.update([2.5], 0.01)
    assert x1[0] == 2.5 and x2[0] == 0.0 and x3[0] == 0.0
