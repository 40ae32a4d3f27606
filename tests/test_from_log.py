"""`companion sim --from-log`: a logged encounter run again against the plant.

The log (written as MAVProxy writes one) holds a head-on meeting at sea scale that own ship resolved by
the rule: a 5 m/s ship on the reciprocal course, own ship (2 m/s north) altering 30 m to starboard and
passing port to port. Re-run in SITL from the log with the default method, the encounter must come out
the same: head-on, passed port to port, no collision; the target follows its recorded track exactly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
from synthetic_logs import write_pymavlink_tlog

ROOT = Path(__file__).resolve().parent.parent


def own_starboard(t: float) -> tuple[float, float]:
    """North at 2 m/s, easing 30 m to starboard between t = 20 s and 50 s, back by t = 90 s."""
    e = 30.0 * float(np.clip((t - 20.0) / 30.0, 0.0, 1.0)) - 30.0 * float(np.clip((t - 60.0) / 30.0, 0.0, 1.0))
    return 2.0 * t, e


def ship(t: float) -> tuple[float, float]:
    return 400.0 - 5.0 * t, 0.0


def _sim(*args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "companion.cli", "sim", *args], capture_output=True, text=True,
                          timeout=600, env=env, cwd=ROOT)


def test_from_log_reproduces_the_encounter_class_and_side(tmp_path):
    log = tmp_path / "trial.tlog"
    write_pymavlink_tlog(log, own=own_starboard, ship=ship, ship_v=(-5.0, 0.0), duration_s=100.0)
    scen = tmp_path / "again.toml"
    r = _sim("--from-log", str(log), "--scenario-out", str(scen), "--json", str(tmp_path / "m.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    sc = tomllib.loads(scen.read_text())
    (tgt,) = sc["traffic"]
    assert tgt["behaviour"]["kind"] == "track" and len(tgt["behaviour"]["times_s"]) >= 90
    assert sc["own"]["start"] == [0.0, 0.0] and abs(sc["own"]["speed_mps"] - 2.0) < 0.05
    out = json.loads((tmp_path / "m.json").read_text())
    (e,) = out["encounters"]
    assert e["type"] == "head-on" and e["side"] == "port" and not e["collision"], e
    assert out["collisions"] == 0


def test_from_log_errors_are_one_line(tmp_path):
    r = _sim("--from-log", str(tmp_path / "nope.tlog"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    log = tmp_path / "trial.tlog"
    write_pymavlink_tlog(log, own=own_starboard, ship=ship, ship_v=(-5.0, 0.0), duration_s=30.0)
    r = _sim("--from-log", str(log), "--t0", "50", "--t1", "60")
    assert r.returncode == 2 and "window" in r.stderr and r.stderr.count("\n") == 1
