"""`companion fuzz`: a smoke run of the real command, the harness's crash handling, and the crash it found.

The full run (100,000 cases) is a command, not a test: README "Fuzzing".
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

from pymavlink.dialects.v20 import ardupilotmega as mav

from companion import fuzz
from companion.core.geometry import wrap_angle


def test_fuzz_smoke_run_has_no_crash_and_counts_rejections(tmp_path):
    """300 cases over the four targets through the console command: 0 crashes, rejections counted per
    target, and the MAVLink and NMEA inputs are not all rejected (the generators reach the decoders)."""
    res = subprocess.run([sys.executable, "-m", "companion.cli", "fuzz", "--cases", "300", "--seed", "1", "--json",
                          "--quiet", "--crash-dir", str(tmp_path)], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    out = json.loads(res.stdout)
    kinds = {k["kind"]: k for k in out["kinds"]}
    assert set(kinds) == set(fuzz.KINDS)
    assert out["total"]["cases"] == 300 and out["total"]["crashes"] == 0
    for k in kinds.values():
        assert k["cases"] > 0 and k["crashes"] == 0, k
        assert k["rejected"] > 0, k  # bad inputs were generated and the code rejected them
    for name in ("mavlink", "nmea"):
        assert kinds[name]["rejected"] < kinds[name]["cases"], kinds[name]  # and good ones were accepted
    assert not list(tmp_path.glob("fuzz-crash-*"))


class _Raising:
    """A target whose code under test raises for inputs starting with 0xFF (the harness's own test)."""

    name = "mavlink"

    def __init__(self):
        self.closed = 0

    def baseline(self):
        pass

    def make(self, wild):
        return bytes([wild.rng.choice((0x00, 0xFF))]) + wild.rng.randbytes(3)

    def run(self, data):
        if data[0] == 0xFF:
            raise ZeroDivisionError("boom")
        return data[1] % 2 == 0

    def close(self):
        self.closed += 1


def test_harness_counts_and_saves_crashes(tmp_path, monkeypatch):
    monkeypatch.setattr(fuzz, "_target", lambda kind: _Raising())
    r = fuzz.fuzz_kind("mavlink", 200, 5, tmp_path)
    assert r.cases == 200
    assert 0 < r.crashes < 200 and r.errors == {"ZeroDivisionError": r.crashes}
    saved = tmp_path / "fuzz-crash-mavlink.bin"
    assert r.first_crash == str(saved) and saved.read_bytes()[0] == 0xFF
    assert "ZeroDivisionError: boom" in saved.with_suffix(".txt").read_text()
    assert 0 < r.rejected < r.cases - r.crashes


def test_attitude_with_infinite_yaw_is_rejected_not_a_crash():
    """Found by `companion fuzz`: ATTITUDE yaw = +inf made MavlinkLink.own_state raise (math.fmod in
    wrap_angle), which fails the daemon's tick. Now own state has psi NaN, which the daemon rejects."""
    assert math.isnan(wrap_angle(math.inf)) and math.isnan(wrap_angle(-math.inf)) and math.isnan(wrap_angle(math.nan))
    from companion.fuzz_mavlink import AUTOPILOT_COMPID, AUTOPILOT_SYSID, MavlinkTarget

    t = MavlinkTarget()
    try:
        t.baseline()
        ap = mav.MAVLink(None, AUTOPILOT_SYSID, AUTOPILOT_COMPID)
        for yaw in (math.inf, -math.inf, math.nan):
            assert t.run(mav.MAVLink_attitude_message(1, 0.0, 0.0, yaw, 0.0, 0.0, 0.0).pack(ap)) is False
        t.baseline()  # and a good attitude afterwards is used again
        assert t.run(mav.MAVLink_attitude_message(2, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0).pack(ap)) is True
    finally:
        t.close()
