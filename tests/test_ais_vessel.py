"""MAVLink AIS_VESSEL (id 301) through pymavlink: flags, units, tslc time-stamping, dedup of 30 s re-sends."""

from __future__ import annotations

import math
from collections import Counter

import pymap3d
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.types import US
from companion.links import ais_vessel as ais
from companion.links.ais import (
    AISConfig,
    AISVesselDeduper,
    AISVesselReceiver,
    ais_vessel_to_report,
    parse_ais_vessel,
)
from sitl.ais_encode import ais_vessel_fields

ORIGIN = (-33.85, 151.20, 0.0)
MMSI = 503000001


def wire(fields: dict) -> mavlink.MAVLink_ais_vessel_message:
    """Encode to MAVLink 2 bytes with one endpoint and parse them with another, like a real link."""
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    buf = tx.ais_vessel_encode(**fields).pack(tx)
    msgs = rx.parse_buffer(buf)
    assert len(msgs) == 1 and msgs[0].get_msgId() == 301
    return msgs[0]


def fields(**kw) -> dict:
    base = dict(mmsi=MMSI, lat=-33.84, lon=151.21, sog_mps=5.0, cog_rad=math.radians(60),
                heading_rad=math.radians(58), nav_status=0, dims=(40, 10, 5, 5), name="MV TEST")
    base.update(kw)
    return ais_vessel_fields(**base)


def test_flag_values_match_pymavlink():
    for name in ("POSITION_ACCURACY", "VALID_COG", "VALID_VELOCITY", "HIGH_VELOCITY", "VALID_TURN_RATE",
                 "TURN_RATE_SIGN_ONLY", "VALID_DIMENSIONS", "LARGE_BOW_DIMENSION", "LARGE_STERN_DIMENSION",
                 "LARGE_PORT_DIMENSION", "LARGE_STARBOARD_DIMENSION", "VALID_CALLSIGN", "VALID_NAME"):
        assert getattr(ais, f"AIS_FLAGS_{name}") == getattr(mavlink, f"AIS_FLAGS_{name}")


def test_units_position_and_hull_centre():
    f = fields()
    assert f["flags"] & mavlink.AIS_FLAGS_VALID_DIMENSIONS and f["velocity"] == 500 and f["COG"] == 6000
    msg = wire(f)
    r = parse_ais_vessel(msg, 10 * US, ORIGIN)
    assert r.target_id == MMSI and r.source == "mavlink" and r.t_us == 10 * US
    n, e, _ = pymap3d.geodetic2ned(msg.lat * 1e-7, msg.lon * 1e-7, 0.0, *ORIGIN)
    psi = math.radians(58)
    fx, fy = (40 - 10) / 2, (5 - 5) / 2
    assert r.x == pytest.approx(n + fx * math.cos(psi) - fy * math.sin(psi), abs=1e-6)
    assert r.y == pytest.approx(e + fx * math.sin(psi) + fy * math.cos(psi), abs=1e-6)
    assert r.vn == pytest.approx(5.0 * math.cos(math.radians(60)))
    assert r.ve == pytest.approx(5.0 * math.sin(math.radians(60)))
    assert r.heading == pytest.approx(psi) and r.radius == pytest.approx(0.5 * math.hypot(50, 10))
    assert r.nav_status == 0


def test_dict_input_and_unknown_heading_uses_cog_for_offset():
    f = fields(heading_rad=math.nan, cog_rad=math.radians(180), dims=(10, 0, 2, 2))
    assert f["heading"] == 36000
    r = ais_vessel_to_report(f, 0, ORIGIN)
    n, e, _ = pymap3d.geodetic2ned(f["lat"] * 1e-7, f["lon"] * 1e-7, 0.0, *ORIGIN)
    assert math.isnan(r.heading)
    # dims with a zero are not VALID_DIMENSIONS (ArduPilot's rule), so no offset and no radius
    assert not f["flags"] & mavlink.AIS_FLAGS_VALID_DIMENSIONS
    assert (r.x, r.y) == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6)) and math.isnan(r.radius)
    f = fields(heading_rad=math.nan, cog_rad=math.radians(180), dims=(10, 2, 2, 2))
    r = ais_vessel_to_report(f, 0, ORIGIN)
    assert r.x == pytest.approx(n - 4.0, abs=1e-6) and r.y == pytest.approx(e, abs=1e-6)
    f["heading"] = 51100  # ArduPilot's 511 * 100
    assert math.isnan(ais_vessel_to_report(f, 0, ORIGIN).heading)


@pytest.mark.parametrize(("change", "reason"), [
    ({"lat": 910000000}, "no_position"),
    ({"lon": 1810000000}, "no_position"),
    ({"lat": 0, "lon": 0}, "no_position"),
    ({"MMSI": 0}, "bad_mmsi"),
    ({"MMSI": 503999999}, "own_mmsi"),
])
def test_rejections_by_reason(change, reason):
    change, f = dict(change), fields()
    f["flags"] &= ~change.pop("flags_clear", 0)
    f["flags"] |= change.pop("flags_set", 0)
    f.update(change)
    stats = Counter()
    assert ais_vessel_to_report(wire(f), 0, ORIGIN, own_mmsi=503999999, stats=stats) is None
    assert stats == Counter({reason: 1})


@pytest.mark.parametrize(("change", "flag", "stationary"), [
    ({"flags_clear": mavlink.AIS_FLAGS_VALID_COG}, "no_cog", False),  # 5 m/s, course unknown
    ({"flags_clear": mavlink.AIS_FLAGS_VALID_COG, "velocity": 20}, "stationary_no_cog", True),  # 0.2 m/s
    ({"COG": 36000}, "no_cog", False),  # VALID_COG set with an out-of-range COG: as unknown
    ({"flags_clear": mavlink.AIS_FLAGS_VALID_VELOCITY}, "no_sog", False),
    ({"flags_set": mavlink.AIS_FLAGS_HIGH_VELOCITY}, "high_velocity", False),  # a lower bound only
])
def test_unknown_course_or_speed_is_still_a_target(change, flag, stationary):
    """No VALID_COG / VALID_VELOCITY, or HIGH_VELOCITY: the vessel is reported (stationary at low speed, else
    with its velocity NaN for the tracker to estimate) and flagged, never rejected."""
    change, f = dict(change), fields()
    f["flags"] &= ~change.pop("flags_clear", 0)
    f["flags"] |= change.pop("flags_set", 0)
    f.update(change)
    flagged = Counter()
    r = parse_ais_vessel(wire(f), 0, ORIGIN, flagged=flagged)
    n, e, _ = pymap3d.geodetic2ned(-33.84, 151.21, 0.0, *ORIGIN)
    assert r.target_id == MMSI and abs(r.x - n) < 20 and abs(r.y - e) < 20  # hull centre: within the hull
    if stationary:
        assert (r.vn, r.ve) == (0.0, 0.0)
    else:
        assert math.isnan(r.vn) and math.isnan(r.ve)
    assert flagged[flag] == 1
    rx = AISVesselReceiver(ORIGIN)
    assert rx.handle(wire(f), 0) is not None and rx.stats == {} and rx.flagged[flag] == 1


def test_invalid_cog_and_speed_sent_as_zero_with_flag_cleared():
    f = fields(cog_rad=math.nan, sog_mps=math.nan)
    assert f["COG"] == 0 and f["velocity"] == 0
    assert not f["flags"] & (mavlink.AIS_FLAGS_VALID_COG | mavlink.AIS_FLAGS_VALID_VELOCITY)
    r = ais_vessel_to_report(wire(f), 0, ORIGIN)  # the zeros are not taken for a stopped vessel
    assert math.isnan(r.vn) and math.isnan(r.ve)
    # a real 0 m/s with the flag set is a valid stopped vessel
    r = ais_vessel_to_report(wire(fields(sog_mps=0.0)), 0, ORIGIN)
    assert (r.vn, r.ve) == (0.0, 0.0)


def test_valid_dimensions_flag_is_trusted_not_the_values():
    f = fields()
    f["flags"] &= ~mavlink.AIS_FLAGS_VALID_DIMENSIONS
    assert math.isnan(ais_vessel_to_report(wire(f), 0, ORIGIN).radius)
    f = fields(dims=(600, 600, 70, 70))
    assert f["flags"] & mavlink.AIS_FLAGS_LARGE_BOW_DIMENSION and f["flags"] & mavlink.AIS_FLAGS_LARGE_STARBOARD_DIMENSION
    assert ais_vessel_to_report(wire(f), 0, ORIGIN).radius == pytest.approx(0.5 * math.hypot(1022, 126))


def test_wrong_message_and_missing_field():
    stats = Counter()
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert ais_vessel_to_report(hb, 0, ORIGIN, stats=stats) is None
    f = fields()
    del f["tslc"]
    assert ais_vessel_to_report(f, 0, ORIGIN, stats=stats) is None
    assert ais_vessel_to_report({**fields(), "lat": float("nan")}, 0, ORIGIN, stats=stats) is None
    assert stats == Counter({"wrong_message": 1, "missing_field": 2})


def test_tslc_time_stamping():
    r = parse_ais_vessel(wire(fields(tslc_s=3)), 100 * US, ORIGIN)
    assert r.t_us == 97 * US


def test_receiver_drops_30s_resend_and_keeps_real_updates():
    rx = AISVesselReceiver.from_config(AISConfig(own_mmsi=503999999), ORIGIN)
    t0 = 1000 * US
    first = rx.handle(wire(fields(tslc_s=2)), t0)  # contact 2 s before receipt
    assert first is not None and first.t_us == t0 - 2 * US
    # ArduPilot re-sends the unchanged vessel 30 s later; tslc is whole seconds (32.4 s -> 32)
    assert rx.handle(wire(fields(tslc_s=32)), t0 + 30_400_000) is None
    assert rx.handle(wire(fields(tslc_s=62)), t0 + 60_900_000) is None
    assert rx.stats["repeat"] == 2
    # a new contact with a new position is a report
    moved = rx.handle(wire(fields(lat=-33.8401, tslc_s=0)), t0 + 61 * US)
    assert moved is not None and moved.t_us == t0 + 61 * US
    # a moored vessel reporting the same position again minutes later is a real new report, too
    same_pos = rx.handle(wire(fields(lat=-33.8401, tslc_s=0)), t0 + 240 * US)
    assert same_pos is not None
    # an older, different state arriving late is out of order
    assert rx.handle(wire(fields(lat=-33.8402, tslc_s=200)), t0 + 241 * US) is None
    assert rx.stats["out_of_order"] == 1
    assert rx.handle(wire(fields(mmsi=503999999)), t0) is None and rx.stats["own_mmsi"] == 1
    assert rx.accepted["position"] == 3


def test_receiver_needs_origin_and_deduper_is_bounded():
    rx = AISVesselReceiver(origin=None)
    assert rx.handle(fields(), 0) is None and rx.stats["no_origin"] == 1
    d = AISVesselDeduper(tolerance_us=US, horizon_us=10 * US)
    for i in range(300):
        r = parse_ais_vessel(fields(mmsi=503000100 + i), i * US, ORIGIN)
        assert d.accept(r)
    assert len(d) <= 11 + (300 - 256)  # pruned at call 256 to entries younger than the horizon
    d.prune(300 * US)
    assert len(d) <= 11


def test_deduper_tolerance_zero_needs_exact_time():
    d = AISVesselDeduper(tolerance_us=0)
    r = parse_ais_vessel(fields(), 5 * US, ORIGIN)
    assert d.accept(r) and not d.accept(r)
    assert d.accept(parse_ais_vessel(fields(), 5 * US + 1, ORIGIN))
    assert d.dropped == Counter({"repeat": 1})


def test_receiver_rate_limits_per_mmsi():
    rx = AISVesselReceiver.from_config(AISConfig(min_report_interval_s=1.0), ORIGIN)
    lats = iter(range(10))
    def new(mmsi=MMSI):  # noqa: E306 - a new position every time, so that the deduper lets it through
        return wire(fields(mmsi=mmsi, lat=-33.84 + 1e-4 * next(lats), tslc_s=0))
    got = [rx.handle(new(), t) is not None for t in (0, 300_000, 900_000, 1_000_000)]
    assert got == [True, False, False, True] and rx.handle(new(MMSI + 1), 1_000_001) is not None
    assert rx.stats == {"rate_limited": 2} and rx.accepted["position"] == 3
