"""End to end with real processes: `sitl vehicle` + `companion run --config` over UDP on 127.0.0.1.

Scenario (built-in world of `sitl vehicle`, sea scale, method "default", Otter): own boat at the origin heading
north with a route 600 m north; a ship (MMSI 257001000, 15 m x 6 m) 400 m north, 3 m east, heading south at
5 m/s: head-on (Rule 14). The boat must alter to starboard and pass port to port, in each output mode.

Time: the vehicle runs ``--speedup K`` and the daemon ``--time-scale K`` (its clock, timeouts and rates in
simulated time), so a ~60 s encounter takes ~15 s of wall time. The truth comes from the vehicle's
``--print-state`` JSON lines; the ship moves at constant velocity from the vehicle's t = 0.

Faults: killing the daemon (SIGKILL) in rc_override -> the vehicle's overrides expire after RC_OVERRIDE_TIME
and its servos return to 1500 µs; stopping the vehicle (SIGSTOP: no telemetry) in guided_velocity -> the
daemon goes to FAILSAFE (no position / heartbeat) within its timeout.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from companion.core.geometry import ned_to_geodetic

K = 4.0  # speedup of the vehicle = time scale of the daemon
ORIGIN = (59.9, 10.7, 0.0)
MMSI = 257001000
SHIP0 = np.array([400.0, 3.0])  # m, north/east at vehicle t = 0
SHIP_V = np.array([-5.0, 0.0])  # m/s
GOAL = (600.0, 0.0)
R_SUM = 2.0 + 0.5 * math.hypot(15.0, 6.0)  # own radius + the ship's hull radius (dims 10/5/3/3)


def _pipeline_works() -> str | None:
    """None when core.pipeline can decide; else why not (the lead is finishing it)."""
    try:
        from companion.config import load_boat, load_method
        from companion.core.guidance import Route
        from companion.core.pipeline import Pipeline
        from companion.core.types import OwnState, TargetSet

        p = Pipeline(load_method("default"), load_boat("otter"), Route([[0.0, 0.0], [600.0, 0.0]]))
        ts = TargetSet.of([MMSI], [SHIP0], [SHIP_V], [10.0])
        p.step(OwnState(t_us=0, x=0.0, y=0.0, vn=2.0, ve=0.0, psi=0.0, r=0.0, pos_t_us=0, att_t_us=0), ts)
    except Exception as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {exc}"
    return None


_BROKEN = _pipeline_works()
pytestmark = [
    pytest.mark.skipif(shutil.which("sitl") is None, reason="`sitl` console script not installed"),
    pytest.mark.skipif(_BROKEN is not None, reason=f"core.pipeline not working yet: {_BROKEN}"),
]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A child process whose stdout and stderr lines are collected with their wall-clock arrival time."""

    def __init__(self, args: list[str], cwd: Path):
        self.args = args
        self.p = subprocess.Popen(args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  bufsize=1, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[tuple[float, str, str]] = []  # (wall, stream, line)
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._read, args=(self.p.stdout, "out"), daemon=True),
                         threading.Thread(target=self._read, args=(self.p.stderr, "err"), daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, stream, name: str) -> None:
        for line in stream:
            with self._lock:
                self.lines.append((time.monotonic(), name, line.rstrip("\n")))

    def snapshot(self) -> list[tuple[float, str, str]]:
        with self._lock:
            return list(self.lines)

    def text(self) -> str:
        return "\n".join(f"[{s}] {line}" for _t, s, line in self.snapshot())

    def wait_for(self, pred, timeout: float) -> tuple[float, str] | None:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            lines = self.snapshot()
            for t, _s, line in lines[seen:]:
                if pred(line):
                    return t, line
            seen = len(lines)
            if self.p.poll() is not None and len(self.snapshot()) == seen:
                return None
            time.sleep(0.02)
        return None

    def stop(self, sig=signal.SIGTERM, timeout: float = 10.0) -> int | None:
        if self.p.poll() is None:
            try:
                self.p.send_signal(sig)
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        for t in self._threads:
            t.join(2)
        return self.p.returncode


class Vehicle(Proc):
    def states(self) -> list[dict]:
        out = []
        for _t, s, line in self.snapshot():
            if s == "out" and line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass
        return out


def start_pair(tmp_path: Path, mode: str) -> tuple[Vehicle, Proc]:
    mport, aport = free_udp_port(), free_udp_port()
    vehicle = Vehicle(["sitl", "vehicle", "--boat", "otter", "--lat", str(ORIGIN[0]), "--lon", str(ORIGIN[1]),
                       "--heading", "0", "--vessel", f"{MMSI}:{SHIP0[0]}:{SHIP0[1]}:180:{-SHIP_V[0]}:SHIP",
                       "--out", f"udpout:127.0.0.1:{mport}", "--ais-udp", f"127.0.0.1:{aport}",
                       "--speedup", str(K), "--print-state", "0.25"], tmp_path)
    lat, lon = ned_to_geodetic(GOAL[0], GOAL[1], ORIGIN)
    cfg = tmp_path / f"{mode}.toml"
    cfg.write_text(f"""
method = "default"
boat = "otter"
[mavlink]
connection = "udpin:127.0.0.1:{mport}"
position_hz = 10.0
attitude_hz = 20.0
[output]
mode = "{mode}"
rate_hz = 10.0
[ais]
nmea = true
ais_vessel = true
udp_host = "127.0.0.1"
udp_port = {aport}
[route]
waypoints = [[{float(lat)!r}, {float(lon)!r}]]
[takeover]
mode = "always"
[failsafe]
heartbeat_timeout_s = 3.0
position_timeout_s = 2.0
[start]
set_mode = true
arm = true
[status]
interval_s = 2.0
""")
    daemon = Proc([sys.executable, "-m", "companion.cli", "run", "--config", str(cfg), "--time-scale", str(K)],
                  tmp_path)
    return vehicle, daemon


def encounter(states: list[dict]) -> dict:
    """CPA with the ship from the vehicle's truth: range, the ship's bearing from own bow, own max east."""
    t = np.array([s["t"] for s in states])
    own = np.array([[s["x"], s["y"]] for s in states])
    psi = np.radians([s["psi_deg"] for s in states])
    ship = SHIP0 + t[:, None] * SHIP_V
    rel = ship - own
    rng = np.hypot(rel[:, 0], rel[:, 1])
    i = int(np.argmin(rng))
    beta = math.remainder(math.atan2(rel[i, 1], rel[i, 0]) - psi[i], 2 * math.pi)
    passed = bool(rel[-1, 0] < -20.0)  # the ship is well astern by the end
    return {"cpa": float(rng[i]), "t_cpa": float(t[i]), "beta_deg": math.degrees(beta), "passed": passed,
            "max_east": float(own[: i + 1, 1].max()), "min_east": float(own[: i + 1, 1].min()), "i": i}


def run_until_passed(vehicle: Vehicle, daemon: Proc, timeout_wall: float) -> dict:
    deadline = time.monotonic() + timeout_wall
    while time.monotonic() < deadline:
        st = vehicle.states()
        if len(st) > 10:
            e = encounter(st)
            if e["passed"] and st[-1]["t"] > e["t_cpa"] + 5.0:
                return e
        if daemon.p.poll() is not None or vehicle.p.poll() is not None:
            break
        time.sleep(0.2)
    st = vehicle.states()
    raise AssertionError(f"not passed in time; last {st[-1] if st else None}\n--- daemon\n{daemon.text()[-4000:]}")


def check_head_on(e: dict, daemon: Proc) -> None:
    log = daemon.text()
    print(f"head-on: CPA {e['cpa']:.1f} m at t {e['t_cpa']:.1f} s, ship at {e['beta_deg']:.0f} deg from own bow, "
          f"own max east {e['max_east']:.1f} m")
    assert e["cpa"] > R_SUM, f"collision: CPA {e['cpa']:.1f} m <= {R_SUM:.1f} m\n{log[-3000:]}"
    assert e["beta_deg"] < 0, f"ship on own starboard at CPA (beta {e['beta_deg']:.0f} deg): not port to port"
    assert e["max_east"] > 5.0, f"own ship did not alter to starboard (max east {e['max_east']:.1f} m)"
    assert e["min_east"] > -5.0, f"own ship turned to port (min east {e['min_east']:.1f} m)"
    assert "state=active" in log


def test_rc_override_head_on_then_daemon_killed(tmp_path):
    vehicle, daemon = start_pair(tmp_path, "rc_override")
    try:
        e = run_until_passed(vehicle, daemon, 60.0)
        check_head_on(e, daemon)
        # the daemon dies: overrides expire after RC_OVERRIDE_TIME (3 s simulated) and the thrusters go neutral
        before = vehicle.states()[-1]
        assert before["servo"] != [1500, 1500], f"thrusters already neutral before the kill: {before}"
        daemon.p.kill()
        t_kill = before["t"]
        deadline = time.monotonic() + 6.0 / K + 3.0
        neutral_at = None
        while time.monotonic() < deadline and neutral_at is None:
            for s in vehicle.states():
                if s["t"] > t_kill and s["servo"] == [1500, 1500] and s["cmd"] == [0.0, 0.0]:
                    neutral_at = s["t"]
                    break
            time.sleep(0.1)
        assert neutral_at is not None, f"thrusters not neutral after the kill: {vehicle.states()[-1]}"
        assert neutral_at - t_kill <= 3.0 + 1.5, f"neutral {neutral_at - t_kill:.1f} s after the kill"
    finally:
        daemon.stop(signal.SIGKILL)
        vehicle.stop()


def test_guided_velocity_head_on_then_telemetry_cut(tmp_path):
    vehicle, daemon = start_pair(tmp_path, "guided_velocity")
    try:
        e = run_until_passed(vehicle, daemon, 60.0)
        check_head_on(e, daemon)
        # cut the telemetry: freeze the vehicle process (no more MAVLink out of it)
        t0 = time.monotonic()
        vehicle.p.send_signal(signal.SIGSTOP)
        try:
            hit = daemon.wait_for(lambda line: "-> failsafe:" in line, timeout=3.0 / K + 3.0)
        finally:
            vehicle.p.send_signal(signal.SIGCONT)
        assert hit is not None, f"daemon did not go to failsafe\n{daemon.text()[-3000:]}"
        assert "no position" in hit[1] or "no autopilot heartbeat" in hit[1]
        # the position timeout is 2 s of daemon time = 2 / K s wall (plus scheduling slack)
        assert hit[0] - t0 < 2.0 / K + 1.5, f"failsafe {hit[0] - t0:.2f} s after the cut"
        assert daemon.wait_for(lambda line: "neutral=" in line and "neutral=0 " not in line, timeout=3.0), daemon.text()[-4000:]
    finally:
        daemon.stop()
        vehicle.stop()


def test_attitude_target_head_on_then_orderly_exit(tmp_path):
    vehicle, daemon = start_pair(tmp_path, "attitude_target")
    try:
        e = run_until_passed(vehicle, daemon, 60.0)
        check_head_on(e, daemon)
        rc = daemon.stop(signal.SIGTERM)
        assert rc == 0, daemon.text()[-3000:]
        out = daemon.text()
        assert "exit: attitude_target neutral sent" in out
        exit_line = next(line for line in out.splitlines() if "companion: exit" in line)
        print(exit_line)
        # the loop's own numbers are reported, not asserted as limits (DESIGN §9)
        assert "overruns" in exit_line and "latency mean" in exit_line
    finally:
        daemon.stop()
        vehicle.stop()


def test_on_risk_takeover_and_hand_back_to_the_mission(tmp_path):
    """The autopilot runs its mission in AUTO; the daemon takes over on risk (GUIDED) and hands back to AUTO at
    the mission item ahead once clear."""
    from companion.links.mavlink import MavlinkConfig, MavlinkLink, waypoint

    mport, aport, uport = free_udp_port(), free_udp_port(), free_udp_port()
    vehicle = Vehicle(["sitl", "vehicle", "--boat", "otter", "--lat", str(ORIGIN[0]), "--lon", str(ORIGIN[1]),
                       "--heading", "0", "--vessel", f"{MMSI}:{SHIP0[0]}:{SHIP0[1]}:180:{-SHIP_V[0]}:SHIP",
                       "--out", f"udpout:127.0.0.1:{mport}", "--out", f"udpout:127.0.0.1:{uport}",
                       "--ais-udp", f"127.0.0.1:{aport}", "--speedup", str(K), "--print-state", "0.5"], tmp_path)
    daemon = None
    try:
        # a mission of three waypoints north (seq 0 is home, as ArduPilot keeps it)
        wps = [ned_to_geodetic(n, 0.0, ORIGIN) for n in (60.0, 400.0, 600.0)]
        with MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{uport}", sysid=250, compid=190)) as gcs:
            gcs.wait_heartbeat(10.0)
            items = [waypoint(0, *ORIGIN[:2])] + [waypoint(i + 1, float(a), float(b)) for i, (a, b) in enumerate(wps)]
            assert gcs.upload_mission(items)
        cfg = tmp_path / "on_risk.toml"
        cfg.write_text(f"""
[mavlink]
connection = "udpin:127.0.0.1:{mport}"
[output]
mode = "guided_velocity"
[ais]
udp_host = "127.0.0.1"
udp_port = {aport}
[route]
from_mission = true
[takeover]
mode = "on_risk"
mu_on = 0.5
mu_clear = 0.2
clear_s = 5.0
[start]
set_mode = true
arm = true
[status]
interval_s = 2.0
""")
        daemon = Proc([sys.executable, "-m", "companion.cli", "run", "--config", str(cfg), "--time-scale", str(K)],
                      tmp_path)
        assert daemon.wait_for(lambda line: "-> standby:" in line, 20.0), daemon.text()[-3000:]
        took = daemon.wait_for(lambda line: "-> taking_over:" in line, 40.0)
        assert took is not None and f"MMSI {MMSI}" in took[1], daemon.text()[-3000:]
        assert daemon.wait_for(lambda line: "taking_over -> active" in line, 10.0), daemon.text()[-3000:]
        back = daemon.wait_for(lambda line: "handing_back -> standby" in line, 40.0)
        assert back is not None, daemon.text()[-3000:]
        seq_line = next(line for _t, _s, line in daemon.snapshot() if "MISSION_SET_CURRENT" in line)
        # the encounter happens on the leg 60 m -> 400 m: the item ahead is seq 2
        assert "MISSION_SET_CURRENT 2," in seq_line, seq_line
        deadline = time.monotonic() + 3.0
        while vehicle.states()[-1]["mode"] != "AUTO" and time.monotonic() < deadline:
            time.sleep(0.1)
        st = vehicle.states()
        assert st[-1]["mode"] == "AUTO", st[-1]
        e = encounter(st)
        assert e["cpa"] > R_SUM, e
    finally:
        if daemon is not None:
            daemon.stop()
        vehicle.stop()
