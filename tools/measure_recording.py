"""Flight-recorder figures for the README: log size per hour at the default rates and replay speed.

Runs `sitl vehicle` + `companion run` (two processes, real time unless --speedup) for --seconds of daemon
time on a head-on scenario, then replays the log with `companion replay --check` and reports:
bytes per hour of daemon time, messages per second by type, the daemon's loop rate (from its --stats), and
replay speed as daemon seconds per wall second (and per CPU second of the replaying process).

    python tools/measure_recording.py [--scenario sea_head_on_ship] [--seconds 60] [--speedup 1] [--json FILE]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from companion.recording import read_tlog  # noqa: E402
from sitl import mavlink_run as mr  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402
from sitl.vehicle import free_udp_port  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="sea_head_on_ship")
    ap.add_argument("--seconds", type=float, default=60.0, help="daemon time recorded, s")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    with tempfile.TemporaryDirectory(prefix="measure-rec-") as tmp:
        tmp = Path(tmp)
        port = free_udp_port()
        (tmp / "d.toml").write_text(mr.daemon_config_text(load_scenario(args.scenario), "tvo", port))
        veh = subprocess.Popen([sys.executable, "-m", "sitl.cli", "vehicle", "--scenario", args.scenario, "--out",
                                f"udpout:127.0.0.1:{port}", "--start-when-driven", "--speedup", str(args.speedup),
                                "--duration", str(args.seconds * 3)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, env=env)
        try:
            run = subprocess.run([sys.executable, "-m", "companion.cli", "run", "--config", str(tmp / "d.toml"),
                                  "--time-scale", str(args.speedup), "--duration", str(args.seconds), "--log-dir",
                                  str(tmp / "logs"), "--stats", str(tmp / "stats.json")], capture_output=True,
                                 text=True, env=env, timeout=args.seconds / args.speedup + 300)
        finally:
            veh.terminate()
            veh.wait(20)
        if run.returncode != 0:
            print(run.stdout + run.stderr, file=sys.stderr)
            return 1
        (log,) = (tmp / "logs").glob("*.tlog")
        size = log.stat().st_size
        res = read_tlog(log)
        span = (res.entries[-1][0] - res.entries[0][0]) / 1e6
        counts = collections.Counter(m.get_type() for _, m in res.entries)
        stats = json.loads((tmp / "stats.json").read_text())
        t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
        rep = subprocess.run([sys.executable, "-m", "companion.cli", "replay", str(log), "--check"],
                             capture_output=True, text=True, env=env, timeout=3600)
        wall = time.perf_counter() - t0
        cpu = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - c0
    out = {
        "scenario": args.scenario, "daemon_s": span, "speedup": args.speedup, "bytes": size,
        "mb_per_hour": size / span * 3600 / 1e6, "loop_hz": stats.get("loop_hz"),
        "messages_per_s": {k: round(v / span, 1) for k, v in counts.most_common()},
        "replay_ok": rep.returncode == 0, "replay_wall_s": wall, "replay_cpu_s": cpu,
        "replay_x_wall": span / wall, "replay_x_cpu": span / cpu if cpu > 0 else None,
    }
    print(f"{args.scenario}: {span:.0f} s of daemon time (loop {out['loop_hz']} Hz): {size / 1e6:.2f} MB "
          f"= {out['mb_per_hour']:.1f} MB per hour; replay {'bit-exact' if out['replay_ok'] else 'DIFFERS'} in "
          f"{wall:.1f} s wall ({out['replay_x_wall']:.1f}x real time; {cpu:.1f} s CPU, "
          f"{out['replay_x_cpu'] or float('nan'):.1f}x)")
    print("messages/s:", ", ".join(f"{k} {v}" for k, v in out["messages_per_s"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0 if out["replay_ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
