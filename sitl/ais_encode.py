"""AIS out for the SITL traffic: NMEA 0183 sentences (pyais) and MAVLink AIS_VESSEL fields.

SI in (m/s, rad, degrees only for lat/lon), AIS units out. Unknown values are passed as NaN and come
out as the AIS "not available" codes (SOG 102.3 kn, COG 360°, heading 511). Sentences are always
``!AIVDM`` (``talker_id="AI", sentence_type="VDM"``): ``VDO`` means own ship, and pyais's default is VDO.
"""

from __future__ import annotations

import math

from pyais import encode_dict

__all__ = ["ais_vessel_fields", "position_report_sentences", "static_report_sentences"]

KNOT = 1852.0 / 3600.0  # m/s per knot
NAV_STATUS_UNDEFINED = 15

# AIS_FLAGS (MAVLink common.xml)
_VALID_COG, _VALID_VELOCITY, _HIGH_VELOCITY = 2, 4, 8
_VALID_DIMENSIONS, _LARGE_BOW, _LARGE_STERN, _LARGE_PORT, _LARGE_STBD = 64, 128, 256, 512, 1024
_VALID_CALLSIGN, _VALID_NAME = 2048, 4096


def _check_mmsi(mmsi: int) -> int:
    if isinstance(mmsi, bool) or not isinstance(mmsi, int) or not 1 <= mmsi <= 999_999_999:
        raise ValueError(f"mmsi must be an integer in 1..999999999, got {mmsi!r}")
    return mmsi


def _check_latlon(lat: float, lon: float) -> None:
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise ValueError(f"lat/lon out of range: {lat!r}, {lon!r}")


def _sog_knots(sog_mps: float) -> float:
    """0.1 kn resolution; NaN -> 102.3 (not available); 102.2 means '102.2 kn or more'."""
    if not math.isfinite(sog_mps):
        return 102.3
    if sog_mps < 0:
        raise ValueError(f"sog_mps must be >= 0, got {sog_mps!r}")
    return min(round(sog_mps / KNOT, 1), 102.2)


def _cog_deg(cog_rad: float) -> float:
    """0.1° resolution in [0, 360); NaN -> 360 (not available)."""
    if not math.isfinite(cog_rad):
        return 360.0
    d = round(math.degrees(cog_rad) % 360.0, 1)
    return 0.0 if d >= 360.0 else d


def _heading_deg(heading_rad: float) -> int:
    """Whole degrees in [0, 359]; NaN -> 511 (not available)."""
    if not math.isfinite(heading_rad):
        return 511
    return round(math.degrees(heading_rad) % 360.0) % 360


def _dims(dim_a: float, dim_b: float, dim_c: float, dim_d: float) -> tuple[int, int, int, int]:
    vals = []
    for name, v, top in (("dim_a", dim_a, 511), ("dim_b", dim_b, 511), ("dim_c", dim_c, 63), ("dim_d", dim_d, 63)):
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be >= 0 m, got {v!r}")
        vals.append(min(round(v), top))  # AIS saturates: 511 / 63 mean "that or more"
    return vals[0], vals[1], vals[2], vals[3]


def _encode(data: dict, radio_channel: str, seq_id: int | None) -> list[str]:
    return encode_dict(data, talker_id="AI", sentence_type="VDM", radio_channel=radio_channel, seq_id=seq_id)


def position_report_sentences(mmsi: int, lat: float, lon: float, sog_mps: float, cog_rad: float,
                              heading_rad: float, nav_status: int = NAV_STATUS_UNDEFINED, msg_type: int = 1, *,
                              name: str = "", dims: tuple[float, float, float, float] | None = None,
                              radio_channel: str = "A", seq_id: int = 0) -> list[str]:
    """A position report as ``!AIVDM`` sentences: class A (``msg_type`` 1, 2, 3; with ``nav_status``) or
    class B (18; 19 = extended, also carrying ``name`` and ``dims`` = (A, B, C, D) metres from the
    antenna to bow, stern, port, starboard). Class B has no navigational status. Each fits one
    sentence; ``seq_id`` only matters for multi-part output."""
    mmsi = _check_mmsi(mmsi)
    _check_latlon(lat, lon)
    if msg_type not in (1, 2, 3, 18, 19):
        raise ValueError(f"msg_type must be 1, 2, 3, 18 or 19, got {msg_type!r}")
    data: dict = {"type": msg_type, "msg_type": msg_type, "mmsi": mmsi, "lat": float(lat), "lon": float(lon),
                  "speed": _sog_knots(sog_mps), "course": _cog_deg(cog_rad), "heading": _heading_deg(heading_rad)}
    if msg_type in (1, 2, 3):
        if not 0 <= int(nav_status) <= 15:
            raise ValueError(f"nav_status must be in 0..15, got {nav_status!r}")
        data["status"] = int(nav_status)  # rate of turn: pyais default, "not available"
    if msg_type == 19:
        data["shipname"] = name.upper()[:20]
        if dims is not None:
            data["to_bow"], data["to_stern"], data["to_port"], data["to_starboard"] = _dims(*dims)
    return _encode(data, radio_channel, seq_id)


def static_report_sentences(mmsi: int, name: str, dim_a: float, dim_b: float, dim_c: float, dim_d: float,
                            msg_type: int = 5, *, callsign: str = "", ship_type: int = 0,
                            radio_channel: str = "A", seq_id: int = 0) -> list[str]:
    """Static data as ``!AIVDM`` sentences: class A type 5 (one message in two fragments sharing
    ``seq_id``) or class B type 24 (two single-sentence messages, part A name and part B dimensions).
    Dimensions in metres from the antenna to bow (A), stern (B), port (C), starboard (D); 0 = unknown."""
    mmsi = _check_mmsi(mmsi)
    a, b, c, d = _dims(dim_a, dim_b, dim_c, dim_d)
    dims = {"to_bow": a, "to_stern": b, "to_port": c, "to_starboard": d}
    shipname = name.upper()[:20]
    if msg_type == 5:
        return _encode({"type": 5, "mmsi": mmsi, "shipname": shipname, "callsign": callsign.upper()[:7],
                        "ship_type": ship_type, **dims}, radio_channel, seq_id)
    if msg_type == 24:
        part_a = _encode({"type": 24, "partno": 0, "mmsi": mmsi, "shipname": shipname}, radio_channel, None)
        part_b = _encode({"type": 24, "partno": 1, "mmsi": mmsi, "ship_type": ship_type,
                          "callsign": callsign.upper()[:7], **dims}, radio_channel, None)
        return part_a + part_b
    raise ValueError(f"msg_type must be 5 or 24, got {msg_type!r}")


def ais_vessel_fields(mmsi: int, lat: float, lon: float, sog_mps: float, cog_rad: float, heading_rad: float,
                      nav_status: int = NAV_STATUS_UNDEFINED, *,
                      dims: tuple[float, float, float, float] | None = None, name: str = "", callsign: str = "",
                      tslc_s: float = 0.0, vessel_type: int = 0) -> dict:
    """Keyword arguments for pymavlink's ``ais_vessel_encode`` / ``ais_vessel_send`` / ``MAVLink_ais_vessel_message``,
    the way ArduPilot fills AIS_VESSEL: lat/lon in 1e-7 deg, COG/heading in cdeg (heading 36000 =
    unknown), velocity in cm/s; an unknown COG or velocity is sent as 0 with its VALID_* flag cleared;
    HIGH_VELOCITY from 52.5765 m/s (102.2 kn); VALID_DIMENSIONS only with all four dimensions > 0, with
    LARGE_* set where they saturate (511 m bow/stern, 63 m port/starboard). Turn rate: not valid."""
    mmsi = _check_mmsi(mmsi)
    _check_latlon(lat, lon)
    flags = 0
    cog = 0
    if math.isfinite(cog_rad):
        cog = round(math.degrees(cog_rad) % 360.0 * 100.0) % 36000
        flags |= _VALID_COG
    velocity = 0
    if math.isfinite(sog_mps):
        if sog_mps < 0:
            raise ValueError(f"sog_mps must be >= 0, got {sog_mps!r}")
        velocity = min(round(sog_mps * 100.0), 65535)
        flags |= _VALID_VELOCITY
        if sog_mps >= 102.2 * KNOT:
            flags |= _HIGH_VELOCITY
    heading = round(math.degrees(heading_rad) % 360.0 * 100.0) % 36000 if math.isfinite(heading_rad) else 36000
    bow = stern = port = stbd = 0
    if dims is not None:
        bow, stern, port, stbd = _dims(*dims)
        if bow > 0 and stern > 0 and port > 0 and stbd > 0:
            flags |= _VALID_DIMENSIONS
            flags |= (_LARGE_BOW if bow == 511 else 0) | (_LARGE_STERN if stern == 511 else 0)
            flags |= (_LARGE_PORT if port == 63 else 0) | (_LARGE_STBD if stbd == 63 else 0)
    if callsign:
        flags |= _VALID_CALLSIGN
    if name:
        flags |= _VALID_NAME
    if not 0 <= int(nav_status) <= 15:
        raise ValueError(f"nav_status must be in 0..15, got {nav_status!r}")
    return {
        "MMSI": mmsi, "lat": round(lat * 1e7), "lon": round(lon * 1e7), "COG": cog, "heading": heading,
        "velocity": velocity, "turn_rate": 0, "navigational_status": int(nav_status), "type": int(vessel_type),
        "dimension_bow": bow, "dimension_stern": stern, "dimension_port": port, "dimension_starboard": stbd,
        "callsign": callsign.upper()[:7].encode("ascii"), "name": name.upper()[:20].encode("ascii"),
        "tslc": max(0, min(round(tslc_s), 65535)), "flags": flags,
    }
