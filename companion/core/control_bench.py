"""Timing of one control tick (reference shaping + differentiators + SPAE + allocation), for ``companion bench``.

Pure: the caller's clock is ``time.perf_counter_ns`` here only because a benchmark measures wall time;
nothing in the control chain itself reads it. The boat is not simulated: the measurements are a
synthetic turning trajectory, so the numbers are the controller's cost alone.
"""

from __future__ import annotations

import math
import time

import numpy as np

from companion.config import load_boat, load_method
from companion.core.control import Controller
from companion.core.types import OwnState


def bench_control(ticks: int = 5000, seed: int = 0, method: str = "paper", boat: str = "paper_usv") -> dict:
    """Run ``ticks`` control ticks on synthetic measurements; returns median/p99/mean per tick in µs."""
    m = load_method(method)
    b = load_boat(boat)
    ctl = Controller(m, b)
    rng = np.random.default_rng(seed)
    dt_us = round(m.control.dt_s * 1e6)
    noise = rng.normal(0.0, 1.0, size=(ticks, 4))
    times = np.empty(ticks)
    for i in range(ticks):
        t_us = i * dt_us
        t = t_us / 1e6
        psi = 0.2 * math.sin(0.1 * t)
        u = 0.5
        own = OwnState(
            t_us=t_us,
            x=u * t + 0.02 * noise[i, 0],
            y=0.02 * noise[i, 1],
            vn=u * math.cos(psi),
            ve=u * math.sin(psi),
            psi=psi + 0.005 * noise[i, 2],
            r=0.02 * math.cos(0.1 * t) + 0.005 * noise[i, 3],
            pos_t_us=(t_us // 100_000) * 100_000,
            att_t_us=(t_us // 20_000) * 20_000,
        )
        psi_c = 0.0 if (i // 1000) % 2 == 0 else 0.5
        t0 = time.perf_counter_ns()
        ctl.step(t_us, own, 0.5, psi_c)
        times[i] = time.perf_counter_ns() - t0
    us = times / 1e3
    out = {
        "ticks": ticks,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(np.mean(us)),
    }
    out.update(_bench_parts(ctl, ticks))
    return out


def _median_us(fn, n: int) -> float:
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        t[i] = time.perf_counter_ns() - t0
    return float(np.median(t) / 1e3)


def _bench_parts(ctl: Controller, ticks: int) -> dict:
    """Median (µs) of the differentiator update alone (8 channels, the controller's own instance)."""
    n = max(100, min(ticks, 5000))
    y = [0.1] * ctl.diff.n
    dt = ctl.dt_nominal
    return {"diff_update_median_us": _median_us(lambda: ctl.diff.update_rates(y, dt), n)}


if __name__ == "__main__":  # pragma: no cover
    print(bench_control())
