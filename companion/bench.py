"""Benchmarks (`companion bench`): timings are reported, never asserted in tests (DESIGN §9).

``bench_avoidance`` times one full ``avoid()`` step (risk -> expansion -> selection) for N targets,
all placed within reach κ·(U_max + |v_o|) so that none is pruned.
"""

from __future__ import annotations

import importlib
import json
import math
import time

import numpy as np

from companion.config import load_method
from companion.core.tvo import avoid
from companion.core.types import TargetSet

CORE_SIZES = (1, 10, 100, 1000)


def _scene(n_targets, rng, cfg, u_max):
    """N targets at 5-10 m/s on random courses, each within κ·(U_max + |v_o|) of own ship (none pruned)."""
    kappa = cfg.tvo.kappa_s
    speed = rng.uniform(5.0, 10.0, n_targets)
    reach = kappa * (u_max + speed)
    rng_m = rng.uniform(0.15, 0.9, n_targets) * reach
    brg = rng.uniform(-math.pi, math.pi, n_targets)
    p = np.stack([rng_m * np.cos(brg), rng_m * np.sin(brg)], axis=1)
    course = rng.uniform(-math.pi, math.pi, n_targets)
    v = speed[:, None] * np.stack([np.cos(course), np.sin(course)], axis=1)
    return TargetSet.of(np.arange(n_targets), p, v, rng.uniform(5.0, 20.0, n_targets))


def bench_avoidance(n_targets: int, ticks: int = 200, seed: int = 0, method: str = "default") -> dict:
    """Median/p99 wall time of ``avoid()`` in µs for ``n_targets`` over ``ticks`` random scenes."""
    cfg = load_method(method)
    rng = np.random.default_rng(seed)
    u_max = 3.0
    scenes = [_scene(n_targets, rng, cfg, u_max) for _ in range(max(ticks, 1))]
    own_v = np.array([2.0, 0.0])
    times, cands, boxed = [], [], []
    avoid(np.zeros(2), own_v, 0.0, 1.5, scenes[0], own_v, cfg, u_max, "tvo")  # warm-up
    for tg in scenes:
        t0 = time.perf_counter_ns()
        res = avoid(np.zeros(2), own_v, 0.0, 1.5, tg, own_v, cfg, u_max, "tvo")
        times.append(time.perf_counter_ns() - t0)
        cands.append(res.selection.candidates)
        boxed.append(res.selection.boxed_in)
    us = np.array(times) / 1e3
    med = float(np.median(us))
    return {
        "targets": int(n_targets),
        "median_us": round(med, 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "us_per_target": round(med / max(n_targets, 1), 2),
        "candidates": int(np.median(cands)),
        "boxed_in_frac": round(float(np.mean(boxed)), 3),  # scenes with no free reachable velocity
    }


def _control(ticks: int) -> dict:
    try:
        mod = importlib.import_module("companion.core.control_bench")
    except ImportError:
        return {}
    fn = getattr(mod, "bench_control", None)
    if fn is None:
        return {}
    try:
        try:
            return fn(ticks=ticks)
        except TypeError:
            return fn()
    except Exception as exc:  # another module's benchmark must not break this one
        return {"error": f"{type(exc).__name__}: {exc}"}


def main(argv=None) -> int:
    from companion.cliargs import ArgParser, nonneg_int, positive_int

    ap = ArgParser(prog="companion bench", description="Time the avoidance core.")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--ticks", type=positive_int, default=200, help="timed calls per size")
    ap.add_argument("--seed", type=nonneg_int, default=0)
    ap.add_argument("--sizes", type=positive_int, nargs="*", default=list(CORE_SIZES))
    args = ap.parse_args(argv)
    rows = [bench_avoidance(n, ticks=args.ticks if n < 1000 else max(1, args.ticks // 4), seed=args.seed) for n in args.sizes]
    out = {"core": rows, "control": _control(args.ticks)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{'targets':>8} {'median µs':>10} {'p99 µs':>10} {'µs/target':>10} {'candidates':>10}")
        for r in rows:
            print(f"{r['targets']:>8} {r['median_us']:>10} {r['p99_us']:>10} {r['us_per_target']:>10} {r['candidates']:>10}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
