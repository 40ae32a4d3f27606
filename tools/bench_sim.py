"""Lockstep simulation speed: × real time of ``sitl.runner.run_lockstep`` on fig08_head_on (one target) and
fig12_star (three targets), with the share of the avoidance layer (``Pipeline.decide``) in it.

    python tools/bench_sim.py [--duration 120] [--json] [scenario ...]

× real time is simulated seconds per second, from wall time and from this process's CPU time (the CPU
figure is the steadier one on a shared machine). Timings are reported, never asserted.
"""

from __future__ import annotations

import argparse
import json
import time

from companion.core.pipeline import Pipeline
from sitl.runner import run_lockstep
from sitl.scenario import load_scenario

DEFAULT = ("fig08_head_on", "fig12_star")


def bench_scenario(name: str, duration_s: float = 120.0, method: str = "tvo") -> dict:
    """One run of ``name`` for ``duration_s`` simulated seconds (not stopping at the goal)."""
    sc = load_scenario(name)
    decide = Pipeline.decide
    spent = [0.0, 0]

    def timed(self, own, targets):
        t0 = time.process_time()
        try:
            return decide(self, own, targets)
        finally:
            spent[0] += time.process_time() - t0
            spent[1] += 1

    Pipeline.decide = timed
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        log = run_lockstep(sc, method=method, duration_s=duration_s, stop_at_goal=False)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    finally:
        Pipeline.decide = decide
    sim = log.sim_time_s
    steps = round(sim / sc.dt_s)
    return {
        "scenario": name,
        "targets": len(sc.traffic),
        "sim_s": round(sim, 3),
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "x_real_time_wall": round(sim / wall, 1),
        "x_real_time_cpu": round(sim / cpu, 1),
        "us_per_step_cpu": round(cpu / max(steps, 1) * 1e6, 1),
        "avoidance_calls": spent[1],
        "avoidance_us_per_call_cpu": round(spent[0] / max(spent[1], 1) * 1e6, 1),
        "avoidance_share_cpu": round(spent[0] / cpu, 3),
    }


def bench_plant(steps: int = 5000, boat: str = "paper_usv") -> float:
    """Median µs of one SimBoat step (thrusters + 3-DOF RK4) at dt = 0.01 s."""
    from companion.config import load_boat
    from sitl.plant import SimBoat

    b = SimBoat(load_boat(boat), nu0=(0.5, 0.0, 0.0))
    t = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        b.step(0.4, 0.3, 0.01)
        t.append(time.perf_counter_ns() - t0)
    t.sort()
    return t[len(t) // 2] / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(DEFAULT))
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run")
    ap.add_argument("--method", default="tvo")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = [bench_scenario(n, args.duration, args.method) for n in args.scenarios]
    plant_us = bench_plant()
    if args.json:
        print(json.dumps({"runs": rows, "plant_step_median_us": round(plant_us, 1)}))
    else:
        print(f"{'scenario':<16} {'tgt':>3} {'sim s':>6} {'×RT wall':>9} {'×RT cpu':>8} {'µs/step':>8} "
              f"{'avoid µs':>9} {'avoid %':>8}")
        for r in rows:
            print(f"{r['scenario']:<16} {r['targets']:>3} {r['sim_s']:>6.0f} {r['x_real_time_wall']:>9} "
                  f"{r['x_real_time_cpu']:>8} {r['us_per_step_cpu']:>8} {r['avoidance_us_per_call_cpu']:>9} "
                  f"{100 * r['avoidance_share_cpu']:>7.0f}%")
        print(f"plant step (thrusters + RK4) median: {plant_us:.1f} µs")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
