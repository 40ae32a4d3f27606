"""Real AIS traffic (897 !AIVDM lines from a shore station, /work/shared/data/ais): every vessel with a valid
position reaches the tracker, including those whose course or speed is "not available".

The expectation is pyais's own decode of the same file (its stream reader, its message classes), computed
here: the MMSIs of position reports (types 1-3, 18, 19, 27 and aids to navigation 21) with a latitude and
longitude in range. Type 4 (base station report) is a shore station, not a vessel: not expected. The lines
carry no receive times; they are fed one per second.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pyais.stream import FileReaderStream

from companion.config import load_method
from companion.core.tracker import Tracker
from companion.core.types import US
from companion.links.ais import AISConfig, AISDecoder

SAMPLE = Path("/work/shared/data/ais/nmea_data_sample.txt")
POSITION_TYPES = (1, 2, 3, 18, 19, 21, 27)

pytestmark = pytest.mark.skipif(not SAMPLE.exists(), reason=f"{SAMPLE} not present")


def pyais_positions() -> list[tuple[int, float, float]]:
    """(mmsi, lat, lon) of every position report pyais decodes from the sample with a valid position."""
    out = []
    for sentence in FileReaderStream(str(SAMPLE)):
        try:
            msg = sentence.decode()
        except Exception:  # noqa: BLE001 - empty payloads: pyais raises, they carry nothing
            continue
        if msg.msg_type in POSITION_TYPES and msg.lat is not None and abs(msg.lat) <= 90 and abs(msg.lon) <= 180:
            out.append((int(msg.mmsi), float(msg.lat), float(msg.lon)))
    return out


def test_every_vessel_with_a_position_reaches_the_tracker():
    expected = pyais_positions()
    mmsis = {m for m, _, _ in expected}
    assert len(mmsis) > 100  # the sample is what the README says (163 vessels by pyais at the time of writing)
    lat0, lon0 = float(np.median([la for _, la, _ in expected])), float(np.median([lo for _, _, lo in expected]))
    dec = AISDecoder.from_config(AISConfig(), origin=(lat0, lon0, 0.0))
    # the whole receiver range (the sample spans ~500 km) and no track cap: this test is about decoding, not
    # range gating or the cap (tests/test_tracker.py)
    tracker = Tracker(dataclasses.replace(load_method("default").tracker, max_range_m=1e7, max_tracks=10_000))
    reports = []
    for k, line in enumerate(SAMPLE.read_text(errors="replace").splitlines()):
        for r in dec.feed(line, k * US):
            reports.append(r)
            tracker.report(r)
    assert len(reports) == len(expected)  # every position report, none lost in the decoder
    assert {r.target_id for r in reports} == mmsis
    assert set(tracker.tracks) == mmsis  # ... and every vessel has a track
    assert tracker.accepted + tracker.rejected["implausible"] == len(reports)
    assert set(tracker.rejected) <= {"implausible"}
    # what used to be rejected is now flagged: COG 360 at SOG 0-0.3 kn (stationary), SOG not available
    assert dec.flagged["stationary_no_cog"] + dec.flagged["no_cog"] + dec.flagged["no_sog"] >= 32
    assert dec.stats["no_cog"] == dec.stats["no_sog"] == 0
    unknown = [r for r in reports if not (math.isfinite(r.vn) and math.isfinite(r.ve))]
    stopped = [r for r in reports if r.vn == 0.0 and r.ve == 0.0]
    assert all(math.isnan(r.vn) and math.isnan(r.ve) for r in unknown) and len(stopped) >= 32
