"""Golden outputs of the avoidance path: the scenes, and the code that turns them into named arrays.

``tools/record_golden.py`` writes ``tests/golden/avoidance_units.npz`` and ``tests/golden/avoidance_runs.npz``
from these functions; ``tests/test_golden_avoidance.py`` recomputes them and asserts equality bit for bit. The
files were first recorded from the code as it was before the avoidance maths became one implementation
(issue 11: numpy modules + numba kernels + a frozen reference), so they pin today's answers, filtered
selections (transition check, hysteresis, pivot, COLREGS filter) included.

- ``unit_arrays()``: seeded random scenes (1-300 targets, paper and default configs, dense and sparse,
  degenerate rows): risk (Eqs 1-8), obstacles (Eqs 9-14, expanded and not), selection (Eq 15) without a
  filter, with a half-plane filter, with a TransitionCheck filter, over the whole disc (the pivot's call),
  and the time-to-collision matrix.
- ``run_arrays()``: short lockstep runs of paper scenarios in all three modes; every ``Pipeline.decide`` call
  (own ship and active targets) is recorded, plus the run's own track and commands.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.config import load_boat, load_method
from companion.core.risk import assess, d1_d2
from companion.core.selection import Reachable, select_velocity, time_to_collision
from companion.core.transition import TransitionCheck
from companion.core.tvo import expanded_obstacles
from companion.core.types import TargetSet

CFGS = {"paper": load_method("paper"), "default": load_method("default")}
SCALE = {"paper": (0.5, 30.0, 2.0), "default": (3.0, 600.0, 10.0)}  # u_max, range, radius scale
N_SCENES = 160
RISK_FIELDS = ("chi", "dcpa", "tcpa", "mu_dcpa", "mu_tcpa", "t1", "t2", "mu_comp", "v_rel_norm")
OBSTACLE_FIELDS = ("vertices", "normals", "offsets", "tvo", "vb", "vb_mag", "delta_phi")
# (scenario, mode, simulated seconds): short runs that reach close quarters (filtered selections included)
RUNS = (
    ("fig08_head_on", "tvo", 90.0),
    ("fig08_overtake_near", "tvo", 120.0),
    ("fig09_cross_fast", "vo-colregs", 80.0),
    ("fig11_three_targets", "vo", 90.0),
    ("fig12_star", "tvo", 150.0),
    ("fig13_active_four", "tvo", 60.0),
)


def scene(rng, cfg_name, n, dense):
    """One random scene: targets, own velocity, heading, v_d, u_max (as the former equivalence tests built them)."""
    u_max, rng_scale, rad_scale = SCALE[cfg_name]
    cfg = CFGS[cfg_name]
    speed = rng.uniform(0.0, 3.5, n) * u_max
    if dense:  # bench-like: every target within reach κ (U_max + |v_o|)
        rng_m = rng.uniform(0.05, 0.9, n) * cfg.tvo.kappa_s * (u_max + speed)
    else:
        rng_m = rng.uniform(0.02, 1.0, n) * rng_scale
    brg = rng.uniform(-math.pi, math.pi, n)
    p = np.stack([rng_m * np.cos(brg), rng_m * np.sin(brg)], axis=1)
    toward = rng.random(n) < 0.5
    crs = np.where(toward, brg + math.pi + rng.normal(0.0, 0.3, n), rng.uniform(-math.pi, math.pi, n))
    v = speed[:, None] * np.stack([np.cos(crs), np.sin(crs)], axis=1)
    r = rng.uniform(0.3, 1.5, n) * rad_scale
    k = rng.integers(0, 8)
    if k == 0:  # degenerate rows: stationary, overlapping, coincident
        j = rng.integers(0, n, size=max(1, n // 3))
        v[j[: len(j) // 2 + 1]] = 0.0
        p[j[-1]] = 0.3 * r[j[-1]] * np.array([math.cos(brg[0]), math.sin(brg[0])])
        if n > 1:
            p[j[0]] = 0.0
    psi = rng.uniform(-math.pi, math.pi)
    own_speed = rng.choice([0.0, rng.uniform(0.0, 1.0)]) * u_max
    own_v = own_speed * np.array([math.cos(psi), math.sin(psi)])
    psi_d = psi + rng.uniform(-2.0, 2.0)
    v_d = rng.uniform(0.0, 1.2) * u_max * np.array([math.cos(psi_d), math.sin(psi_d)])
    if k == 1:
        v_d = np.zeros(2)
    return TargetSet.of(np.arange(n), p, v, r), own_v, psi, v_d, u_max


def scenes():
    rng = np.random.default_rng(20261218)
    sizes = [1, 1, 2, 3, 4, 5, 8, 10, 10, 15, 20, 30, 50, 100]
    out = []
    for i in range(N_SCENES):
        n = 300 if i % 40 == 39 else sizes[i % len(sizes)]
        out.append((i, "default" if i % 3 else "paper", n, bool(i % 2), "vo" if i % 7 == 3 else "tvo",
                    int(rng.integers(0, 2**31))))
    return out


def starboard(c):
    """A hard half-plane filter (as a COLREGS filter restricts sides)."""
    return c[:, 1] >= -0.2


def _selection(prefix, sel, out):
    out[prefix + "v_r"] = np.asarray(sel.v_r, dtype=float)
    out[prefix + "active"] = np.asarray(sel.active, dtype=bool)
    out[prefix + "meta"] = np.array([float(sel.boxed_in), float(sel.candidates), float(sel.ttc)])


def unit_arrays() -> dict[str, np.ndarray]:
    """Risk, obstacles and selections of every scene, as named arrays."""
    out: dict[str, np.ndarray] = {}
    limits = load_boat("paper_usv").limits
    for i, cfg_name, n, dense, mode, seed in scenes():
        rng = np.random.default_rng(seed)
        tg, own_v, psi, v_d, u_max = scene(rng, cfg_name, n, dense)
        cfg = CFGS[cfg_name]
        key = f"s{i:03d}/"
        d1, d2 = d1_d2(1.0, tg.radius, cfg.risk)
        risk = assess(tg.p, own_v - tg.v, d1, d2, cfg.risk)
        for name in RISK_FIELDS:
            out[key + "risk/" + name] = np.asarray(getattr(risk, name))
        radius_sum = 1.0 + tg.radius + cfg.tvo.margin_m
        obs = expanded_obstacles(tg.p, tg.v, radius_sum, risk.mu_comp, risk.chi, risk.v_rel_norm, cfg.tvo, u_max,
                                 expand=(mode == "tvo"))
        for name in OBSTACLE_FIELDS:
            out[key + "obs/" + name] = np.asarray(getattr(obs, name))
        reach = Reachable(u_max=u_max, heading=psi, sector_half_width=cfg.tvo.sector)
        _selection(key + "sel/", select_velocity(v_d, obs, reach), out)
        _selection(key + "sel_starboard/", select_velocity(v_d, obs, reach, starboard), out)
        _selection(key + "sel_disc/", select_velocity(v_d, obs, dataclasses.replace(reach, sector_half_width=math.pi),
                                                      starboard if i % 2 else None), out)
        near = np.flatnonzero(np.hypot(tg.p[:, 0], tg.p[:, 1]) - radius_sum < 2.0 * radius_sum)
        if near.size:
            tcfg = cfg.tvo
            way = TransitionCheck(tg.p[near], tg.v[near], radius_sum[near], psi, math.hypot(*own_v), limits,
                                  tcfg.min_heading_speed_mps, tcfg.transition_step_s, tcfg.transition_horizon_s,
                                  tcfg.reach_horizon_s, tcfg.reach_slack_m, u_max)
            _selection(key + "sel_transition/", select_velocity(v_d, obs, reach, way), out)
        probe = np.concatenate([v_d[None], own_v[None], rng.normal(0.0, u_max, (6, 2))])
        out[key + "ttc"] = time_to_collision(probe, tg.p, tg.v, radius_sum)
    return out


def run_arrays(runs=RUNS) -> dict[str, np.ndarray]:
    """Every Pipeline.decide of short lockstep runs (own ship and active targets), and each run's track."""
    from companion.core import pipeline as pl
    from sitl.runner import run_lockstep
    from sitl.scenario import load_scenario

    out: dict[str, np.ndarray] = {}
    orig = pl.Pipeline.decide
    for name, mode, duration in runs:
        rec: list = []

        def decide(self, own, targets, _rec=rec):
            d = orig(self, own, targets)
            _rec.append(d.diagnostics)
            return d

        pl.Pipeline.decide = decide
        try:
            log = run_lockstep(load_scenario(name), mode, duration_s=duration, stop_at_goal=False)
        finally:
            pl.Pipeline.decide = orig
        key = f"{name}/{mode}/"
        out[key + "t_us"] = np.array([d.t_us for d in rec], dtype=np.int64)
        out[key + "v_d"] = np.array([d.v_d for d in rec], dtype=float).reshape(-1, 2)
        out[key + "v_r"] = np.array([d.v_r for d in rec], dtype=float).reshape(-1, 2)
        out[key + "u_c_psi_c"] = np.array([(d.u_c, d.psi_c) for d in rec], dtype=float).reshape(-1, 2)
        out[key + "boxed_candidates"] = np.array([(d.boxed_in, d.candidates) for d in rec], dtype=np.int64)
        out[key + "n_targets"] = np.array([len(d.target_ids) for d in rec], dtype=np.int64)
        out[key + "active"] = np.concatenate([np.asarray(d.active, dtype=bool) for d in rec] or [np.zeros(0, bool)])
        for f in ("mu_comp", "dcpa", "tcpa"):
            out[key + f] = np.concatenate([np.asarray(getattr(d, f), dtype=float) for d in rec] or [np.zeros(0)])
        out[key + "encounter"] = np.array([e for d in rec for e in d.encounter], dtype="U16")
        out[key + "own_p_v_psi"] = np.concatenate([log.own.p, log.own.v, log.own.psi[:, None]], axis=1)
        out[key + "thrust_cmd"] = np.asarray(log.thrust_cmd, dtype=float)
        out[key + "log_u_c_psi_c"] = np.stack([log.u_c, log.psi_c], axis=1)
    return out
