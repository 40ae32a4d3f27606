"""Cost of the close-quarters transition check in one avoidance decision (Pipeline.decide), paper scale.

    python tools/bench_transition.py [--reps 300]

Times ``Pipeline.decide`` for one target far out (no check) and the same target in close quarters (the
check runs on every candidate chunk), with the check on and off, in one run (compare the ratios; the
machine is shared). Prints median µs per decision.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import time

import numpy as np

from companion.config import load_boat, load_method
from companion.core.guidance import Route
from companion.core.pipeline import Pipeline
from companion.core.types import OwnState, TargetSet


def _median_us(method, boat, target: TargetSet, reps: int) -> float:
    own = OwnState(t_us=0, x=0.0, y=0.0, vn=0.0, ve=0.5, psi=math.pi / 2, r=0.0, pos_t_us=0, att_t_us=0)
    pipe = Pipeline(method, boat, Route(np.array([[0.0, 0.0], [0.0, 200.0]])))
    pipe.decide(own, target)  # warm-up (numba compile, caches)
    times = []
    for k in range(reps):
        t0 = time.perf_counter()
        pipe.decide(dataclasses.replace(own, t_us=k * 100_000), target)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args(argv)
    method, boat = load_method("paper"), load_boat("paper_usv")
    off = dataclasses.replace(method, tvo=dataclasses.replace(method.tvo, transition_horizon_s=0.0))
    # a target crossing from starboard: 9 m off (close quarters, gap < R = 7 m) and 60 m off
    close = TargetSet.of([7], [[6.0, 6.7]], [[0.0, -0.4]], [4.5])
    far = TargetSet.of([7], [[40.0, 44.7]], [[0.0, -0.4]], [4.5])
    for name, tg in (("far (no check)", far), ("close quarters", close)):
        on_us = _median_us(method, boat, tg, args.reps)
        off_us = _median_us(off, boat, tg, args.reps)
        print(f"{name:16s}: check on {on_us:8.0f} µs, off {off_us:8.0f} µs, ratio {on_us / off_us:4.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
