"""core/risk.py: Eqs 1-8 against values worked by hand (arithmetic in the comments)."""

import dataclasses
import math

import numpy as np
import pytest

from companion.config import load_method
from companion.core.risk import assess, d1_d2, mu_dcpa, mu_tcpa

PAPER = load_method("paper").risk  # w_DCPA 0.7, w_TCPA 0.5, floor 0.01 m/s
DEFAULT = load_method("default").risk


def one(p, v, d1=4.0, d2=16.0, cfg=PAPER):
    r = assess(np.array([p], float), np.array([v], float), np.array([d1]), np.array([d2]), cfg)
    return {k: float(getattr(r, k)[0]) for k in ("chi", "dcpa", "tcpa", "mu_dcpa", "mu_tcpa", "t1", "t2", "mu_comp", "v_rel_norm")}


def test_d1_d2_table1_and_sea_scale():
    # paper: d1 = r_R + r_o = 2 + 2 = 4, 2 + 3.5 = 5.5; d2 = 4 d1 = 16, 22
    d1, d2 = d1_d2(2.0, np.array([2.0, 3.5]), PAPER)
    np.testing.assert_allclose(d1, [4.0, 5.5])
    np.testing.assert_allclose(d2, [16.0, 22.0])
    # default: d1 = 1.5 + 10 + 5 = 16.5; d2 = max(4 · 16.5 = 66, 150) = 150; 1.5 + 40 + 5 = 46.5 -> 186
    d1, d2 = d1_d2(1.5, np.array([10.0, 40.0]), DEFAULT)
    np.testing.assert_allclose(d1, [16.5, 46.5])
    np.testing.assert_allclose(d2, [150.0, 186.0])


def test_eqs_2_to_8_ramp_case():
    # P_AB = (20, 0) -> bearing 0; v_A|B = (0.8, 0.6) -> bearing atan2(0.6, 0.8) = 36.87°
    # Eq 1: χ = 0 − 36.87° = −36.87°; |v| = 1
    # Eq 2: DCPA = 20 sin 36.87° = 20 · 0.6 = 12;  Eq 3: TCPA = 20 · 0.8 / 1 = 16
    # Eq 4: d1 = 4 < 12 < d2 = 16: p = ½ − ½ sin(π/12 · (12 − 10)) = ½ − ½ · ½ = 0.25
    # Eq 6: DCPA > d1 -> t1 = 0;  Eq 7: t2 = sqrt(16² − 12²)/1 = sqrt(112) = 10.583
    # Eq 5: TCPA = 16 ≥ t2 -> μ_TCPA = 0;  Eq 8: μ = min(0.7 · 0.25 + 0, 1) = 0.175
    r = one((20.0, 0.0), (0.8, 0.6))
    assert r["chi"] == pytest.approx(-math.atan2(0.6, 0.8))
    assert r["dcpa"] == pytest.approx(12.0)
    assert r["tcpa"] == pytest.approx(16.0)
    assert r["mu_dcpa"] == pytest.approx(0.25)
    assert r["t1"] == 0.0
    assert r["t2"] == pytest.approx(math.sqrt(112.0))
    assert r["mu_tcpa"] == 0.0
    assert r["mu_comp"] == pytest.approx(0.175)
    assert r["v_rel_norm"] == pytest.approx(1.0)


def test_eqs_collision_course_quadratic_tcpa():
    # P_AB = (10, 0), v_A|B = (0.5, 0): χ = 0, DCPA = 0, TCPA = 10/0.5 = 20
    # Eq 4: DCPA ≤ d1 -> 1;  Eq 6: t1 = sqrt(16 − 0)/0.5 = 8;  Eq 7: t2 = sqrt(256)/0.5 = 32
    # Eq 5: 8 < 20 < 32 -> ((32 − 20)/(32 − 8))² = (12/24)² = 0.25
    # Eq 8: min(0.7 · 1 + 0.5 · 0.25, 1) = 0.825
    r = one((10.0, 0.0), (0.5, 0.0))
    assert (r["chi"], r["dcpa"], r["tcpa"]) == (0.0, 0.0, pytest.approx(20.0))
    assert (r["t1"], r["t2"]) == (pytest.approx(8.0), pytest.approx(32.0))
    assert r["mu_dcpa"] == 1.0
    assert r["mu_tcpa"] == pytest.approx(0.25)
    assert r["mu_comp"] == pytest.approx(0.825)


def test_eq5_first_branch_and_eq8_saturation():
    # P_AB = (3, 0), v = (1, 0): TCPA = 3 ≤ t1 = sqrt(16)/1 = 4 -> μ_TCPA = 1; 0.7 + 0.5 = 1.2 -> min(·, 1) = 1
    r = one((3.0, 0.0), (1.0, 0.0))
    assert r["mu_tcpa"] == 1.0 and r["mu_dcpa"] == 1.0
    assert r["mu_comp"] == 1.0


def test_weights_of_eq8_have_an_effect():
    # same geometry as the quadratic case (μ_DCPA = 1, μ_TCPA = 0.25)
    # paper weights: 0.7 + 0.125 = 0.825; equal weights 0.5/0.5: 0.5 + 0.125 = 0.625;
    # TCPA-only 0/1: 0.25 — the TCPA weight alone cannot make a distant threat urgent
    for wd, wt, expect in [(0.7, 0.5, 0.825), (0.5, 0.5, 0.625), (0.0, 1.0, 0.25), (1.0, 1.0, 1.0)]:
        cfg = dataclasses.replace(PAPER, w_dcpa=wd, w_tcpa=wt)
        assert one((10.0, 0.0), (0.5, 0.0), cfg=cfg)["mu_comp"] == pytest.approx(expect)


def test_opening_target_dcpa_is_range():
    # P_AB = (10, 0), v_A|B = (−1, 0): χ = wrap(0 − π) = π (not −π); TCPA = 10 cos π = −10 ≤ 0
    # docs/design.md §4: DCPA := |P_AB| = 10 (Eq 2 would give 10 sin π = 0, i.e. μ_DCPA = 1 for a target moving away)
    # Eq 4 with DCPA = 10: p = ½ − ½ sin(π/12 · (10 − 10)) = 0.5; Eq 5: TCPA ≤ 0 -> 0; μ = 0.35
    r = one((10.0, 0.0), (-1.0, 0.0))
    assert r["chi"] == pytest.approx(math.pi)
    assert r["tcpa"] == pytest.approx(-10.0)
    assert r["dcpa"] == pytest.approx(10.0)
    assert r["mu_dcpa"] == pytest.approx(0.5)
    assert r["mu_tcpa"] == 0.0
    assert r["mu_comp"] == pytest.approx(0.35)


def test_chi_is_wrapped():
    # P_AB at 170°, v_A|B at −170°: raw difference 340°, wrapped −20°
    # DCPA = 10 sin 20° = 3.4202, TCPA = 10 cos 20° / 1 = 9.3969
    p = (10 * math.cos(math.radians(170)), 10 * math.sin(math.radians(170)))
    v = (math.cos(math.radians(-170)), math.sin(math.radians(-170)))
    r = one(p, v)
    assert r["chi"] == pytest.approx(math.radians(-20))
    assert r["dcpa"] == pytest.approx(10 * math.sin(math.radians(20)))
    assert r["tcpa"] == pytest.approx(10 * math.cos(math.radians(20)))


def test_relative_speed_floor():
    # v_A|B = 0: |v| floored at 0.01 m/s: TCPA = 10 · cos 0 / 0.01 = 1000 s; below the floor DCPA := |P| = 10
    r = one((10.0, 0.0), (0.0, 0.0))
    assert r["tcpa"] == pytest.approx(1000.0)
    assert r["dcpa"] == pytest.approx(10.0)
    assert r["v_rel_norm"] == 0.0
    assert all(math.isfinite(x) for x in r.values())


def test_mu_dcpa_branches_and_continuity():
    d1, d2 = np.full(5, 4.0), np.full(5, 16.0)
    # ends of the ramp: p(d1) = ½ − ½ sin(−π/2) = 1, p(d2) = ½ − ½ sin(π/2) = 0, p(10) = 0.5
    np.testing.assert_allclose(mu_dcpa(np.array([0.0, 4.0, 10.0, 16.0, 40.0]), d1, d2), [1, 1, 0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(mu_dcpa(np.array([4.0 + 1e-9]), d1[:1], d2[:1]), [1.0], atol=1e-9)
    # d2 == d1 (no ramp) is a step, not a division by zero
    np.testing.assert_allclose(mu_dcpa(np.array([3.0, 5.0]), np.full(2, 4.0), np.full(2, 4.0)), [1.0, 0.0])


def test_mu_tcpa_branches():
    t1, t2 = np.full(6, 8.0), np.full(6, 32.0)
    # TCPA ≤ 0 -> 0; (0, t1] -> 1; at t1+ -> ((32 − 8)/24)² = 1; t2 and beyond -> 0
    out = mu_tcpa(np.array([-1.0, 0.0, 5.0, 8.0, 32.0, 50.0]), t1, t2)
    np.testing.assert_allclose(out, [0, 0, 1, 1, 0, 0])


def test_mu_tcpa_positive_only_within_d2():
    # docs/design.md §4: μ_TCPA > 0 only while closing and |P| < d2 (TCPA < t2 ⟺ |P| < d2)
    rng = np.random.default_rng(1)
    p = rng.uniform(-40, 40, (500, 2))
    v = rng.uniform(-2, 2, (500, 2))
    r = assess(p, v, np.full(500, 4.0), np.full(500, 16.0), PAPER)
    rng_ = np.hypot(p[:, 0], p[:, 1])
    assert np.all(r.mu_tcpa[(rng_ >= 16.0 + 1e-9) | (r.tcpa <= 0)] == 0.0)
    assert np.all((r.mu_comp >= 0) & (r.mu_comp <= 1))


def test_vectorised_matches_rows_and_empty():
    p = np.array([[20.0, 0.0], [10.0, 0.0], [10.0, 0.0]])
    v = np.array([[0.8, 0.6], [0.5, 0.0], [-1.0, 0.0]])
    r = assess(p, v, np.full(3, 4.0), np.full(3, 16.0), PAPER)
    np.testing.assert_allclose(r.mu_comp, [0.175, 0.825, 0.35])
    e = assess(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), PAPER)
    assert e.mu_comp.shape == (0,)
