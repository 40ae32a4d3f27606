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
        self.n = np.zeros(2)  # propeller speeds (left, right), rad/s (read at each step: may be set from outside)
        self._thrust = (0.0, 0.0)  # N (left, right)
        self.nan_commands = 0
        self._n_max = float(cfg.n_max_rps)
        self._db = float(cfg.dead_band)
        self._k_pos, self._k_neg = float(cfg.k_pos), float(cfg.k_neg)
        self._lag_dt = None  # dt of the cached lag factor 1 − e^(−dt/T)
        self._lag = 1.0

    @property
    def thrust(self) -> np.ndarray:
        """(T_left, T_right) at the end of the last step, N."""
        return np.array(self._thrust)

    def _target(self, cmd: float) -> float:
        if not math.isfinite(cmd):
            self.nan_commands += 1
            return 0.0
        cmd = max(-1.0, min(1.0, cmd))
        if abs(cmd) < self._db:
            return 0.0
        return cmd * self._n_max

    def step(self, cmd_left: float, cmd_right: float, dt: float):
        """Advance dt with the commands held; returns (T_left, T_right) in N at the end of the step."""
        tl = self._target(float(cmd_left))
        tr = self._target(float(cmd_right))
        tc = self.cfg.time_constant_s
        if tc > 0.0:
            if dt != self._lag_dt:
                self._lag = 1.0 - math.exp(-dt / tc)
                self._lag_dt = dt
            nl, nr = self.n.tolist()
            g = self._lag
            nl = nl + (tl - nl) * g
            nr = nr + (tr - nr) * g
        else:
            nl, nr = tl, tr
        n_max = self._n_max
        nl = min(max(nl, -n_max), n_max)  # np.clip(n, -n_max, n_max), NaN propagates
        nr = min(max(nr, -n_max), n_max)
        self.n = np.array((nl, nr))
        fl = (self._k_pos if nl >= 0.0 else self._k_neg) * nl * abs(nl)
        fr = (self._k_pos if nr >= 0.0 else self._k_neg) * nr * abs(nr)
        self._thrust = (fl, fr)
        return fl, fr

    def tau(self, t_left: float, t_right: float) -> np.ndarray:
        """Body-frame generalised force [X, Y, N] = [T_L + T_R, 0, (T_L − T_R)·l]."""
        return np.array([t_left + t_right, 0.0, (t_left - t_right) * self.cfg.y_offset_m])
