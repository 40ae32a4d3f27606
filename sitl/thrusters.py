"""Thruster model: command -> propeller speed n (dead band, first-order lag, saturation) -> thrust.

    n_target = cmd·n_max (0 when |cmd| < dead_band, cmd clipped to [-1, 1])
    ṅ = (n_target − n)/T             (discretised exactly: n += (n_target − n)(1 − e^(−dt/T)))
    thrust = k_pos·n|n| (n ≥ 0),  k_neg·n|n| (n < 0)

A NaN command is treated as 0 and counted in ``nan_commands`` (never propagates into the plant).
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import ThrusterConfig


class Thrusters:
    """Two fixed stern thrusters at y = ±l (port = left = −l, starboard = right = +l)."""

    def __init__(self, cfg: ThrusterConfig):
        self.cfg = cfg
        self.n = np.zeros(2)  # propeller speeds (left, right), rad/s
        self.thrust = np.zeros(2)  # N (left, right)
        self.nan_commands = 0

    def _target(self, cmd: float) -> float:
        if not math.isfinite(cmd):
            self.nan_commands += 1
            return 0.0
        cmd = max(-1.0, min(1.0, cmd))
        if abs(cmd) < self.cfg.dead_band:
            return 0.0
        return cmd * self.cfg.n_max_rps

    def step(self, cmd_left: float, cmd_right: float, dt: float):
        """Advance dt with the commands held; returns (T_left, T_right) in N at the end of the step."""
        c = self.cfg
        target = np.array([self._target(float(cmd_left)), self._target(float(cmd_right))])
        if c.time_constant_s > 0.0:
            self.n = self.n + (target - self.n) * (1.0 - math.exp(-dt / c.time_constant_s))
        else:
            self.n = target
        self.n = np.clip(self.n, -c.n_max_rps, c.n_max_rps)
        k = np.where(self.n >= 0.0, c.k_pos, c.k_neg)
        self.thrust = k * self.n * np.abs(self.n)
        return float(self.thrust[0]), float(self.thrust[1])

    def tau(self, t_left: float, t_right: float) -> np.ndarray:
        """Body-frame generalised force [X, Y, N] = [T_L + T_R, 0, (T_L − T_R)·l]."""
        return np.array([t_left + t_right, 0.0, (t_left - t_right) * self.cfg.y_offset_m])
