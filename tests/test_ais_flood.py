"""AIS flood against the real daemon (findings 3 and 4 of issue 10): `sitl vehicle` + `companion run` as two
processes on 127.0.0.1 (tools/ais_flood.py), the loop rate read from the daemon's own ``--stats``.

Robust under a loaded machine: each flood run is compared with a run of the same daemon without AIS, made just
before in the same test (a shared 2-core machine can hold the loop below 100 Hz with no flood at all). The goal
(5,000 position reports/s from 500 MMSIs with the loop at >= 95 Hz) is asserted as: flooded loop rate >= 95 %
of the unflooded one. Main's daemon made 2 Hz here (every report decoded and filtered, 500 tracks); packed
65 kB datagrams of short lines held it at 0.3 Hz.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

pytestmark = [pytest.mark.interop, pytest.mark.slow,
              pytest.mark.skipif(shutil.which("sitl") is None, reason="`sitl` console script not installed")]

_spec = importlib.util.spec_from_file_location("ais_flood", Path(__file__).resolve().parents[1] / "tools" / "ais_flood.py")
ais_flood = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ais_flood)

DURATION_S = 12.0


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> dict:
    s = ais_flood.flood_run(DURATION_S, 0.0, 0, workdir=tmp_path_factory.mktemp("baseline"))
    assert s["daemon_exit"] == 0 and s["ticks"] > 0.5 * s["nominal_hz"] * DURATION_S, s["daemon_tail"]
    return s


def test_position_report_flood_keeps_the_loop_rate(baseline, tmp_path):
    traffic = ais_flood.make_traffic(500, int(DURATION_S) + 2)
    s = ais_flood.flood_run(DURATION_S, 5000.0, 500, traffic=traffic, workdir=tmp_path)
    assert s["daemon_exit"] == 0, s["daemon_tail"]
    assert s["sent_reports"] >= 0.9 * 5000 * DURATION_S
    assert s["targets_last_status"] == 100  # reports reached the tracker, which holds its cap (default 100)
    assert s["loop_hz"] >= 0.95 * min(baseline["loop_hz"], s["nominal_hz"]), (s["loop_hz"], baseline["loop_hz"])


def test_packed_datagram_flood_keeps_the_loop_rate(baseline, tmp_path):
    s = ais_flood.flood_run(DURATION_S, 0.0, 0, packed=10.0, workdir=tmp_path)
    assert s["daemon_exit"] == 0, s["daemon_tail"]
    assert s["sent_packed"] >= 0.9 * 10 * DURATION_S
    assert s["loop_hz"] >= 0.95 * min(baseline["loop_hz"], s["nominal_hz"]), (s["loop_hz"], baseline["loop_hz"])
