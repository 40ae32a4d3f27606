#!/usr/bin/env python3
"""A scenario run twice in lockstep on the same simulated boat: controller given the true vs the identified profile.

    PYTHONPATH=. python tools/identified_vs_true.py SCENARIO PLANT_BOAT CONTROLLER_BOAT [--duration S]

The scenario's own boat entry is replaced: the simulated hull and thrusters are PLANT_BOAT, the pipeline and
controller get CONTROLLER_BOAT. Prints one JSON line: RMS heading error ψ − ψ_c and speed error u − u_c (after
``--settle`` s), the [expect] verdict (collisions, goal, violations, side/type per target) and the encounters.
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("plant_boat")
    ap.add_argument("controller_boat")
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args(argv)
    from companion.analysis.metrics import evaluate
    from companion.identify_check import expect_failures, run, tracking

    sc, log = run(args.scenario, args.plant_boat, args.controller_boat, args.duration)
    m = evaluate(log, sc.method_config())
    print(json.dumps({"scenario": sc.name, "plant": args.plant_boat, "controller": args.controller_boat,
                      **{k: round(v, 4) for k, v in tracking(log).items()}, "expect_failures": expect_failures(sc, m),
                      "encounters": [{"target": e.target_id, "type": e.type, "side": e.side,
                                      "separation_m": round(float(e.separation_m), 1)} for e in m.encounters]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
