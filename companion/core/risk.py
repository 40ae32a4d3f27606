"""Collision risk, Eqs 1-8 of Qu & Cai (2022), vectorised over N targets.

``p_rel = P_B − P_A`` (target minus own position) and ``v_rel = v_A|B = v_R − v_o`` (own minus target
velocity, both over ground), rows per target. DESIGN §4 departures, all documented in the functions:

- χ is wrapped to (−π, π] (the raw difference of two atan2 values is not);
- |v_A|B| is floored at ``cfg.v_rel_floor_mps`` in Eqs 3, 6, 7 (the paper's remark after Eq 3);
- when the target is opening (TCPA ≤ 0, which includes every |χ| > π/2) or the relative speed is below
  the floor, Eq 2 is not a closest approach and DCPA := |P_AB| (the present range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.config import RiskConfig

from . import jit
from .geometry import wrap_angle

__all__ = ["Risk", "assess", "d1_d2", "chi_angle", "dcpa_tcpa", "mu_dcpa", "t1_t2", "mu_tcpa", "mu_comp"]


@dataclass(frozen=True)
class Risk:
    """Eqs 1-8 per target (arrays of shape (N,)). ``v_rel_norm`` is the raw, unfloored |v_A|B|."""

    chi: np.ndarray
    dcpa: np.ndarray
    tcpa: np.ndarray
    mu_dcpa: np.ndarray
    mu_tcpa: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    mu_comp: np.ndarray
    v_rel_norm: np.ndarray


def d1_d2(r_own, r_o, cfg: RiskConfig):
    """Table 1: d1 = r_R + r_o (+ d1_extra_m), d2 = max(d2_factor·d1, d2_min_m)."""
    d1 = np.asarray(r_o, dtype=float) + (float(r_own) + cfg.d1_extra_m)
    d2 = np.maximum(cfg.d2_factor * d1, cfg.d2_min_m)
    return d1, d2


def chi_angle(p_rel, v_rel):
    """Eq 1: χ = atan2(P_AB) − atan2(v_A|B), wrapped to (−π, π]."""
    return wrap_angle(np.arctan2(p_rel[:, 1], p_rel[:, 0]) - np.arctan2(v_rel[:, 1], v_rel[:, 0]))


def dcpa_tcpa(range_, chi, v_norm, v_floor):
    """Eqs 2-3: DCPA = |P_AB| sin|χ|, TCPA = |P_AB| cos|χ| / max(|v_A|B|, floor).

    DCPA := |P_AB| when TCPA ≤ 0 (opening) or |v_A|B| < floor (DESIGN §4).
    """
    abs_chi = np.abs(chi)
    tcpa = range_ * np.cos(abs_chi) / np.maximum(v_norm, v_floor)
    dcpa = np.where((tcpa <= 0.0) | (v_norm < v_floor), range_, range_ * np.sin(abs_chi))
    return dcpa, tcpa


def mu_dcpa(dcpa, d1, d2):
    """Eq 4: direct collision probability from DCPA (1 inside d1, sine ramp to 0 at d2)."""
    span = np.where(d2 > d1, d2 - d1, 1.0)
    p = 0.5 - 0.5 * np.sin(np.pi / span * (dcpa - 0.5 * (d1 + d2)))
    return np.where(dcpa <= d1, 1.0, np.where(dcpa < d2, p, 0.0))


def t1_t2(dcpa, d1, d2, v_norm_floored):
    """Eqs 6-7: t_k = sqrt(d_k² − DCPA²)/|v_A|B| when DCPA ≤ d_k, else 0."""
    t1 = np.where(dcpa <= d1, np.sqrt(np.maximum(d1 * d1 - dcpa * dcpa, 0.0)) / v_norm_floored, 0.0)
    t2 = np.where(dcpa <= d2, np.sqrt(np.maximum(d2 * d2 - dcpa * dcpa, 0.0)) / v_norm_floored, 0.0)
    return t1, t2


def mu_tcpa(tcpa, t1, t2):
    """Eq 5: potential collision probability from TCPA (1 up to t1, quadratic fall to 0 at t2)."""
    span = np.where(t2 > t1, t2 - t1, 1.0)
    ramp = ((t2 - tcpa) / span) ** 2
    return np.where(
        (tcpa > 0.0) & (tcpa <= t1), 1.0, np.where((tcpa > t1) & (tcpa < t2) & (tcpa > 0.0), ramp, 0.0)
    )


def mu_comp(mu_d, mu_t, w_dcpa, w_tcpa):
    """Eq 8: μ_comp = min(w_DCPA μ_DCPA + w_TCPA μ_TCPA, 1)."""
    return np.minimum(w_dcpa * mu_d + w_tcpa * mu_t, 1.0)


_PARAMS: dict = {}


def risk_params(cfg: RiskConfig) -> np.ndarray:
    """The kernels' risk parameter vector of ``cfg`` (jit.R_* slots), cached per config object."""
    hit = _PARAMS.get(id(cfg))
    if hit is None or hit[0] is not cfg:
        prm = np.zeros(6)
        prm[jit.R_FLOOR] = cfg.v_rel_floor_mps
        prm[jit.R_W_DCPA] = cfg.w_dcpa
        prm[jit.R_W_TCPA] = cfg.w_tcpa
        prm[jit.R_D1_EXTRA] = cfg.d1_extra_m
        prm[jit.R_D2_FACTOR] = cfg.d2_factor
        prm[jit.R_D2_MIN] = cfg.d2_min_m
        hit = _PARAMS[id(cfg)] = (cfg, prm)
    return hit[1]


def assess(p_rel, v_rel, d1, d2, cfg: RiskConfig) -> Risk:
    """Eqs 1-8 for N targets: p_rel = P_B − P_A (N,2), v_rel = v_R − v_o (N,2), d1, d2 (N,)."""
    p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
    v_rel = np.asarray(v_rel, dtype=float).reshape(-1, 2)
    n = p_rel.shape[0]
    d1, d2 = np.asarray(d1, dtype=float), np.asarray(d2, dtype=float)
    if d1.shape != (n,) or d2.shape != (n,):
        d1, d2 = np.broadcast_to(d1, (n,)), np.broadcast_to(d2, (n,))
    if jit.ENABLED:  # the same equations fused per target (kernels.risk_kernel)
        prm = risk_params(cfg)
        o = jit.kernels().risk_kernel(jit.f64(p_rel), jit.f64(v_rel), jit.f64(d1), jit.f64(d2),
                                prm[jit.R_FLOOR], prm[jit.R_W_DCPA], prm[jit.R_W_TCPA])
        return Risk(chi=o[0], dcpa=o[1], tcpa=o[2], mu_dcpa=o[3], mu_tcpa=o[4], t1=o[5], t2=o[6], mu_comp=o[7],
                    v_rel_norm=o[8])
    range_ = np.hypot(p_rel[:, 0], p_rel[:, 1])
    v_norm = np.hypot(v_rel[:, 0], v_rel[:, 1])
    v_floored = np.maximum(v_norm, cfg.v_rel_floor_mps)
    chi = chi_angle(p_rel, v_rel)
    dcpa, tcpa = dcpa_tcpa(range_, chi, v_norm, cfg.v_rel_floor_mps)
    md = mu_dcpa(dcpa, d1, d2)
    t1, t2 = t1_t2(dcpa, d1, d2, v_floored)
    mt = mu_tcpa(tcpa, t1, t2)
    mc = mu_comp(md, mt, cfg.w_dcpa, cfg.w_tcpa)
    return Risk(chi=chi, dcpa=dcpa, tcpa=tcpa, mu_dcpa=md, mu_tcpa=mt, t1=t1, t2=t2, mu_comp=mc, v_rel_norm=v_norm)
