#!/usr/bin/env python3
"""Measure the daemon's real-time loop against the SITL vehicle: loop rate, overruns, latency (median, p99).

Runs a scenario over MAVLink (`sitl.mavlink_run.run_over_mavlink`: `sitl vehicle` + `companion run` as two
processes over UDP on 127.0.0.1) at speedup 1 (real time) for ``--duration`` seconds and prints the daemon's
own counters (`companion run --stats`):

- loop rate: control ticks per second of daemon time (nominal: the method's control.dt_s, 100 Hz);
- overruns: ticks that started a whole period late (the schedule then restarts);
- latency: a new GLOBAL_POSITION_INT received -> the tick that used it finished (decision made, setpoint
  sent when due), and position received -> the first setpoint sent after it (includes waiting for the
  setpoint schedule, output.rate_hz); median and 99th percentile.

    python tools/measure_daemon.py                       # sea_head_on_ship, rc_override, 60 s
    python tools/measure_daemon.py --mode guided_velocity --duration 30 --json out/daemon_stats.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl.mavlink_run import run_over_mavlink  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="sea_head_on_ship")
    ap.add_argument("--method", default="tvo", choices=("tvo", "vo", "vo-colregs"))
    ap.add_argument("--mode", default="rc_override", choices=("rc_override", "guided_velocity", "attitude_target"))
    ap.add_argument("--duration", type=float, default=60.0, help="seconds (real time at speedup 1)")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--workdir", default=None, help="keep the config, logs and records here")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    load0 = os.getloadavg()
    log = run_over_mavlink(sc, args.method, duration_s=args.duration, speedup=args.speedup, output_mode=args.mode,
                           workdir=args.workdir, stop_at_goal=False)
    s = log.extra.get("daemon", {})
    load1 = os.getloadavg()
    if not s:
        print("no daemon stats (did the daemon exit cleanly?)", file=sys.stderr)
        return 1
    out = {"scenario": sc.name, "method": args.method, "output_mode": args.mode, "speedup": args.speedup,
           "cores": os.cpu_count(), "loadavg_before": load0[0], "loadavg_after": load1[0],
           "failsafes": log.extra.get("daemon_failsafes"), **s}
    print(f"daemon against sitl vehicle: {sc.name}, {args.mode}, speedup {args.speedup:g}, {s['run_s']:.1f} s of "
          f"daemon time, {os.cpu_count()} cores, load average {load0[0]:.2f} -> {load1[0]:.2f}")
    print(f"  loop rate       {s['loop_hz']:.1f} Hz (nominal {s['nominal_hz']:.0f} Hz), {s['ticks']} ticks, "
          f"max tick {s['max_tick_ms']:.1f} ms")
    print(f"  overruns        {s['overruns']} ({100.0 * s['overruns'] / max(s['ticks'], 1):.2f} % of ticks); "
          f"late inputs {s['late_inputs']}; errors {s['errors']}; failsafes {out['failsafes']}")
    print(f"  latency         position in -> tick done: median {s['latency_median_ms']:.2f} ms, p99 "
          f"{s['latency_p99_ms']:.2f} ms, max {s['latency_max_ms']:.2f} ms ({s['latency_n']} samples)")
    print(f"  setpoint lat.   position in -> next setpoint out: median {s['setpoint_latency_median_ms']:.2f} ms, "
          f"p99 {s['setpoint_latency_p99_ms']:.2f} ms ({s['setpoint_latency_n']} samples); setpoints "
          f"{s['setpoints']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
