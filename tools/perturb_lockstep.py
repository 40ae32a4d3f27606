#!/usr/bin/env python3
"""How far one lockstep run moves under each difference an over-MAVLink run has (docs/results.md).

    python tools/perturb_lockstep.py [SCENARIO ...]

Per scenario (default fig08_head_on, fig09_cross_fast): the lockstep run as is, then with one change at a
time that mimics the MAVLink path, and the first encounter's separation, side and verdict:

- ``hold20ms``: the thruster command changes only every 20 ms (the old 50 Hz rc_override stream);
- ``pwm``: commands quantised to rc_override's 1 µs in 400 µs per unit;
- ``quantised``: position to GLOBAL_POSITION_INT's 1e-7 deg (here: 1.1 cm north, 0.56 cm east) and velocity
  to its cm/s;
- ``stamp_rx``: the own-state sample times are the arrival times (the daemon stamps a MAVLink sample when it
  receives it; lockstep passes the sensor's sample time, before its latency);
- ``seed+1``: the next seed (other sensor and AIS noise): the scale of what chance alone does.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path


def run(name: str, variant: str):
    import sitl.sensors as sensors
    from companion.analysis.metrics import evaluate
    from companion.core import pipeline as pl
    from companion.core.types import ThrusterCommand
    from sitl.runner import run_lockstep
    from sitl.scenario import load_scenario

    sc = load_scenario(name)
    orig_step, orig_own = pl.Pipeline.step, sensors.SensorModel.own_state
    held = {}

    def step(self, own, targets):
        tick = orig_step(self, own, targets)
        c = tick.command
        if variant == "hold20ms":
            if own.t_us % 20000 == 0 or "cmd" not in held:
                held["cmd"] = c
            c = held["cmd"]
        elif variant == "pwm":
            c = ThrusterCommand(c.t_us, round(c.left * 400) / 400, round(c.right * 400) / 400, c.saturated)
        return dataclasses.replace(tick, command=c)

    def own_state(self, t_us):
        o = orig_own(self, t_us)
        if o is None:
            return o
        if variant == "quantised":
            return dataclasses.replace(o, x=round(o.x / 0.0111) * 0.0111, y=round(o.y / 0.00556) * 0.00556,
                                       vn=round(o.vn, 2), ve=round(o.ve, 2))
        if variant == "stamp_rx":
            key = (o.pos_t_us, o.att_t_us)
            if held.get("key") != key:  # a new sample arrived at this tick
                if held.get("key", (None, None))[0] != o.pos_t_us:
                    held["pos_rx"] = t_us
                if held.get("key", (None, None))[1] != o.att_t_us:
                    held["att_rx"] = t_us
                held["key"] = key
            return dataclasses.replace(o, pos_t_us=held["pos_rx"], att_t_us=held["att_rx"])
        return o

    pl.Pipeline.step, sensors.SensorModel.own_state = step, own_state
    try:
        seed = sc.seed + 1 if variant == "seed+1" else sc.seed
        m = evaluate(run_lockstep(sc, "tvo", seed), sc.method_config())
    finally:
        pl.Pipeline.step, sensors.SensorModel.own_state = orig_step, orig_own
    return m


def main(argv=None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or ["fig08_head_on", "fig09_cross_fast"]
    print("| scenario | variant | sep m | side | verdict |")
    print("|---|---|---|---|---|")
    for name in names:
        for variant in ("as is", "hold20ms", "pwm", "quantised", "stamp_rx", "seed+1"):
            m = run(name, variant)
            e = m.encounters[0] if m.encounters else None
            verdict = "-" if e is None else ("COLLISION" if e.collision else (e.violation_reason or "ok"))
            print(f"| {name} | {variant} | {e.separation_m:.2f} | {e.side} | {verdict} |" if e else
                  f"| {name} | {variant} | - | - | no encounter |", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main())
