"""Eqs 16-17: 3-DOF surface-vessel manoeuvring model (Fossen 2011), and SimBoat = thrusters + plant.

    η̇ = J(ψ) ν                                                    (Eq 16)
    M ν̇_r + C(ν_r) ν_r + D(ν_r) ν_r = τ + τ_env                    (Eq 17, current through ν_r)

η = [x, y, ψ] (NED, ψ clockwise from north), ν = [u, v, r] over ground in body axes, and
ν_r = ν − R(ψ)ᵀ[vc_n, vc_e, 0] the velocity through the water. M = M_RB + M_A with
M_RB = [[m, 0, 0], [0, m, m x_g], [0, m x_g, I_z]], M_A = −diag(X_u̇, Y_v̇, N_ṙ);
C = C_RB + C_A with C_RB in the linear-velocity-independent form (Fossen Property 8.1, so
M_RB ν̇_r + C_RB(ν_r)ν_r = M_RB ν̇ + C_RB(ν)ν holds for a constant irrotational current):
C_RB(ν) = [[0, −m r, −m x_g r], [m r, 0, 0], [m x_g r, 0, 0]],
C_A(ν_r) = [[0, 0, Y_v̇ v_r], [0, 0, −X_u̇ u_r], [−Y_v̇ v_r, X_u̇ u_r, 0]];
D(ν_r)ν_r = −[X_u u_r + X_uu|u_r|u_r, Y_v v_r + Y_vv|v_r|v_r, N_r r + N_rr|r|r].
The current is constant in NED over a step, so ν̇ = ν̇_r + ν̇_c with ν̇_c = [r·vc_y, −r·vc_x, 0]
(vc in body axes): the current moves the boat but never appears as a force.

Integration: classic RK4 with the inputs held over the step, split into equal sub-steps of at most
``Plant.max_step`` = 0.01 s (the fastest hull mode of both profiles is a few 1/s, far inside RK4's
stability region at that step).
"""

from __future__ import annotations

import math

import numpy as np

from companion.config import BoatProfile, HullConfig

from .thrusters import Thrusters

_TWO_PI = 2.0 * math.pi


def wrap(a: float) -> float:
    """Wrap an angle to (-π, π]."""
    return math.pi - ((math.pi - a) % _TWO_PI)


def mass_matrix(h: HullConfig) -> np.ndarray:
    """M = M_RB + M_A."""
    m, xg = h.mass_kg, h.xg_m
    m_rb = np.array([[m, 0.0, 0.0], [0.0, m, m * xg], [0.0, m * xg, h.iz_kgm2]])
    m_a = -np.diag([h.x_udot, h.y_vdot, h.n_rdot])
    return m_rb + m_a


def coriolis(h: HullConfig, nu_r: np.ndarray) -> np.ndarray:
    """C(ν_r) = C_RB + C_A (Fossen, 3 DOF)."""
    m, xg = h.mass_kg, h.xg_m
    u, v, r = nu_r
    c_rb = np.array([[0.0, -m * r, -m * xg * r], [m * r, 0.0, 0.0], [m * xg * r, 0.0, 0.0]])
    c_a = np.array([[0.0, 0.0, h.y_vdot * v], [0.0, 0.0, -h.x_udot * u], [-h.y_vdot * v, h.x_udot * u, 0.0]])
    return c_rb + c_a


def damping_force(h: HullConfig, nu_r: np.ndarray) -> np.ndarray:
    """D(ν_r)ν_r, linear + quadratic (coefficients negative in Fossen's sign)."""
    u, v, r = nu_r
    return -np.array(
        [h.x_u * u + h.x_uu * abs(u) * u, h.y_v * v + h.y_vv * abs(v) * v, h.n_r * r + h.n_rr * abs(r) * r]
    )


class Plant:
    """Eqs 16-17 with state η = [x, y, ψ] (ψ wrapped after each step) and ν = [u, v, r] over ground."""

    max_step = 0.01  # s, RK4 sub-step bound

    def __init__(self, hull: HullConfig, eta0=(0.0, 0.0, 0.0), nu0=(0.0, 0.0, 0.0)):
        self.hull = hull
        self.M = mass_matrix(hull)
        self.M_inv = np.linalg.inv(self.M)
        self._mi = tuple(float(q) for q in self.M_inv.ravel())
        self.eta = np.array(eta0, dtype=float)
        self.eta[2] = wrap(self.eta[2])
        self.nu = np.array(nu0, dtype=float)
        self.nu_dot = np.zeros(3)

    def derivatives(self, eta, nu, tau, vc_ne):
        """(η̇, ν̇) at a state (arrays), inputs held; same equations as ``_rhs``."""
        ed, nd = self._rhs(tuple(eta), tuple(nu), tuple(np.asarray(tau, float)), tuple(vc_ne))
        return np.array(ed), np.array(nd)

    def _rhs(self, eta, nu, tau, vc):
        """Scalar RHS of Eqs 16-17: ν̇ = M⁻¹(τ − C(ν_r)ν_r − D(ν_r)ν_r) + ν̇_c, η̇ = J(ψ)ν."""
        h = self.hull
        m, xg = h.mass_kg, h.xg_m
        c, s = math.cos(eta[2]), math.sin(eta[2])
        u, v, r = nu
        vcx = c * vc[0] + s * vc[1]
        vcy = -s * vc[0] + c * vc[1]
        ur, vr = u - vcx, v - vcy
        # C(ν_r)ν_r (C_RB depends on r only; C_A on u_r, v_r)
        cx = -m * r * vr - m * xg * r * r + h.y_vdot * vr * r
        cy = m * r * ur - h.x_udot * ur * r
        cn = m * xg * r * ur - h.y_vdot * vr * ur + h.x_udot * ur * vr
        # D(ν_r)ν_r
        dx = -(h.x_u * ur + h.x_uu * abs(ur) * ur)
        dy = -(h.y_v * vr + h.y_vv * abs(vr) * vr)
        dn = -(h.n_r * r + h.n_rr * abs(r) * r)
        b0 = tau[0] - cx - dx
        b1 = tau[1] - cy - dy
        b2 = tau[2] - cn - dn
        mi = self._mi
        a0 = mi[0] * b0 + mi[1] * b1 + mi[2] * b2 + r * vcy
        a1 = mi[3] * b0 + mi[4] * b1 + mi[5] * b2 - r * vcx
        a2 = mi[6] * b0 + mi[7] * b1 + mi[8] * b2
        return (c * u - s * v, s * u + c * v, r), (a0, a1, a2)

    def step(self, tau, dt: float, current_ne=(0.0, 0.0), tau_env=(0.0, 0.0, 0.0)) -> None:
        """Advance dt (RK4, sub-steps ≤ max_step) under body force τ + τ_env and NED current."""
        tau_t = (
            float(tau[0]) + float(tau_env[0]),
            float(tau[1]) + float(tau_env[1]),
            float(tau[2]) + float(tau_env[2]),
        )
        vc = (float(current_ne[0]), float(current_ne[1]))
        k = max(1, math.ceil(dt / self.max_step - 1e-9))
        h = dt / k
        e = tuple(float(q) for q in self.eta)
        n = tuple(float(q) for q in self.nu)
        f = self._rhs
        for _ in range(k):
            e1, n1 = f(e, n, tau_t, vc)
            e2, n2 = f(_axpy(e, 0.5 * h, e1), _axpy(n, 0.5 * h, n1), tau_t, vc)
            e3, n3 = f(_axpy(e, 0.5 * h, e2), _axpy(n, 0.5 * h, n2), tau_t, vc)
            e4, n4 = f(_axpy(e, h, e3), _axpy(n, h, n3), tau_t, vc)
            w = h / 6.0
            e = tuple(e[i] + w * (e1[i] + 2.0 * e2[i] + 2.0 * e3[i] + e4[i]) for i in range(3))
            n = tuple(n[i] + w * (n1[i] + 2.0 * n2[i] + 2.0 * n3[i] + n4[i]) for i in range(3))
        self.eta = np.array([e[0], e[1], wrap(e[2])])
        self.nu = np.array(n)
        self.nu_dot = np.array(f(e, n, tau_t, vc)[1])


def _axpy(x, a, y):
    return (x[0] + a * y[0], x[1] + a * y[1], x[2] + a * y[2])


class SimBoat:
    """A simulated boat: Thrusters (lag, curve) feeding the Plant; commands held over each step."""

    def __init__(self, profile: BoatProfile, eta0=(0.0, 0.0, 0.0), nu0=(0.0, 0.0, 0.0)):
        self.profile = profile
        self.thrusters = Thrusters(profile.thrusters)
        self.plant = Plant(profile.hull, eta0, nu0)

    def step(self, cmd_left: float, cmd_right: float, dt: float, current_ne=(0.0, 0.0), tau_env=(0.0, 0.0, 0.0)):
        """Advance dt: thrusters first (their end-of-step thrust held over the plant step)."""
        t_l, t_r = self.thrusters.step(cmd_left, cmd_right, dt)
        self.plant.step(self.thrusters.tau(t_l, t_r), dt, current_ne, tau_env)

    @property
    def eta(self) -> np.ndarray:
        return self.plant.eta

    @property
    def nu(self) -> np.ndarray:
        return self.plant.nu

    @property
    def p(self) -> np.ndarray:
        """Position (north, east), m."""
        return self.plant.eta[:2].copy()

    @property
    def v_ground(self) -> np.ndarray:
        """Velocity over ground (north, east), m/s."""
        psi = self.plant.eta[2]
        u, v = self.plant.nu[0], self.plant.nu[1]
        c, s = math.cos(psi), math.sin(psi)
        return np.array([c * u - s * v, s * u + c * v])

    @property
    def psi(self) -> float:
        """Heading, rad, (-π, π]."""
        return float(self.plant.eta[2])

    @property
    def r(self) -> float:
        return float(self.plant.nu[2])

    @property
    def u(self) -> float:
        """Surge over ground in body axes, m/s."""
        return float(self.plant.nu[0])

    @property
    def thrust(self) -> tuple[float, float]:
        """(T_left, T_right), N."""
        return float(self.thrusters.thrust[0]), float(self.thrusters.thrust[1])
