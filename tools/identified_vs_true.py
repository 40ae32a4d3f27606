#!/usr/bin/env python3
"""A scenario run twice in lockstep on the same simulated boat: controller given the true vs the identified profile.

    PYTHONPATH=. python tools/identified_vs_true.py SCENARIO PLANT_BOAT CONTROLLER_BOAT [--duration S]

The scenario's own boat entry is replaced: the simulated hull and thrusters are PLANT_BOAT, the pipeline and
controller get CONTROLLER_BOAT. Prints one JSON line: RMS heading error ψ − ψ_c and speed error u − u_c (after
``--settle`` s), the [expect] verdict (collisions, goal, violations, side/type per target) and the encounters.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

import numpy as np


def run(scenario: str, plant_boat: str, controller_boat: str, duration_s: float | None = None):
    import sitl.runner as runner
    from companion.config import load_boat
    from sitl.plant import SimBoat
    from sitl.scenario import load_scenario

    sc = load_scenario(scenario)
    plant = load_boat(plant_boat)
    sc2 = dataclasses.replace(sc, boat=controller_boat)
    orig = runner.SimBoat
    runner.SimBoat = lambda _profile, **kw: SimBoat(plant, **kw)  # the boat on the water is the plant's
    try:
        return sc2, runner.run_lockstep(sc2, "tvo", duration_s=duration_s)
    finally:
        runner.SimBoat = orig


def expect_failures(sc, m) -> list[str]:
    """The scenario's [expect] block against the metrics: a list of what did not hold (empty = passes)."""
    ex, bad = sc.expect, []
    if ex.collisions is not None and m.collisions != ex.collisions:
        bad.append(f"collisions {m.collisions} != {ex.collisions}")
    if ex.goal_reached is not None and m.goal_reached != ex.goal_reached:
        bad.append(f"goal {m.goal_reached} != {ex.goal_reached}")
    if ex.max_violations is not None and m.violations > ex.max_violations:
        bad.append(f"violations {m.violations} > {ex.max_violations}")
    for t in ex.targets:
        mine = [e for e in m.encounters if e.target_id == t.id]
        if not mine:
            bad.append(f"no encounter with {t.id}")
            continue
        e = mine[0]
        if t.encounter is not None and e.type != t.encounter.replace("_", "-"):
            bad.append(f"{t.id}: type {e.type}")
        if t.side is not None and e.side != t.side:
            bad.append(f"{t.id}: side {e.side} != {t.side}")
        if t.astern is not None and e.crossed_ahead is t.astern:
            bad.append(f"{t.id}: crossed_ahead {e.crossed_ahead}")
    return bad


def tracking(log, settle_s: float = 10.0) -> dict:
    k = (log.t >= settle_s) & np.isfinite(log.psi_c) & np.isfinite(log.u_c)
    e_psi = (log.own.psi[k] - log.psi_c[k] + math.pi) % (2 * math.pi) - math.pi
    e_u = log.u[k] - log.u_c[k]
    return {"rms_heading_deg": float(np.degrees(np.sqrt(np.mean(e_psi**2)))),
            "rms_speed_mps": float(np.sqrt(np.mean(e_u**2)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("plant_boat")
    ap.add_argument("controller_boat")
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args(argv)
    from companion.analysis.metrics import evaluate

    sc, log = run(args.scenario, args.plant_boat, args.controller_boat, args.duration)
    m = evaluate(log, sc.method_config())
    print(json.dumps({"scenario": sc.name, "plant": args.plant_boat, "controller": args.controller_boat,
                      **{k: round(v, 4) for k, v in tracking(log).items()}, "expect_failures": expect_failures(sc, m),
                      "encounters": [{"target": e.target_id, "type": e.type, "side": e.side,
                                      "cpa_m": round(float(e.separation_m), 1)} for e in m.encounters]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
