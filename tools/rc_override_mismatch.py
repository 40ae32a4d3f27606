#!/usr/bin/env python3
"""rc_override on a boat the daemon's profile does not fit, over MAVLink (`sitl vehicle` + `companion run`).

    PYTHONPATH=. python tools/rc_override_mismatch.py --daemon-boat otter [--scenario tests/data/unlike_head_on_ship.toml]

The vehicle simulates the scenario's boat (unlike_otter: half the Otter's mass, twice its thrust); the daemon
is given ``--daemon-boat`` instead (the profile it believes). Prints, from the vehicle's truth record after
``--settle`` s: heading rate RMS and peak, speed range, thrust-command total variation per second and the
fraction of samples with a thruster at full command — the numbers of docs/identification.md.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys

import numpy as np


def measure(log, settle_s: float) -> dict:
    k = log.t >= settle_s
    t = log.t[k]
    psi = np.unwrap(log.own.psi[k])
    r = np.gradient(psi, t)
    u = log.u[k]
    c = log.thrust_cmd[k]
    tv = float(np.abs(np.diff(c, axis=0)).sum(axis=0).mean() / (t[-1] - t[0]))
    cpa = {}
    for tr in log.targets:
        d = np.hypot(*(log.own.p - tr.p).T)
        cpa[tr.name or str(tr.vessel_id)] = round(float(d.min()), 1)
    return {"duration_s": round(float(t[-1] - t[0]), 1), "yaw_rate_rms_dps": round(math.degrees(float(np.sqrt(np.mean(r * r)))), 2),
            "yaw_rate_peak_dps": round(math.degrees(float(np.abs(r).max())), 1),
            "speed_min_mps": round(float(u.min()), 2), "speed_max_mps": round(float(u.max()), 2),
            "cmd_tv_per_s": round(tv, 3), "full_cmd_frac": round(float((np.abs(c) > 0.99).any(axis=1).mean()), 3),
            "goal": bool(log.goal_reached), "cpa_m": cpa}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--daemon-boat", required=True, help="boat profile name or path the daemon is given")
    ap.add_argument("--scenario", default="tests/data/unlike_head_on_ship.toml")
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--speedup", type=float, default=2.0)
    ap.add_argument("--settle", type=float, default=20.0)
    ap.add_argument("--workdir", default=None, help="keep the run's files here")
    args = ap.parse_args(argv)
    import sitl.mavlink_run as mr
    from sitl.scenario import load_scenario

    orig = mr.daemon_config_text

    def patched(*a, **kw):
        return re.sub(r"^boat = .*$", f"boat = {json.dumps(args.daemon_boat)}", orig(*a, **kw), count=1, flags=re.M)

    mr.daemon_config_text = patched
    sc = load_scenario(args.scenario)
    log = mr.run_over_mavlink(sc, duration_s=args.duration, speedup=args.speedup, stop_at_goal=False,
                             workdir=args.workdir)
    print(json.dumps({"scenario": sc.name, "true_boat": sc.boat, "daemon_boat": args.daemon_boat,
                      **measure(log, args.settle),
                      "daemon_loop": {k: v for k, v in log.extra.get("daemon", {}).items()
                                      if any(w in k for w in ("hz", "overrun", "ticks"))}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
