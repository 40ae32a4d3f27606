"""Eqs 23-25: third-order finite-time differentiator (Qu & Cai 2022 §5.3, after Wang & Shirinzadeh 2014).

One instance differentiates several channels at once (numpy arrays, one element per channel), each
with its own ε. The update is the explicit one written in the paper; when the caller's period is longer
than ``max_substep`` the step is split into equal sub-steps with the measurement held.

Angle channels (``angle_mask``) are unwrapped before differentiation: the differentiator keeps a
continuous unwrapped copy of the measurement (each new sample is moved onto it by the shortest way) and
x1 lives on that unwrapped line, so x1 is returned *unwrapped*; wrap it yourself if you need (-π, π].

Held samples (a slow sensor sampled by a faster loop) are simply the same y_m fed again; the
differentiator then sees a staircase, which it follows (DESIGN §4 explains the cost in acceleration
noise and why direct measurements are preferred where they exist).
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import DifferentiatorConfig

_TWO_PI = 2.0 * math.pi


def _wrap(a):
    """Wrap to (-π, π] (array-safe)."""
    return math.pi - np.mod(math.pi - a, _TWO_PI)


def correction_terms(e, eps, cfg: DifferentiatorConfig):
    """Eqs 23-25: the three error-injection terms σ3/ε|e|^((α+2)/3), σ2/ε²|e|^((2α+1)/3), σ1/ε³|e|^α (signed)."""
    a = cfg.alpha
    s = np.sign(e)
    ae = np.abs(e)
    c1 = cfg.sigma3 / eps * ae ** ((a + 2.0) / 3.0) * s
    c2 = cfg.sigma2 / eps**2 * ae ** ((2.0 * a + 1.0) / 3.0) * s
    c3 = cfg.sigma1 / eps**3 * ae**a * s
    return c1, c2, c3


class Differentiator:
    """Eqs 23-25: vectorised third-order differentiator; x1 ≈ y, x2 ≈ ẏ, x3 ≈ ÿ per channel."""

    def __init__(self, eps, cfg: DifferentiatorConfig, angle_mask=None, max_substep: float | None = None):
        self.eps = np.atleast_1d(np.asarray(eps, dtype=float)).copy()
        self.n = self.eps.shape[0]
        if np.any(self.eps <= 0.0):
            raise ValueError("Differentiator: every eps must be > 0")
        self.cfg = cfg
        if angle_mask is None:
            angle_mask = np.zeros(self.n, dtype=bool)
        self.angle_mask = np.broadcast_to(np.asarray(angle_mask, dtype=bool), (self.n,)).copy()
        self._any_angle = bool(self.angle_mask.any())
        self.max_substep = float(cfg.max_substep_s if max_substep is None else max_substep)
        if self.max_substep <= 0.0:
            raise ValueError("Differentiator: max_substep must be > 0")
        a = cfg.alpha
        self._p1, self._p2, self._p3 = (a + 2.0) / 3.0, (2.0 * a + 1.0) / 3.0, a
        self._g1 = cfg.sigma3 / self.eps
        self._g2 = cfg.sigma2 / self.eps**2
        self._g3 = cfg.sigma1 / self.eps**3
        self.x1 = np.zeros(self.n)
        self.x2 = np.zeros(self.n)
        self.x3 = np.zeros(self.n)
        self._y_raw = np.zeros(self.n)  # last measurement as given
        self._y_unw = np.zeros(self.n)  # last measurement on the unwrapped line
        self.initialised = False

    def reset(self, y0, y0_dot=None, y0_ddot=None) -> None:
        """Start at x1 = y0 (x2, x3 = given derivatives or 0)."""
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), (self.n,))
        self._y_raw = y0.copy()
        self._y_unw = y0.copy()
        self.x1 = y0.copy()
        self.x2 = np.zeros(self.n) if y0_dot is None else np.broadcast_to(np.asarray(y0_dot, float), (self.n,)).copy()
        self.x3 = np.zeros(self.n) if y0_ddot is None else np.broadcast_to(np.asarray(y0_ddot, float), (self.n,)).copy()
        self.initialised = True

    def unwrap_measurement(self, y_m) -> np.ndarray:
        """Angle channels: move y_m onto the continuous line by the shortest way from the last sample."""
        y_m = np.array(y_m, dtype=float).reshape(self.n)
        if self._any_angle:
            y_unw = np.where(self.angle_mask, self._y_unw + _wrap(y_m - self._y_raw), y_m)
        else:
            y_unw = y_m
        self._y_raw = y_m
        self._y_unw = y_unw
        return y_unw

    def step(self, y, h: float) -> None:
        """Eqs 23-25: one explicit update of length h with measurement y (already unwrapped)."""
        e = self.x1 - y
        s = np.sign(e)
        ae = np.abs(e)
        x1 = self.x1 + h * (self.x2 - self._g1 * s * ae**self._p1)  # Eq 23
        x2 = self.x2 + h * (self.x3 - self._g2 * s * ae**self._p2)  # Eq 24
        self.x3 = self.x3 - h * self._g3 * s * ae**self._p3  # Eq 25
        self.x1, self.x2 = x1, x2

    def update(self, y_m, dt: float):
        """Eqs 23-25 over a period dt (sub-stepped to ≤ max_substep); returns (x1, x2, x3), x1 unwrapped."""
        if not self.initialised:
            self.reset(y_m)
            return self.x1.copy(), self.x2.copy(), self.x3.copy()
        y = self.unwrap_measurement(y_m)
        if dt > 0.0:
            k = max(1, math.ceil(dt / self.max_substep - 1e-9))
            h = dt / k
            for _ in range(k):
                self.step(y, h)
        return self.x1.copy(), self.x2.copy(), self.x3.copy()
