"""NMEA AIVDM decoding: real sentences (pyais encode_dict and well-known samples) through AISDecoder."""

from __future__ import annotations

import math
import random

import pymap3d
import pytest
from pyais import decode, encode_dict
from pyais.util import compute_checksum

from companion.links.ais import AISConfig, AISDecodeError, AISDecoder, hull_centre_offset, hull_radius
from sitl.ais_encode import position_report_sentences, static_report_sentences

KN = 1852.0 / 3600.0
ORIGIN = (37.80, -122.34, 0.0)

# Well-known samples (pyais README / gpsd): class A position, two-part type 5, own-ship class B.
SAMPLE_1 = "!AIVDM,1,1,,B,15M67FC000G?ufbE`FepT@3n00Sa,0*5C"
SAMPLE_5 = (
    "!AIVDM,2,1,1,A,55?MbV02;H;s<HtKR20EHE:0@T4@Dn2222222216L961O5Gf0NSQEp6ClRp8,0*1C",
    "!AIVDM,2,2,1,A,88888888880,2*25",
)
SAMPLE_VDO = "!AIVDO,1,1,,,B>qc:003wk?8mP=18D3Q3wgTiT;T,0*13"


def vdm(data: dict, **kw) -> list[str]:
    return encode_dict(data, talker_id="AI", sentence_type="VDM", **kw)


def with_checksum(body: str) -> str:
    """'!AIVDM,...,0' -> with a correct '*hh'."""
    return f"{body}*{compute_checksum(body):02X}"


def ned(lat, lon, origin=ORIGIN):
    n, e, _ = pymap3d.geodetic2ned(lat, lon, origin[2], *origin)
    return n, e


@pytest.fixture
def dec() -> AISDecoder:
    return AISDecoder(own_mmsi=244000001, origin=ORIGIN)


def test_real_class_a_sample(dec):
    (r,) = dec.feed(SAMPLE_1, 5_000_000)
    m = decode(SAMPLE_1)
    assert r.target_id == 366053209 and r.t_us == 5_000_000 and r.source == "nmea"
    n, e = ned(m.lat, m.lon)
    assert r.x == pytest.approx(n, abs=1e-6) and r.y == pytest.approx(e, abs=1e-6)
    assert (r.vn, r.ve) == (0.0, 0.0)  # SOG 0.0 kn is a valid speed
    assert r.heading == pytest.approx(math.radians(1))
    assert r.nav_status == 3  # restricted manoeuvrability: Rule 18
    assert math.isnan(r.radius)  # no static data yet


def test_units_and_ned_against_pymap3d(dec):
    lat, lon = 37.812345, -122.301234
    lines = vdm({"type": 1, "mmsi": 211000001, "lat": lat, "lon": lon, "speed": 12.3, "course": 30.0,
                 "heading": 33, "status": 0})
    (r,) = dec.feed(lines[0].encode(), 1)  # bytes in, too
    n, e = ned(decode(*lines).lat, decode(*lines).lon)
    assert (r.x, r.y) == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6))
    assert abs(r.x - ned(lat, lon)[0]) < 0.2 and abs(r.y - ned(lat, lon)[1]) < 0.2  # 1/600000 deg grid
    sog = 12.3 * KN
    assert r.vn == pytest.approx(sog * math.cos(math.radians(30)))
    assert r.ve == pytest.approx(sog * math.sin(math.radians(30)))
    assert r.heading == pytest.approx(math.radians(33)) and r.nav_status == 0


def test_heading_wrapped_to_minus_pi_pi(dec):
    (r,) = dec.feed(vdm({"type": 3, "mmsi": 211000002, "lat": 37.81, "lon": -122.33, "speed": 1.0,
                         "course": 350.0, "heading": 270})[0], 1)
    assert r.heading == pytest.approx(-math.pi / 2)


def test_real_two_part_type5_then_position_hull_centre_by_hand(dec):
    assert dec.feed(SAMPLE_5[0], 0) == [] and dec.pending == 1
    assert dec.feed(SAMPLE_5[1], 10) == [] and dec.pending == 0
    st = dec.static_data(351759000)
    assert st.name == "EVER DIADEM" and st.dims == (225, 70, 1, 31)
    # position of the same MMSI, heading 090: bow points east, starboard points south
    lat, lon = 37.81, -122.33
    (r,) = dec.feed(vdm({"type": 1, "mmsi": 351759000, "lat": lat, "lon": lon, "speed": 10.0,
                         "course": 92.0, "heading": 90})[0], 20)
    n, e = ned(lat, lon)
    # forward (225 − 70)/2 = 77.5 m -> east; starboard (31 − 1)/2 = 15 m -> south
    assert r.x == pytest.approx(n - 15.0, abs=1e-6) and r.y == pytest.approx(e + 77.5, abs=1e-6)
    assert r.radius == pytest.approx(0.5 * math.hypot(295, 32))


def test_hull_offset_uses_cog_when_heading_unknown(dec):
    dec.feed_lines(static_report_sentences(211000003, "TUG", 20, 0, 0, 6), 0)
    lat, lon = 37.805, -122.335
    (r,) = dec.feed(vdm({"type": 1, "mmsi": 211000003, "lat": lat, "lon": lon, "speed": 5.0,
                         "course": 180.0, "heading": 511})[0], 1)
    n, e = ned(lat, lon)
    assert math.isnan(r.heading)
    # COG 180: forward 10 m -> south, starboard 3 m -> west
    assert r.x == pytest.approx(n - 10.0, abs=1e-6) and r.y == pytest.approx(e - 3.0, abs=1e-6)


def test_hull_helpers():
    assert hull_centre_offset(10, 0, 0, 0, 0.0) == pytest.approx((5.0, 0.0))
    assert hull_centre_offset(0, 0, 0, 4, 0.0) == pytest.approx((0.0, 2.0))
    assert hull_centre_offset(0, 0, 0, 4, math.pi / 2) == pytest.approx((-2.0, 0.0))
    assert hull_radius(3, 1, 1, 2) == pytest.approx(2.5)  # 4 x 3 m hull: half of the 5 m diagonal
    assert math.isnan(hull_radius(0, 0, 2, 2)) and math.isnan(hull_radius(5, 5, 0, 0))


def test_static_before_and_after_position(dec):
    pos = vdm({"type": 1, "mmsi": 211000004, "lat": 37.81, "lon": -122.33, "speed": 3.0, "course": 0.0,
               "heading": 0})
    (r0,) = dec.feed_lines(pos, 0)
    assert math.isnan(r0.radius)
    dec.feed_lines(static_report_sentences(211000004, "LATE", 6, 4, 1, 1), 1)
    (r1,) = dec.feed_lines(pos, 2)
    assert r1.radius == pytest.approx(0.5 * math.hypot(10, 2))
    assert r1.x == pytest.approx(r0.x + 1.0) and r1.y == pytest.approx(r0.y)


def test_class_b_18_with_24a_24b_join(dec):
    mmsi = 338000005
    pos = vdm({"type": 18, "mmsi": mmsi, "lat": 37.79, "lon": -122.35, "speed": 4.0, "course": 270.0,
               "heading": 268})
    (r,) = dec.feed_lines(pos, 0)
    assert r.nav_status == 15 and math.isnan(r.radius)
    assert r.vn == pytest.approx(0.0, abs=1e-12) and r.ve == pytest.approx(-4.0 * KN)
    dec.feed_lines(vdm({"type": 24, "partno": 0, "mmsi": mmsi, "shipname": "SLOOP"}), 1)  # name only
    assert dec.static_data(mmsi).dims is None
    (r,) = dec.feed_lines(pos, 2)
    assert math.isnan(r.radius)
    dec.feed_lines(vdm({"type": 24, "partno": 1, "mmsi": mmsi, "to_bow": 8, "to_stern": 2, "to_port": 1,
                        "to_starboard": 2}), 3)
    st = dec.static_data(mmsi)
    assert st.name == "SLOOP" and st.dims == (8, 2, 1, 2)
    (r,) = dec.feed_lines(pos, 4)
    assert r.radius == pytest.approx(0.5 * math.hypot(10, 3))


def test_class_b_24b_before_24a_and_type19_dims(dec):
    dec.feed_lines(static_report_sentences(338000006, "CAT", 5, 5, 2, 2, msg_type=24)[::-1], 0)
    assert dec.static_data(338000006) .dims == (5, 5, 2, 2) and dec.static_data(338000006).name == "CAT"
    (r,) = dec.feed_lines(position_report_sentences(338000007, 37.8, -122.3, 2.0, 0.0, 0.0, msg_type=19,
                                                    name="EXT", dims=(4, 2, 1, 1)), 1)
    assert r.radius == pytest.approx(0.5 * math.hypot(6, 2)) and dec.static_data(338000007).name == "EXT"


@pytest.mark.parametrize(("fields", "reason"), [
    ({"lat": 91.0}, "no_position"),
    ({"lon": 181.0}, "no_position"),
])
def test_no_position_rejected_with_reason(dec, fields, reason):
    data = {"type": 1, "mmsi": 211000008, "lat": 37.8, "lon": -122.3, "speed": 5.0, "course": 10.0,
            "heading": 12, **fields}
    assert dec.feed_lines(vdm(data), 0) == []
    assert dec.stats[reason] == 1 and sum(dec.stats.values()) == 1


@pytest.mark.parametrize(("fields", "flag", "stationary"), [
    ({"speed": 102.3}, "no_sog", False),  # SOG not available
    ({"speed": 102.2}, "high_sog", False),  # "102.2 kn or more": a lower bound only
    ({"course": 360.0}, "no_cog", False),  # COG not available under way (5 kn)
    ({"course": 400.0}, "no_cog", False),  # out of range: as not available
    ({"course": 360.0, "speed": 0.0}, "stationary_no_cog", True),  # at anchor / moored
    ({"course": 360.0, "speed": 0.3}, "stationary_no_cog", True),  # drifting, below stationary_sog_kn 0.5
    ({"course": 360.0, "speed": 102.3}, "no_sog", False),
])
def test_unknown_course_or_speed_is_still_a_target(dec, fields, flag, stationary):
    """A vessel whose course or speed is unknown is an obstacle: reported (stationary, or velocity NaN for the
    tracker to estimate), flagged, never rejected."""
    data = {"type": 1, "mmsi": 211000008, "lat": 37.8, "lon": -122.3, "speed": 5.0, "course": 10.0,
            "heading": 12, **fields}
    (r,) = dec.feed_lines(vdm(data), 0)
    n, e = ned(decode(*vdm(data)).lat, decode(*vdm(data)).lon)
    assert (r.x, r.y) == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6)) and r.target_id == 211000008
    if stationary:
        assert (r.vn, r.ve) == (0.0, 0.0)
    else:
        assert math.isnan(r.vn) and math.isnan(r.ve)
    assert dec.flagged[flag] == 1 and dec.stats == {}


def test_heading_511_is_nan_not_rejected(dec):
    (r,) = dec.feed_lines(position_report_sentences(211000009, 37.8, -122.3, 3.0, 0.5, float("nan")), 0)
    assert math.isnan(r.heading) and r.vn > 0


def test_own_ship_dropped(dec):
    assert dec.feed(SAMPLE_VDO, 0) == []
    assert dec.feed_lines(encode_dict({"type": 1, "mmsi": 211000010, "lat": 37.8, "lon": -122.3, "speed": 1.0,
                                       "course": 1.0}), 0) == []  # pyais default sentence_type is VDO
    assert dec.stats["own_ship_vdo"] == 2
    assert dec.feed_lines(position_report_sentences(244000001, 37.8, -122.3, 1.0, 0.0, 0.0), 0) == []
    assert dec.feed_lines(static_report_sentences(244000001, "ME", 1, 1, 1, 1), 0) == []
    assert dec.stats["own_mmsi"] == 2 and dec.static_data(244000001) is None


def test_no_origin_yet_keeps_static(dec):
    d = AISDecoder(origin=None)
    d.feed_lines(static_report_sentences(211000011, "S", 2, 2, 1, 1), 0)
    assert d.feed(SAMPLE_1, 0) == [] and d.stats["no_origin"] == 1
    assert d.static_data(211000011).dims == (2, 2, 1, 1)
    d.origin = ORIGIN
    assert len(d.feed(SAMPLE_1, 1)) == 1
    with pytest.raises(ValueError):
        d.origin = (95.0, 0.0, 0.0)


def test_bad_input_counted(dec):
    bad_ck = SAMPLE_1[:-2] + "00"
    truncated = with_checksum("!AIVDM,1,1,,B,15M67FC000G?ufbE`Fe,0")  # valid checksum, 114 bits
    lines = [bad_ck, "", "hello world", "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47",
             truncated, SAMPLE_1[:20], "!AIVDM,1,1,,B,15M67FC000G?ufbE`FepT@3n00Sa,0", b"\xff\xfe!AIVDM",
             with_checksum("!AIVDM,1,1,,B,15M67FC000G?ufbE`FepT@3n00S~,0"), None]
    for line in lines:
        assert dec.feed(line, 0) == []
    assert dec.stats["bad_checksum"] >= 2  # wrong and missing checksum
    assert dec.stats["truncated"] == 1 and dec.stats["empty"] == 1 and dec.stats["not_ais"] == 1
    assert sum(dec.stats.values()) == len(lines)


def test_unsupported_type_counted(dec):
    base_station = vdm({"type": 4, "mmsi": 3669702, "lon": -122.3, "lat": 37.8})
    assert dec.feed_lines(base_station, 0) == [] and dec.stats["unsupported_type"] == 1


def test_fragments_orphan_timeout_and_order(dec):
    a, b = SAMPLE_5
    assert dec.feed(b, 0) == [] and dec.stats["orphan_fragment"] == 1
    dec.feed(a, 0)
    dec.feed(SAMPLE_1, 3_000_000)  # 3 s later: the incomplete type 5 is timed out
    assert dec.stats["fragment_timeout"] == 1 and dec.pending == 0
    dec.feed(b, 3_000_001)
    assert dec.stats["orphan_fragment"] == 2 and dec.static_data(351759000) is None
    dec.feed(a, 4_000_000)
    dec.feed(a, 4_000_001)  # a repeated first fragment supersedes
    assert dec.stats["fragment_incomplete"] == 1
    dec.feed(b, 4_000_002)
    assert dec.static_data(351759000).name == "EVER DIADEM"


def test_interleaved_multipart_by_sequence_id(dec):
    s1 = static_report_sentences(211000012, "ONE", 3, 3, 1, 1, seq_id=1)
    s2 = static_report_sentences(211000013, "TWO", 5, 5, 2, 2, seq_id=2, radio_channel="B")
    s3 = static_report_sentences(211000014, "THREE", 7, 7, 3, 3, seq_id=3)
    for line in (s1[0], s2[0], s3[0], s2[1], s3[1], s1[1]):
        dec.feed(line, 0)
    assert [dec.static_data(m).name for m in (211000012, 211000013, 211000014)] == ["ONE", "TWO", "THREE"]
    assert sum(dec.stats.values()) == 0


def test_pending_bounded():
    d = AISDecoder(origin=ORIGIN, max_pending=2)
    for i in range(4):
        d.feed(static_report_sentences(211000020 + i, "X", 1, 1, 1, 1, seq_id=i)[0], i)
    assert d.pending == 2 and d.stats["fragment_overflow"] == 2


def test_static_store_bounded():
    d = AISDecoder(origin=ORIGIN, max_vessels=3)
    for i in range(5):
        d.feed_lines(static_report_sentences(211000030 + i, "X", 1, 1, 1, 1), i)
    assert d.static_data(211000030) is None and d.static_data(211000034) is not None


def test_tag_block_sentence(dec):
    line = "\\s:2573535,c:1671533231*08\\" + SAMPLE_1
    assert len(dec.feed(line, 0)) == 1


def test_config_and_error_type():
    cfg = AISConfig.from_table({"own_mmsi": 244000001, "fragment_timeout_s": 1.0})
    d = AISDecoder.from_config(cfg, ORIGIN)
    assert d.own_mmsi == 244000001 and d.fragment_timeout_us == 1_000_000
    from companion.config import ConfigError
    with pytest.raises(ConfigError, match="ais.bogus"):
        AISConfig.from_table({"bogus": 1})
    with pytest.raises(ConfigError, match="ais.own_mmsi"):
        AISConfig.from_table({"own_mmsi": 0})
    err = AISDecodeError("no_sog", "x")
    assert isinstance(err, ValueError) and err.reason == "no_sog"


def test_sitl_encoder_is_vdm_and_pyais_reads_it():
    for t in (1, 2, 3, 18, 19):
        lines = position_report_sentences(211000040, 37.8, -122.3, 7.5, math.radians(123.4),
                                          math.radians(125), 7, msg_type=t)
        assert all(s.startswith("!AIVDM") for s in lines)
        m = decode(*lines)
        assert m.msg_type == t and m.speed == pytest.approx(7.5 / KN, abs=0.05)
        assert m.course == pytest.approx(123.4) and m.heading == 125
    m = decode(*position_report_sentences(211000041, 0.0, 0.0, float("nan"), float("nan"), float("nan")))
    assert (m.speed, m.course, m.heading) == (102.3, 360.0, 511)
    lines = static_report_sentences(211000042, "Alpha", 600, 3, 70, 2)
    assert len(lines) == 2 and all(s.startswith("!AIVDM") for s in lines)
    m = decode(*lines)
    assert (m.shipname, m.to_bow, m.to_stern, m.to_port, m.to_starboard) == ("ALPHA", 511, 3, 63, 2)
    with pytest.raises(ValueError):
        position_report_sentences(0, 0.0, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        static_report_sentences(211000043, "X", 1, 1, 1, 1, msg_type=19)


def test_fuzz_random_and_mutated_lines_never_crash(dec):
    rng = random.Random(20240601)
    valid = [SAMPLE_1, *SAMPLE_5, SAMPLE_VDO]
    for i in range(40):
        valid += position_report_sentences(200000000 + i, rng.uniform(37.7, 37.9), rng.uniform(-122.4, -122.2),
                                           rng.uniform(0, 15), rng.uniform(-3, 3), rng.uniform(-3, 3),
                                           msg_type=rng.choice((1, 18, 19)))
        valid += static_report_sentences(200000000 + i, "F", 3, 3, 1, 1, msg_type=rng.choice((5, 24)))
    armour = "0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVW`abcdefghijklmnopqrstuvw"
    n_lines, reports = 2000, []
    for k in range(n_lines):
        kind = rng.random()
        if kind < 0.25:
            line: str | bytes = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 100)))
        elif kind < 0.5:
            s = list(rng.choice(valid))
            for _ in range(rng.randrange(1, 4)):
                s[rng.randrange(len(s))] = chr(rng.randrange(32, 127))
            line = "".join(s)
        elif kind < 0.75:  # payload mutated with a correct checksum: decodes to something, must stay sane
            s = rng.choice(valid)
            head, payload, tail = s.rsplit(",", 2)[0], s.split(",")[5], s.split(",")[6].split("*")[0]
            p = list(payload)
            if p:
                for _ in range(rng.randrange(1, 4)):
                    p[rng.randrange(len(p))] = rng.choice(armour)
            if rng.random() < 0.3:
                p = p[: rng.randrange(len(p) + 1)]
            line = with_checksum(",".join(head.split(",")[:5]) + "," + "".join(p) + "," + tail)
        else:
            line = rng.choice(valid)
        reports += dec.feed(line, k * 1000)
    assert reports, "valid lines must still decode amid garbage"
    for r in reports:
        assert math.isfinite(r.x) and math.isfinite(r.y)
        assert (math.isfinite(r.vn) and math.isfinite(r.ve)) or (math.isnan(r.vn) and math.isnan(r.ve))
        assert not math.hypot(r.vn, r.ve) >= 102.2 * KN
        assert 0 <= r.nav_status <= 15 and 1 <= r.target_id <= 999_999_999
        assert math.isnan(r.heading) or -math.pi < r.heading <= math.pi
    assert sum(dec.stats.values()) > n_lines * 0.3


def test_type27_long_range_position(dec):
    """Type 27: 1/10' position, whole knots and degrees; 63 kn / 511° are "not available"."""
    base = {"type": 27, "mmsi": 211000050, "lat": 37.81, "lon": -122.31, "speed": 12, "course": 90, "status": 0}
    (r,) = dec.feed_lines(vdm(base), 0)
    m = decode(*vdm(base))
    n, e = ned(m.lat, m.lon)
    assert (r.x, r.y) == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6))
    assert abs(m.lat - 37.81) < 1 / 600 and r.vn == pytest.approx(0.0, abs=1e-9) and r.ve == pytest.approx(12 * KN)
    assert r.nav_status == 0 and math.isnan(r.heading) and r.source == "nmea"
    (r,) = dec.feed_lines(vdm({**base, "mmsi": 211000051, "speed": 63}), 0)
    assert math.isnan(r.vn) and dec.flagged["no_sog"] == 1
    (r,) = dec.feed_lines(vdm({**base, "mmsi": 211000052, "speed": 0, "course": 511}), 0)
    assert (r.vn, r.ve) == (0.0, 0.0) and dec.flagged["stationary_no_cog"] == 1
    (r,) = dec.feed_lines(vdm({**base, "mmsi": 211000053, "course": 511}), 0)
    assert math.isnan(r.vn) and dec.flagged["no_cog"] == 1
    assert dec.feed_lines(vdm({**base, "mmsi": 211000054, "lat": 91.0, "lon": 181.0}), 0) == []
    assert dec.stats == {"no_position": 1}


def test_type21_aid_to_navigation_is_a_stationary_target(dec):
    data = {"type": 21, "mmsi": 993660001, "aid_type": 22, "name": "NORTH CARDINAL", "lat": 37.805,
            "lon": -122.35, "to_bow": 2, "to_stern": 2, "to_port": 1, "to_starboard": 1, "virtual_aid": 0}
    (r,) = dec.feed_lines(vdm(data), 5)
    n, e = ned(decode(*vdm(data)).lat, decode(*vdm(data)).lon)
    assert r.target_id == 993660001 and r.t_us == 5 and (r.vn, r.ve) == (0.0, 0.0)
    assert (r.x, r.y) == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6))  # no heading: no offset
    assert r.radius == pytest.approx(hull_radius(2, 2, 1, 1)) and dec.accepted["aton"] == 1
    (r,) = dec.feed_lines(vdm({**data, "mmsi": 993660002, "to_bow": 0, "to_stern": 0, "virtual_aid": 1}), 6)
    assert math.isnan(r.radius) and (r.vn, r.ve) == (0.0, 0.0)  # a virtual mark is still a hazard to avoid


def test_rate_limit_per_mmsi_before_decoding():
    """At most one position report per MMSI per min_report_interval_s; static data are never limited."""
    d = AISDecoder.from_config(AISConfig(min_report_interval_s=1.0), origin=ORIGIN)
    a = position_report_sentences(211000060, 37.8, -122.3, 3.0, 0.5, 0.5)
    b = position_report_sentences(211000061, 37.8, -122.3, 3.0, 0.5, 0.5)
    got = [len(d.feed_lines(s, t)) for t, s in ((0, a), (0, b), (400_000, a), (999_999, a), (1_000_000, a),
                                                (1_500_000, b))]
    assert got == [1, 1, 0, 0, 1, 1] and d.stats == {"rate_limited": 2}
    for t in range(5):
        d.feed_lines(static_report_sentences(211000060, "S", 2, 2, 1, 1), 1_000_001 + t)
    assert d.accepted["static"] == 5 and d.stats == {"rate_limited": 2}
    off = AISDecoder.from_config(AISConfig(min_report_interval_s=0.0), origin=ORIGIN)
    assert sum(len(off.feed_lines(a, 0)) for _ in range(5)) == 5


def test_local_frame_is_pymap3d_geodetic2ned():
    from companion.links.ais import LocalFrame
    rng = random.Random(3)
    for _ in range(200):
        origin = (rng.uniform(-80, 80), rng.uniform(-180, 180), rng.uniform(-50, 50))
        lat, lon = origin[0] + rng.uniform(-0.5, 0.5), origin[1] + rng.uniform(-0.5, 0.5)
        n, e, _ = pymap3d.geodetic2ned(lat, lon, origin[2], *origin)
        got = LocalFrame(origin).ned(lat, lon)
        assert got == (pytest.approx(n, abs=1e-6), pytest.approx(e, abs=1e-6))
    with pytest.raises(ValueError):
        LocalFrame((91.0, 0.0, 0.0))
