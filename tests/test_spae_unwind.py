"""Saturation handling and the yaw-rate limit of SPAE (core/spae.py), as the boat file's [control] selects them."""

from __future__ import annotations

import math

from companion.config import load_method
from companion.core.spae import SPAE


def _spae():
    m = load_method("default")
    return SPAE(m.spae, 44.0, 18.0, 0.01)


def test_unwind_takes_only_the_update_that_reduces_the_saturation():
    s = _spae()
    s.d_psi_hat = 100.0
    s.command(0.0, 0.0, 0.0, 0.0, 0.0)  # ψ̈_p = 0
    # measured ψ̈ > planned -> Eq 31 lowers d̂_ψ; demand was above what the thrusters give (excess > 0): taken
    s.update_estimates(0.0, 1.0, True, surge_saturated=False, yaw_saturated=True, yaw_excess=+50.0)
    assert s.d_psi_hat < 100.0
    low = s.d_psi_hat
    # measured ψ̈ < planned -> Eq 31 raises d̂_ψ; that winds the saturation up: frozen
    s.update_estimates(0.0, -1.0, True, surge_saturated=False, yaw_saturated=True, yaw_excess=+50.0)
    assert s.d_psi_hat == low
    # the plain freeze (excess unknown = 0) takes neither
    s.update_estimates(0.0, 1.0, True, surge_saturated=False, yaw_saturated=True)
    assert s.d_psi_hat == low


def test_estimate_is_clipped_to_what_the_thrusters_deliver():
    s = _spae()
    for _ in range(10_000):
        s.command(0.0, 0.0, 0.0, 0.0, 0.0)
        s.update_estimates(-5.0, -5.0, False, d_u_range=(-278.0, 478.0), d_psi_range=(-149.0, 149.0))
    assert s.d_u_hat == 478.0 and s.d_psi_hat == 149.0


def test_yaw_rate_limit_brakes_beyond_the_limit_only():
    s = _spae()
    s.command(0.0, 0.0, 0.5, 0.0, 0.0, r=0.0, r_max=0.75)  # e_ψ = 0.5 rad: plan turns back, within the bound
    free = s.psi_ddot_p
    s.command(0.0, 0.0, 0.5, 0.0, 0.0)
    assert s.psi_ddot_p == free
    s.command(0.0, 0.0, -1.0, 0.0, 0.0, r=1.0, r_max=0.75)  # turning at 1.0 > 0.75 rad/s, plan wants more
    assert s.psi_ddot_p <= (0.75 - 1.0) * 4.0 / s.cfg.t_psi_s + 1e-12
    s.command(0.0, 0.0, -1.0, 0.0, 0.0, r=1.0, r_max=math.inf)
    assert s.psi_ddot_p > 0.0
