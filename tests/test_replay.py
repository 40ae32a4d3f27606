"""Record a real over-MAVLink run (`sitl vehicle` + `companion run`, two processes on 127.0.0.1), then
`companion replay`: bit-exact with no change, a named first difference with another κ, pymavlink's own
reader on the log, and clear errors on logs that cannot be replayed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.recording import PAYLOAD_NMEA, read_tlog, tunnel_text
from sitl import mavlink_run as mr
from sitl.scenario import load_scenario
from sitl.vehicle import free_udp_port

pytestmark = pytest.mark.interop
K = 4.0  # vehicle speed-up = daemon time scale
ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _companion(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=_env(), cwd=ROOT)


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> Path:
    """A 70 s (vehicle time) head-on run at paper scale (TVO acts from ~32 s), recorded into a log directory."""
    tmp = tmp_path_factory.mktemp("rec")
    port = free_udp_port()
    cfg = tmp / "daemon.toml"
    ais_port = free_udp_port()
    text = mr.daemon_config_text(load_scenario("fig08_head_on"), "tvo", port)
    # both AIS paths recorded and replayed: AIS_VESSEL over MAVLink and the same reports as !AIVDM over UDP
    text = text.replace("nmea = false", f'nmea = true\nudp_host = "127.0.0.1"\nudp_port = {ais_port}', 1)
    cfg.write_text(text)
    veh = subprocess.Popen([sys.executable, "-m", "sitl.cli", "vehicle", "--scenario", "fig08_head_on",
                            "--ais-udp", f"127.0.0.1:{ais_port}", "--no-log",
                            "--out", f"udpout:127.0.0.1:{port}", "--start-when-driven", "--speedup", str(K),
                            "--duration", "120"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=_env(), cwd=ROOT)
    try:
        run = _companion("run", "--config", str(cfg), "--time-scale", str(K), "--duration", "70",
                         "--log-dir", str(tmp / "logs"), timeout=400)
    finally:
        veh.terminate()
        veh.wait(20)
    assert run.returncode == 0, run.stdout + run.stderr
    (log,) = (tmp / "logs").glob("companion-*.tlog")
    assert f"log {log}" in run.stdout
    return log


def test_replay_without_changes_is_bit_exact(recorded_run, tmp_path):
    out = tmp_path / "replay.json"
    r = _companion("replay", str(recorded_run), "--check", "--json", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["bit_exact"] and res["differing"] == 0
    assert res["decisions_recorded"] == res["decisions_replayed"] == res["equal"] >= 100  # 10 Hz over 30 s, fewer on a loaded machine
    assert res["ticks"] > res["decisions_replayed"]


def test_what_if_another_kappa_names_the_first_difference(recorded_run, tmp_path):
    out = tmp_path / "whatif.json"
    r = _companion("replay", str(recorded_run), "--check", "--set", "tvo.kappa_s=40", "--json", str(out))
    assert r.returncode == 1, r.stdout + r.stderr  # --check: the decisions differ
    res = json.loads(out.read_text())
    assert res["changed"] == {"tvo.kappa_s": 40} and res["differing"] > 0
    fd = res["first_diff"]
    assert fd["field"] != "count" and fd["recorded"] != fd["replayed"]
    assert f"first difference at t = {fd['tick_t_us'] / 1e6:.6f} s" in r.stdout and fd["field"] in r.stdout
    # and in closed loop (the log's encounter simulated before and after): the head-on target, both times
    wi = res["what_if"]
    assert wi["simulated"].startswith("the log's encounter") and [t["target"] for t in wi["targets"]] == [2]
    before, after = wi["targets"][0]["before"], wi["targets"][0]["after"]
    assert before is not None and after is not None and before["cpa_m"] != after["cpa_m"]


def test_the_log_holds_what_the_issue_lists(recorded_run):
    res = read_tlog(recorded_run)
    assert res.damage is None
    h = res.header
    assert h["software"] == "usv-companion" and h["time_scale"] == K
    assert "[mavlink]" in h["config"]["daemon"] and "[tvo]" in h["config"]["method"]
    types = {m.get_type() for _, m in res.entries}
    # received telemetry and AIS, sent setpoints (rc_override), decisions and ticks
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "AIS_VESSEL", "RC_CHANNELS_OVERRIDE",
            "DEBUG_FLOAT_ARRAY", "DEBUG_VECT", "TUNNEL"} <= types
    nmea = [m for _, m in res.entries if m.get_type() == "TUNNEL" and m.payload_type == PAYLOAD_NMEA]
    assert len(nmea) >= 30 and all(tunnel_text(m).startswith(b"!AIVDM") for m in nmea)  # 1 Hz AIS, as received
    assert res.start is not None and len(res.start["route"]) >= 2


def test_replay_errors_are_one_line(tmp_path):
    r = _companion("replay", str(tmp_path / "missing.tlog"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no such file" in r.stderr
    bare = tmp_path / "bare.tlog"
    bare.write_bytes(b"")
    r = _companion("replay", str(bare))
    assert r.returncode == 2 and "no companion header" in r.stderr and "Traceback" not in r.stderr


def test_lockstep_run_records_and_replays_bit_exact(tmp_path):
    logs = tmp_path / "logs"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "sim", "fig08_head_on", "--duration", "45",
                        "--log-dir", str(logs), "--quiet"], capture_output=True, text=True, timeout=600, env=_env(),
                       cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    (log,) = logs.glob("sim-*.tlog")
    same = _companion("replay", str(log), "--check", "--json", str(tmp_path / "same.json"))
    assert same.returncode == 0, same.stdout + same.stderr
    res = json.loads((tmp_path / "same.json").read_text())
    assert res["bit_exact"] and res["equal"] == res["decisions_recorded"] >= 400  # 10 Hz over 45 s
    other = _companion("replay", str(log), "--check", "--set", "tvo.kappa_s=40", "--json", str(tmp_path / "k.json"))
    assert other.returncode == 1
    k = json.loads((tmp_path / "k.json").read_text())
    assert k["differing"] > 0 and k["first_diff"]["tick_t_us"] > 0
    # the report on the same log: the paper's Figs 16-19 kinds, planned vs feedback accelerations included
    rep = subprocess.run([sys.executable, "-m", "companion.cli", "report", str(log), "--plot", str(tmp_path / "fig")],
                         capture_output=True, text=True, timeout=600, env=_env(), cwd=ROOT)
    assert rep.returncode == 0, rep.stdout + rep.stderr
    assert {p.name for p in (tmp_path / "fig").glob("*.png")} == {"trajectory.png", "timeseries.png",
                                                                  "accelerations.png"}
    from companion.recording import decode_decision

    decs = [decode_decision(m) for _, m in read_tlog(log).entries if m.get_type() == "DEBUG_FLOAT_ARRAY"
            and m.name == "CA_DEC"]
    assert all(np.isfinite(d["u_dot_p"]) and np.isfinite(d["psi_ddot"]) for d in decs)
    assert len({round(d["psi_ddot_p"], 6) for d in decs}) > 10  # the planned yaw acceleration moves
    (row,) = k["what_if"]["targets"]  # the scenario re-run with its seed, κ 20 s and 40 s
    assert row["before"]["type"] == "head-on" and row["before"]["side"] == "port"
    assert row["after"]["cpa_m"] != row["before"]["cpa_m"]
