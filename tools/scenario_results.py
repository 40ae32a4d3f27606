#!/usr/bin/env python3
"""Per-scenario results table (docs/results.md): every config/scenarios/*.toml with an [expect] block, tvo, own seed.

    python tools/scenario_results.py [--method tvo] [--markdown]

One lockstep run per scenario, judged by companion.analysis.metrics.evaluate; one row per encounter: target,
class, side at CPA, ahead/astern (crossing classes), CPA and separation above r_R + r_o, collision, violation.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def rows(method: str = "tvo"):
    from companion.analysis.metrics import evaluate
    from sitl.runner import run_lockstep
    from sitl.scenario import list_scenarios, load_scenario

    for name in list_scenarios():
        sc = load_scenario(name)
        e = sc.expect
        if not (any(v is not None for v in (e.collisions, e.goal_reached, e.max_violations, e.min_encounters))
                or e.targets):
            continue
        t0 = time.perf_counter()
        m = evaluate(run_lockstep(sc, method), sc.method_config())
        yield name, m, time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--method", default="tvo")
    args = p.parse_args(argv)
    print("| scenario | target | class | side | ahead/astern | CPA m | sep m | collision | violation |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, m, wall in rows(args.method):
        for e in m.encounters:
            aa = {True: "ahead", False: "astern", None: "-"}[e.crossed_ahead]
            print(f"| {name} | {e.target_name or e.target_id} | {e.type} | {e.side} | {aa} | {e.cpa_m:.2f} | "
                  f"{e.separation_m:.2f} | {'YES' if e.collision else 'no'} | {e.violation_reason or '-'} |")
        if not m.encounters:
            print(f"| {name} | - | (no encounter) | | | | | | |")
        print(f"<!-- {name}: {m.collisions} collisions, {m.violations} violations, goal {m.goal_reached}, "
              f"x{m.sim_time_s / max(wall, 1e-9):.1f} real time -->", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main())
