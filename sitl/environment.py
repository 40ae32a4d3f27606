"""Environmental disturbances for the SITL plant: current, wind and wave drift, seeded.

Conventions (docs/design.md §3): NED, x north, y east, heading from north clockwise; SI inside, degrees only in
the config (``*_deg``). Directions follow marine usage and are stated per field:

- the current *sets towards* ``current_dir_deg`` (a current of 90° flows to the east);
- the wind *blows from* ``wind_dir_deg`` (meteorological: a 0° wind comes from the north);
- waves *travel towards* ``wave_dir_deg``.

The current does not act as a force: it enters the plant through the water-relative velocity ν_r, so
``Environment.current_ne()`` is handed to ``Plant.step(..., current_ne=...)``. Wind and wave drift are
body-frame forces ``tau_env(psi, nu) = [X (N), Y (N), N (N·m)]``.

Every slowly varying quantity is a first-order Gauss-Markov process ``x' = -x/τ + w`` discretised exactly,
``x[k+1] = e^(-dt/τ) x[k] + σ sqrt(1 - e^(-2dt/τ)) n[k]``, started from its stationary distribution, so
its mean is 0 and its standard deviation σ at every time. ``enabled = false`` gives exact zeros.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import _p


@dataclass(frozen=True, kw_only=True)
class EnvironmentConfig:
    """Disturbances (scenario section ``[environment]``); every field has its unit."""

    enabled: bool = False  # false: current_ne() and tau_env() are exactly zero
    # current (enters through nu_r = nu - R(psi)^T v_c)
    current_speed_mps: float = _p("m/s", 0.0, default=0.0)  # mean speed
    current_dir_deg: float = _p("deg", -360.0, 360.0, default=0.0)  # sets towards, from north clockwise
    current_sigma_mps: float = _p("m/s", 0.0, default=0.0)  # Gauss-Markov std per component (north, east)
    current_tau_s: float = _p("s", 0.0, lo_open=True, default=600.0)  # Gauss-Markov time constant
    # wind (apparent wind from the boat's water velocity; quadratic drag per body axis)
    wind_speed_mps: float = _p("m/s", 0.0, default=0.0)  # mean true wind speed
    wind_dir_deg: float = _p("deg", -360.0, 360.0, default=0.0)  # blows FROM, from north clockwise
    wind_speed_sigma_mps: float = _p("m/s", 0.0, default=0.0)  # gusts: Gauss-Markov std of the speed
    wind_dir_sigma_deg: float = _p("deg", 0.0, 180.0, default=0.0)  # Gauss-Markov std of the direction
    wind_tau_s: float = _p("s", 0.0, lo_open=True, default=30.0)  # Gauss-Markov time constant
    # X = cx |w| w_x, Y = cy |w| w_y, N = cn w_x w_y, w = apparent air flow over the hull in body axes.
    # cx = 0.5 rho_air C_X A_frontal, cy = 0.5 rho_air C_Y A_lateral, cn = 0.5 rho_air C_N A_lateral L.
    wind_cx_ns2pm2: float = _p("N s^2/m^2", 0.0, default=0.0)
    wind_cy_ns2pm2: float = _p("N s^2/m^2", 0.0, default=0.0)
    wind_cn_ns2pm: float = _p("N s^2/m", default=0.0)  # yaw moment coefficient (sign: + turns to starboard)
    # mean second-order wave drift force along the wave direction, slowly varying
    wave_drift_n: float = _p("N", 0.0, default=0.0)  # mean drift force magnitude
    wave_drift_sigma_n: float = _p("N", 0.0, default=0.0)  # Gauss-Markov std of the magnitude
    wave_drift_tau_s: float = _p("s", 0.0, lo_open=True, default=60.0)  # Gauss-Markov time constant
    wave_dir_deg: float = _p("deg", -360.0, 360.0, default=0.0)  # waves travel towards
    wave_yaw_nm: float = _p("N m", 0.0, default=0.0)  # drift moment amplitude: N = this * sin(2 (dir - psi))

    @property
    def current_dir(self) -> float:
        return math.radians(self.current_dir_deg)

    @property
    def wind_dir(self) -> float:
        return math.radians(self.wind_dir_deg)

    @property
    def wave_dir(self) -> float:
        return math.radians(self.wave_dir_deg)


OFF = EnvironmentConfig()


class GaussMarkov:
    """First-order Gauss-Markov process(es), exact discretisation, stationary start. Shape ``(n,)``."""

    def __init__(self, sigma: float, tau_s: float, rng: np.random.Generator, n: int = 1):
        self.sigma = float(sigma)
        self.tau_s = float(tau_s)
        self._rng = rng
        self.x = self.sigma * rng.standard_normal(n) if self.sigma > 0.0 else np.zeros(n)

    def step(self, dt: float) -> np.ndarray:
        if self.sigma > 0.0 and dt > 0.0:
            phi = math.exp(-dt / self.tau_s)
            self.x = phi * self.x + self.sigma * math.sqrt(1.0 - phi * phi) * self._rng.standard_normal(self.x.shape)
        return self.x


class Environment:
    """Seeded disturbances. Call ``step(dt)`` once per sim step, then read ``current_ne()`` / ``tau_env()``."""

    def __init__(self, cfg: EnvironmentConfig = OFF, seed: int | np.random.SeedSequence = 0):
        self.cfg = cfg
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        r_cur, r_wspd, r_wdir, r_wave = (np.random.default_rng(s) for s in ss.spawn(4))
        self.t_s = 0.0
        self._cur = GaussMarkov(cfg.current_sigma_mps, cfg.current_tau_s, r_cur, 2)
        self._wspd = GaussMarkov(cfg.wind_speed_sigma_mps, cfg.wind_tau_s, r_wspd)
        self._wdir = GaussMarkov(math.radians(cfg.wind_dir_sigma_deg), cfg.wind_tau_s, r_wdir)
        self._wave = GaussMarkov(cfg.wave_drift_sigma_n, cfg.wave_drift_tau_s, r_wave)
        self._cur_mean = cfg.current_speed_mps * np.array([math.cos(cfg.current_dir), math.sin(cfg.current_dir)])

    def step(self, dt: float) -> None:
        """Advance the slowly varying processes by ``dt`` seconds."""
        if not self.cfg.enabled:
            return
        self.t_s += dt
        self._cur.step(dt)
        self._wspd.step(dt)
        self._wdir.step(dt)
        self._wave.step(dt)

    # -- current ---------------------------------------------------------------------------------

    def current_ne(self, t: float | None = None) -> np.ndarray:
        """Current velocity over ground (north, east), m/s. ``t`` is accepted and ignored (state is stepped)."""
        if not self.cfg.enabled:
            return np.zeros(2)
        return self._cur_mean + self._cur.x

    # -- wind ------------------------------------------------------------------------------------

    def wind_ne(self) -> np.ndarray:
        """True wind velocity (the direction the air moves, north, east), m/s."""
        if not self.cfg.enabled:
            return np.zeros(2)
        speed = max(0.0, self.cfg.wind_speed_mps + float(self._wspd.x[0]))
        towards = self.cfg.wind_dir + float(self._wdir.x[0]) + math.pi  # blows from -> moves towards
        return speed * np.array([math.cos(towards), math.sin(towards)])

    def wave_drift_force(self) -> float:
        """Current magnitude of the mean wave drift force, N (never negative)."""
        if not self.cfg.enabled:
            return 0.0
        return max(0.0, self.cfg.wave_drift_n + float(self._wave.x[0]))

    def tau_env(self, psi: float, nu, t: float | None = None) -> np.ndarray:
        """Wind + wave drift in the body frame: [X (N), Y (N), N (N·m)] at heading ``psi``, velocity ``nu``.

        The apparent wind is taken relative to the boat's water velocity (u, v) (the current's share of the
        ground velocity is neglected: a few per cent of the wind at these speeds).
        """
        if not self.cfg.enabled:
            return np.zeros(3)
        c = self.cfg
        cs, sn = math.cos(psi), math.sin(psi)
        wn, we = self.wind_ne()
        # true wind in body axes minus boat water velocity = air flow over the hull
        wx = cs * wn + sn * we - float(nu[0])
        wy = -sn * wn + cs * we - float(nu[1])
        w = math.hypot(wx, wy)
        x = c.wind_cx_ns2pm2 * w * wx
        y = c.wind_cy_ns2pm2 * w * wy
        n = c.wind_cn_ns2pm * wx * wy
        f = self.wave_drift_force()
        if f > 0.0 or c.wave_yaw_nm > 0.0:
            rel = c.wave_dir - psi  # wave direction relative to the bow
            x += f * math.cos(rel)
            y += f * math.sin(rel)
            n += c.wave_yaw_nm * (f / c.wave_drift_n if c.wave_drift_n > 0 else 1.0) * math.sin(2.0 * rel)
        return np.array([x, y, n])
