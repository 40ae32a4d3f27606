"""The flight recorder's tlog: pymavlink's format, readable by mavlogdump.py, durable under SIGKILL, rotated,
bounded, and read up to the damage when cut."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.core.colregs import Encounter  # noqa: E402
from companion.core.types import Diagnostics  # noqa: E402
from companion.recording import (  # noqa: E402
    PAYLOAD_NMEA,
    Recorder,
    RecorderConfig,
    decode_decision,
    decode_targets,
    iter_run,
    read_tlog,
    tunnel_text,
)

SENTENCE = "!AIVDM,1,1,,A,15MgK45P3@G?fl0E`JbR0OwT0@MS,0*4E"


def _diag(t_us: int, n: int = 2) -> Diagnostics:
    ids = np.array([257000001 + 1000 * i for i in range(n)], dtype=np.int64)
    return Diagnostics(t_us=t_us, target_ids=ids, mu_comp=np.linspace(0.1, 0.9, n), dcpa=np.arange(n) + 0.5,
                       tcpa=np.arange(n) * 10.0 + 1.0, active=np.arange(n) % 2 == 0,
                       encounter=tuple("head_on" if i % 2 == 0 else "crossing_give_way" for i in range(n)),
                       v_d=(1.5, -0.25), v_r=(1.25, 0.75), u_c=1.4, psi_c=0.3, boxed_in=False, candidates=7)


def _heartbeat():
    m = mavutil.mavlink.MAVLink(None, 1, 1)
    msg = m.heartbeat_encode(mavutil.mavlink.MAV_TYPE_SURFACE_BOAT, mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                             0, 0, 0)
    msg.pack(m)
    return msg


def test_round_trip_header_messages_nmea_and_decisions(tmp_path):
    rec = Recorder(RecorderConfig(log_dir=tmp_path), {"config": {"daemon": "x = 1\n" * 100}}, t0_epoch_us=10**15)
    rec.received(1_000, _heartbeat())
    rec.nmea(2_000, SENTENCE)
    rec.decision(3_000, _diag(3_000, n=12), state_code=3)  # 12 targets: two CA_TGT chunks
    rec.close()
    res = read_tlog(rec.path)
    assert res.damage is None and res.bytes_read == res.size
    assert res.header["config"]["daemon"] == "x = 1\n" * 100 and res.t0_epoch_us == 10**15
    kinds = [(ts - res.t0_epoch_us, m.get_type()) for ts, m in res.entries]
    assert kinds == [(1000, "HEARTBEAT"), (2000, "TUNNEL"), (3000, "DEBUG_FLOAT_ARRAY"),
                     (3000, "DEBUG_FLOAT_ARRAY"), (3000, "DEBUG_FLOAT_ARRAY")]
    nmea = res.entries[1][1]
    assert nmea.payload_type == PAYLOAD_NMEA and tunnel_text(nmea).decode() == SENTENCE
    dec, *tgt = (m for _, m in res.entries[2:])
    assert dec.name == "CA_DEC" and dec.array_id == 12 and dec.time_usec == 3000
    d = decode_decision(dec)
    assert (d["v_d_n"], d["v_d_e"], d["state"], d["candidates"]) == (1.5, -0.25, 3.0, 7.0)
    assert d["psi_c"] == pytest.approx(0.3, abs=1e-7) and d["psi_c"] != 0.3  # float32, the recorded precision
    targets = decode_targets(tgt, 12)
    want = _diag(3_000, n=12)
    assert [t["mmsi"] for t in targets] == want.target_ids.tolist()
    np.testing.assert_allclose([t["mu_comp"] for t in targets], want.mu_comp, rtol=1e-6)
    assert [t["active"] for t in targets] == [float(a) for a in want.active]
    assert [Encounter(int(t["encounter"])).label for t in targets] == list(want.encounter)


def test_mavlogdump_reads_our_log(tmp_path):
    rec = Recorder(RecorderConfig(log_dir=tmp_path), {"software": "test"})
    for k in range(5):
        rec.received(k * 100_000, _heartbeat())
        rec.decision(k * 100_000 + 50, _diag(k * 100_000 + 50), state_code=2)
    rec.close()
    tool = shutil.which("mavlogdump.py")
    assert tool is not None, "pymavlink's mavlogdump.py is not on PATH"
    out = subprocess.run([sys.executable, tool, "--types", "DEBUG_FLOAT_ARRAY,HEARTBEAT", str(rec.path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert sum("HEARTBEAT" in ln for ln in lines) == 5
    assert sum("name : CA_DEC" in ln for ln in lines) == 5
    assert sum("name : CA_TGT" in ln for ln in lines) == 5


def test_cut_log_is_read_up_to_the_damage(tmp_path):
    rec = Recorder(RecorderConfig(log_dir=tmp_path), {})
    for k in range(20):
        rec.received(k * 1000, _heartbeat())
    rec.close()
    full = read_tlog(rec.path)
    data = rec.path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:-7])  # mid-packet
    res = read_tlog(cut)
    assert len(res.entries) == len(full.entries) - 1
    assert res.damage is not None and "cut inside" in res.damage and str(len(data) - 7) in res.damage
    garbage = tmp_path / "garbage.tlog"
    garbage.write_bytes(data[:200] + b"\x00" * 8 + b"\x42" * 30)
    res = read_tlog(garbage)
    assert res.damage is not None and len(res.entries) < len(full.entries)


def test_rotation_by_size_repeats_the_header_and_keeps_every_entry(tmp_path):
    rec = Recorder(RecorderConfig(log_dir=tmp_path, rotate_bytes=800, max_dir_bytes=0), {"run": 7})
    for k in range(100):
        rec.received(k, _heartbeat())
    rec.close()
    files = sorted(tmp_path.glob("companion-*.tlog"))
    assert len(files) == rec.counts.files >= 3
    for f in files:
        r = read_tlog(f)
        assert r.damage is None and r.header["run"] == 7
    got = [ts for ts, _ in iter_run(files)]
    assert [t - rec.t0_epoch_us for t in got] == list(range(100))


def test_directory_budget_removes_the_oldest_of_our_logs_only(tmp_path):
    other = tmp_path / "notes.tlog"
    other.write_bytes(b"x" * 5000)  # not ours: kept whatever the budget
    old = []
    for i in range(3):
        p = tmp_path / f"companion-20200101-00000{i}-001.tlog"
        p.write_bytes(b"y" * 3000)
        os.utime(p, (1_600_000_000 + i, 1_600_000_000 + i))
        old.append(p)
    rec = Recorder(RecorderConfig(log_dir=tmp_path, max_dir_bytes=5_500), {})
    rec.close()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert other.exists() and rec.path.exists()
    assert not old[0].exists() and not old[1].exists() and old[2].exists(), left
    assert rec.counts.removed == 2


CHILD = textwrap.dedent("""
    import sys, time
    from companion.recording import Recorder, RecorderConfig
    from pymavlink import mavutil
    rec = Recorder(RecorderConfig(log_dir=sys.argv[1], flush_s=0.5), {"child": True})
    m = mavutil.mavlink.MAVLink(None, 1, 1)
    k = 0
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        msg = m.heartbeat_encode(k % 256, 3, 0, 0, 0)
        msg.pack(m)
        rec.received(k, msg)
        k += 1
        if k % 50 == 0:
            print(k, flush=True)
        time.sleep(0.001)
""")


@pytest.mark.interop
def test_sigkilled_recorder_leaves_a_log_readable_up_to_its_last_second(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True, env=env)
    seen: list[tuple[float, int]] = []  # (wall time, entries written so far)
    try:
        while len(seen) < 400:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append((time.monotonic(), int(line)))
            if seen[-1][0] - seen[0][0] > 3.0:
                break
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    assert seen and seen[-1][0] - seen[0][0] > 2.0, "the child did not record for 2 s"
    written_a_second_before = max(k for t, k in seen if t <= t_kill - 1.0)
    (log,) = tmp_path.glob("companion-*.tlog")
    res = read_tlog(log)
    assert res.header == {**res.header, "child": True}
    got = [ts - res.t0_epoch_us for ts, _ in res.entries]
    assert got == list(range(len(got)))  # in order, nothing invented
    assert len(got) >= written_a_second_before


@pytest.mark.interop
def test_sitl_vehicle_records_what_it_receives_and_sends(tmp_path):
    from sitl.vehicle import VehicleProcess

    with VehicleProcess("--log-dir", str(tmp_path), "--speedup", "2") as v:
        client = mavutil.mavlink_connection(v.url(), source_system=255, source_component=190)
        try:
            got = client.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
            assert got is not None, v.lines
            for _ in range(5):
                client.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                time.sleep(0.2)
        finally:
            client.close()
    (log,) = tmp_path.glob("vehicle-*.tlog")
    res = read_tlog(log)
    assert res.damage is None and res.header["kind"] == "sitl vehicle"
    src = {(m.get_srcSystem(), m.get_type()) for _, m in res.entries}
    assert (1, "HEARTBEAT") in src and (1, "GLOBAL_POSITION_INT") in src  # what it sent
    assert (255, "HEARTBEAT") in src  # what it received


def test_nmea_recording_is_bounded_per_tick_and_says_what_it_dropped(tmp_path):
    rec = Recorder(RecorderConfig(log_dir=tmp_path), {})
    rec.nmea_lines(1_000, [SENTENCE] * 120, limit=50)  # a flood tick
    rec.nmea_lines(2_000, [SENTENCE] * 3, limit=50)
    rec.close()
    assert rec.counts.nmea == 53 and rec.counts.nmea_dropped == 70
    from companion.recording import PAYLOAD_NMEA_DROPPED

    entries = read_tlog(rec.path).entries
    dropped = [tunnel_text(m) for _, m in entries if m.get_type() == "TUNNEL" and m.payload_type == PAYLOAD_NMEA_DROPPED]
    assert dropped == [b"70"]


def test_mavexplorers_loader_reads_our_log(tmp_path):
    """MAVExplorer (a wx GUI, not runnable headless here) loads a file with mavutil.mavlink_connection(...,
    progress_callback=...), pymavlink's memory-mapped tlog reader: it must see every record we wrote."""
    rec = Recorder(RecorderConfig(log_dir=tmp_path), {"software": "test"})
    for k in range(7):
        rec.received(k * 100_000, _heartbeat())
        rec.decision(k * 100_000 + 50, _diag(k * 100_000 + 50, n=3), state_code=2)
        rec.nmea(k * 100_000 + 60, SENTENCE)
    rec.close()
    mlog = mavutil.mavlink_connection(str(rec.path), notimestamps=False, zero_time_base=False,
                                      progress_callback=lambda pct: None)
    seen: dict[str, int] = {}
    while (m := mlog.recv_match()) is not None:
        seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    ours: dict[str, int] = {}
    for _ts, m in read_tlog(rec.path).entries:
        ours[m.get_type()] = ours.get(m.get_type(), 0) + 1
    assert seen["HEARTBEAT"] == ours["HEARTBEAT"] == 7 and seen["DEBUG_FLOAT_ARRAY"] == ours["DEBUG_FLOAT_ARRAY"] == 14
    assert seen["TUNNEL"] > ours["TUNNEL"] == 7  # ours are the NMEA lines; it also sees the header's chunks
