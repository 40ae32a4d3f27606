"""`companion report` on logs this project did not write: a .tlog written by pymavlink alone (no decision
records) and an ArduPilot DataFlash .bin with an NMEA AIS capture beside it. The encounter is a known
geometry: own ship north at 2 m/s from the origin, a ship from 200 m ahead and 10 m to starboard south at
3 m/s — closest approach 10 m at t = 40 s, target on the starboard side."""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from synthetic_logs import DIMS, MMSI, T0_EPOCH_S, own_at, ship_at, write_pymavlink_tlog
from synthetic_logs import latlon as _ll

from sitl.ais_encode import position_report_sentences, static_report_sentences

ROOT = Path(__file__).resolve().parent.parent


def _run(*args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "companion.cli", "report", *args], capture_output=True, text=True,
                          timeout=300, env=env, cwd=ROOT)


def _check_head_on_report(out: dict) -> None:
    (e,) = out["encounters"]
    assert e["target_id"] == MMSI
    assert e["type"] in ("head-on", "head_on"), e
    assert e["cpa_m"] == pytest.approx(10.0, abs=0.3)
    assert e["t_cpa_s"] == pytest.approx(40.0, abs=0.6)
    assert e["side"] == "starboard"  # passed starboard to starboard: a head-on violation
    assert e["violation"] and not e["collision"]


def test_report_on_a_tlog_written_by_pymavlink_alone(tmp_path):
    log = tmp_path / "mavproxy.tlog"
    write_pymavlink_tlog(log)
    r = _run(str(log), "--json", str(tmp_path / "m.json"), "--html", str(tmp_path / "r.html"))
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads((tmp_path / "m.json").read_text())
    _check_head_on_report(out)
    assert any("no decision records" in n for n in out["notes"])
    assert "note: no decision records" in r.stdout
    page = (tmp_path / "r.html").read_text()
    assert page.count("data:image/png;base64,") == 2 and "What the log lacks" in page


ST = {"Q": "Q", "B": "B", "L": "i", "f": "f", "I": "I", "H": "H", "b": "b", "N": "16s", "Z": "64s"}


def _df_fmt(type_id: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(ST[c] for c in fmt))
    return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(), cols.encode())


def _df_msg(type_id: int, fmt: str, *vals) -> bytes:
    return b"\xa3\x95" + bytes([type_id]) + struct.pack("<" + "".join(ST[c] for c in fmt), *vals)


def gps_time(epoch_s: float) -> tuple[int, int]:
    """GPS week and ms of week of a UTC epoch time (18 leap seconds)."""
    gs = epoch_s - 315_964_800.0 + 18.0
    week = int(gs // 604_800)
    return week, int(round((gs - week * 604_800) * 1000))


def write_dataflash(path: Path, boot_s: float, ais: bool = False) -> None:
    """A DataFlash log with GPS (Lat/Lng as int 1e-7 deg, Spd, GCrs) and ATT (Yaw, deg), TimeUS from boot; with
    ``ais``, AP_AIS's decoded records as ArduPilot writes them (AIS1 every 2 s, AIS5 once)."""
    data = _df_fmt(130, "GPS", "QBIHLLff", "TimeUS,Status,GMS,GWk,Lat,Lng,Spd,GCrs")
    data += _df_fmt(131, "ATT", "Qf", "TimeUS,Yaw")
    if ais:  # formats from ArduPilot's libraries/AP_AIS/LogStructure.h
        data += _df_fmt(132, "AIS1", "QBBIBbHbLLHHBBbI", "US,typ,rep,mmsi,nav,rot,sog,pos,lon,lat,cog,hed,sec,man,raim,rad")
        data += _df_fmt(133, "AIS5", "QBIBINZBHHBBBBZB", "US,rep,mmsi,ver,imo,cal,nam,typ,bow,stn,prt,str,fix,dght,dst,dte")
        data += _df_msg(133, "QBIBINZBHHBBBBZB", int(boot_s * 1e6), 0, MMSI, 0, 0, b"", b"TESTSHIP", 70, 6, 4, 2, 2, 1,
                        0, b"", 0)
    for k in range(0, 401):  # 80 s at 5 Hz
        t = k / 5.0
        lat, lon = _ll(*own_at(t))
        tu = int(round((boot_s + t) * 1e6))
        week, ms = gps_time(T0_EPOCH_S + t)
        data += _df_msg(130, "QBIHLLff", tu, 3, ms, week, round(lat * 1e7), round(lon * 1e7), 2.0, 0.0)
        data += _df_msg(131, "Qf", tu, 0.0)
        if ais and k % 10 == 0:  # sog 0.1 kn, cog in cdeg (raw * 10), heading cdeg, lat/lon 1e-7 deg
            slat, slon = _ll(*ship_at(t))
            data += _df_msg(132, "QBBIBbHbLLHHBBbI", tu, 1, 0, MMSI, 0, -128, round(3.0 / 0.0514444), 1,
                            round(slon * 1e7), round(slat * 1e7), 18000, 18000, 60, 0, 0, 0)
    path.write_bytes(data)


def test_report_on_a_dataflash_log_with_an_nmea_capture(tmp_path):
    bin_log = tmp_path / "00000042.BIN"
    write_dataflash(bin_log, boot_s=123.0)
    cap = tmp_path / "ais.nmea"
    lines = []
    for k in range(0, 41):  # every 2 s, epoch-seconds column; the DataFlash log's GPS time says when it ran
        t = 2.0 * k
        slat, slon = _ll(*ship_at(t))
        for s in position_report_sentences(MMSI, slat, slon, 3.0, math.pi, math.pi, nav_status=0):
            lines.append(f"{T0_EPOCH_S + t:.3f} {s}")
        if k == 0:
            lines += [f"{T0_EPOCH_S:.3f} {s}" for s in static_report_sentences(MMSI, "TESTSHIP", *DIMS)]
    cap.write_text("\n".join(lines) + "\n")
    r = _run(str(bin_log), "--ais", str(cap), "--json", str(tmp_path / "m.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads((tmp_path / "m.json").read_text())
    _check_head_on_report(out)


def test_report_on_a_dataflash_log_with_its_own_ais_records(tmp_path):
    bin_log = tmp_path / "00000043.BIN"
    write_dataflash(bin_log, boot_s=55.0, ais=True)
    r = _run(str(bin_log), "--json", str(tmp_path / "m.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads((tmp_path / "m.json").read_text())
    _check_head_on_report(out)
    assert not any("AIS1" in n for n in out["notes"])


def test_report_errors_are_one_line(tmp_path):
    r = _run(str(tmp_path / "nope.tlog"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    r = _run(str(empty))
    assert r.returncode == 2 and "no MAVLink messages" in r.stderr and r.stderr.count("\n") == 1
