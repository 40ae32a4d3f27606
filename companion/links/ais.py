"""AIS in: NMEA 0183 ``!AIVDM`` (pyais) and MAVLink ``AIS_VESSEL`` -> ``TargetReport`` (local NED, SI).

Typed records in, typed records out. Nothing here reads a clock: every call takes ``t_rx_us``, the
receive time the caller stamped. Bad input never raises out of ``AISDecoder.feed`` or
``AISVesselReceiver.handle``: it is rejected, counted in ``stats`` (a ``Counter`` by reason) and logged
(the first time per reason at WARNING, then at DEBUG).

Conventions (DESIGN §3, §8):

- Position: pymap3d ``geodetic2ned(lat, lon, h0, *origin)``; AIS has no altitude, so a target is put at
  the origin's height ``h0`` (the local sea surface).
- Units converted once here: knots -> m/s, degrees / centidegrees -> rad, 1e-7 deg -> deg.
- Velocity (vn, ve) = SOG·(cos COG, sin COG). A position without SOG or COG cannot feed a
  constant-velocity tracker: it is rejected (``no_sog`` / ``no_cog``; AIS_VESSEL: ``no_velocity`` /
  ``no_cog``, from the ``flags`` bits, never from sentinel values). SOG 102.2 kn ("102.2 or more") and
  AIS_VESSEL ``HIGH_VELOCITY`` give only a lower bound: rejected as ``high_sog`` / ``high_velocity``.
- Heading 511 (NMEA) or >= 36000 cdeg (AIS_VESSEL; ArduPilot sends 511·100) -> NaN.
- Hull centre: AIS positions are the antenna's. With dimensions A/B/C/D (antenna to bow/stern/port/
  starboard) the centre is antenna + R(ψ)·[(A − B)/2, (D − C)/2] in body axes (x forward, y starboard),
  ψ = heading, or COG when the heading is unknown. The radius is half the hull diagonal,
  0.5·hypot(A + B, C + D): the smallest circle about the centre that holds the whole rectangle.
  Dimensions are "not available" when A + B = 0 or C + D = 0; then no offset and radius NaN (the
  tracker uses its default). The saturated values 511 / 63 ("that or more") are used as they are.
- Static data (type 5, 19, 24 A/B; AIS_VESSEL dimensions) are kept per MMSI and joined to position
  reports whichever arrives first.
- ``!AIVDO`` (own ship) and the configured own MMSI are dropped (``own_ship_vdo`` / ``own_mmsi``): the
  boat would otherwise avoid itself.

MAVLink AIS_VESSEL: ArduPilot re-sends an unchanged vessel every 30 s with ``tslc`` (seconds since last
contact, truncated to whole seconds). A report is valid at ``t_rx − tslc`` and ``AISVesselDeduper`` drops
re-sends (same MMSI, same content, validity time within a tolerance), or the tracker would see a
stopped target.
"""

from __future__ import annotations

import logging
import math
import re
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import pymap3d
from pyais.exceptions import AISBaseException
from pyais.messages import AISSentence, NMEASentenceFactory

from companion.config import _p, build
from companion.core.types import NAV_STATUS_UNDEFINED, US, TargetReport
from companion.links.nmea_io import AISLinkError, AISSerialSource, AISUdpSource, LineSource

__all__ = [
    "AISConfig", "AISDecodeError", "AISDecoder", "AISLink", "AISLinkError", "AISSerialSource",
    "AISUdpSource", "AISVesselDeduper", "AISVesselReceiver", "LineSource", "StaticData",
    "ais_vessel_to_report", "hull_centre_offset", "hull_radius", "open_ais_link", "parse_ais_vessel",
]

log = logging.getLogger(__name__)

KNOT = 1852.0 / 3600.0  # m/s per knot
Origin = tuple[float, float, float]  # (lat0 deg, lon0 deg, h0 m)

# AIS_FLAGS (MAVLink common.xml, checked against pymavlink's mavlink.AIS_FLAGS_*)
AIS_FLAGS_POSITION_ACCURACY = 1
AIS_FLAGS_VALID_COG = 2
AIS_FLAGS_VALID_VELOCITY = 4
AIS_FLAGS_HIGH_VELOCITY = 8
AIS_FLAGS_VALID_TURN_RATE = 16
AIS_FLAGS_TURN_RATE_SIGN_ONLY = 32
AIS_FLAGS_VALID_DIMENSIONS = 64
AIS_FLAGS_LARGE_BOW_DIMENSION = 128
AIS_FLAGS_LARGE_STERN_DIMENSION = 256
AIS_FLAGS_LARGE_PORT_DIMENSION = 512
AIS_FLAGS_LARGE_STARBOARD_DIMENSION = 1024
AIS_FLAGS_VALID_CALLSIGN = 2048
AIS_FLAGS_VALID_NAME = 4096

# Minimum payload bits per message type (ITU-R M.1371; type 5 is often sent as 420 bits, 24A as 160):
# anything shorter is truncated, and pyais would decode the fields it can reach from partial bits.
_MIN_BITS = {1: 168, 2: 168, 3: 168, 5: 420, 18: 168, 19: 312, 24: 160}
_POSITION_TYPES = frozenset((1, 2, 3, 18, 19))
_OTHER_NMEA_RE = re.compile(rb"^(\\[^\\]*\\)?[$!][A-Z]{5},")
_SENTENCE_RE = re.compile(rb"^![A-Z]{2}VD[MO],[1-9],[1-9],[0-9]?,[AB12]?,[0-W`-w]*,[0-5]\*[0-9A-Fa-f]{2}$")


class AISDecodeError(ValueError):
    """One sentence, message or AIS_VESSEL could not be used; ``reason`` is the ``stats`` key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True, kw_only=True)
class AISConfig:
    """Everything the AIS links take, in one place; ``from_table`` loads it with the strict TOML loader."""

    own_mmsi: int | None = _p("-", 1, 999_999_999, default=None)  # own ship, dropped (None: only AIVDO)
    fragment_timeout_s: float = _p("s", 0.0, 60.0, lo_open=True, default=2.0)  # multi-part assembly
    max_pending_messages: int = _p("-", 1, 10_000, default=32)  # multi-part messages being assembled
    max_vessels: int = _p("-", 1, 1_000_000, default=4096)  # static records kept (oldest evicted)
    vessel_dedup_tolerance_s: float = _p("s", 0.0, 30.0, default=1.5)  # AIS_VESSEL repeat window
    vessel_dedup_horizon_s: float = _p("s", 0.0, lo_open=True, default=600.0)  # forget after (ArduPilot 600 s)
    source: str = field(default="udp", metadata={"choices": ("udp", "serial")})
    udp_host: str = field(default="127.0.0.1")
    udp_port: int = _p("-", 0, 65535, default=10110)
    serial_device: str = field(default="")
    serial_baud: int = _p("baud", 1, default=38400)

    @staticmethod
    def from_table(table: Mapping[str, Any], prefix: str = "ais.") -> AISConfig:
        return build(AISConfig, dict(table), prefix)


# --------------------------------------------------------------------------- geometry helpers


def _dims_ok(a: float, b: float, c: float, d: float) -> bool:
    return (a + b) > 0 and (c + d) > 0


def hull_centre_offset(a: float, b: float, c: float, d: float, psi: float) -> tuple[float, float]:
    """(north, east) from the antenna to the hull centre: R(ψ)·[(A − B)/2, (D − C)/2]."""
    fx, fy = 0.5 * (a - b), 0.5 * (d - c)  # body: forward, starboard
    cs, sn = math.cos(psi), math.sin(psi)
    return cs * fx - sn * fy, sn * fx + cs * fy


def hull_radius(a: float, b: float, c: float, d: float) -> float:
    """Half the hull diagonal, 0.5·hypot(A + B, C + D); NaN when the dimensions are not available."""
    return 0.5 * math.hypot(a + b, c + d) if _dims_ok(a, b, c, d) else math.nan


@dataclass(frozen=True, slots=True)
class StaticData:
    """Static data of one MMSI; dimensions in metres from the antenna (None = not available)."""

    mmsi: int
    name: str = ""
    dims: tuple[int, int, int, int] | None = None  # A to bow, B to stern, C to port, D to starboard
    t_us: int = 0  # when last updated


def _make_report(mmsi: int, t_us: int, lat: float, lon: float, sog_mps: float, cog: float, heading: float,
                 nav_status: int, dims: tuple[int, int, int, int] | None, origin: Origin, source: str) -> TargetReport:
    lat0, lon0, h0 = origin
    n, e, _d = pymap3d.geodetic2ned(lat, lon, h0, lat0, lon0, h0)
    radius = math.nan
    if dims is not None and _dims_ok(*dims):
        dn, de = hull_centre_offset(*dims, heading if math.isfinite(heading) else cog)
        n, e = n + dn, e + de
        radius = hull_radius(*dims)
    return TargetReport(
        target_id=int(mmsi), t_us=int(t_us), x=float(n), y=float(e),
        vn=sog_mps * math.cos(cog), ve=sog_mps * math.sin(cog),
        radius=radius, heading=_wrap(heading), nav_status=int(nav_status), source=source,
    )


def _wrap(a: float) -> float:
    """Wrap to (-π, π]; NaN stays NaN."""
    if not math.isfinite(a):
        return a
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


# --------------------------------------------------------------------------- rejection counting


class _Counted:
    """Counts and logs rejections: first of each reason at WARNING, the rest at DEBUG."""

    _what = "AIS"

    def __init__(self) -> None:
        self.stats: Counter = Counter()  # rejections by reason
        self.accepted: Counter = Counter()  # good events by kind

    @property
    def rejected(self) -> Counter:  # the name the tracker uses for the same thing
        return self.stats

    def _reject(self, err: AISDecodeError, raw: object = "") -> None:
        first = self.stats[err.reason] == 0
        self.stats[err.reason] += 1
        level = logging.WARNING if first else logging.DEBUG
        if log.isEnabledFor(level):
            tail = " (further ones counted in stats)" if first else ""
            log.log(level, "%s rejected: %s %r%s", self._what, err, raw, tail)


# --------------------------------------------------------------------------- NMEA decoder


@dataclass
class _Pending:
    parts: list[AISSentence]
    t_first_us: int


class AISDecoder(_Counted):
    """NMEA 0183 AIVDM/AIVDO lines -> ``TargetReport`` (``source="nmea"``).

    ``feed(line, t_rx_us)`` takes one sentence (str or bytes, with or without a tag block) and returns
    the reports it completes (0 or 1). Multi-part messages are assembled per (sentence type, sequence
    id, channel, fragment count); fragments must arrive in order; an incomplete message older than
    ``fragment_timeout_us`` is dropped (``fragment_timeout``), a fragment with no message to join is an
    ``orphan_fragment``. ``origin`` may be None until the first fix (position reports are then rejected
    as ``no_origin``; static data are still kept) and can be set later.
    """

    _what = "AIS NMEA"

    def __init__(self, own_mmsi: int | None = None, origin: Origin | None = None, *,
                 fragment_timeout_us: int = 2 * US, max_pending: int = 32, max_vessels: int = 4096) -> None:
        super().__init__()
        self.own_mmsi = own_mmsi
        self.origin = origin
        self.fragment_timeout_us = int(fragment_timeout_us)
        self.max_pending = int(max_pending)
        self.max_vessels = int(max_vessels)
        self._pending: dict[tuple, _Pending] = {}
        self._static: dict[int, StaticData] = {}

    @classmethod
    def from_config(cls, cfg: AISConfig, origin: Origin | None = None) -> AISDecoder:
        return cls(cfg.own_mmsi, origin, fragment_timeout_us=round(cfg.fragment_timeout_s * US),
                   max_pending=cfg.max_pending_messages, max_vessels=cfg.max_vessels)

    @property
    def origin(self) -> Origin | None:
        return self._origin

    @origin.setter
    def origin(self, origin: Origin | None) -> None:
        if origin is not None:
            lat0, lon0, h0 = (float(v) for v in origin)
            if not (abs(lat0) <= 90 and abs(lon0) <= 180 and math.isfinite(h0)):
                raise ValueError(f"AIS origin out of range: {origin!r}")
            origin = (lat0, lon0, h0)
        self._origin = origin

    def static_data(self, mmsi: int) -> StaticData | None:
        return self._static.get(int(mmsi))

    @property
    def pending(self) -> int:
        """Multi-part messages waiting for fragments."""
        return len(self._pending)

    def feed_lines(self, lines: Iterable[str | bytes], t_rx_us: int) -> list[TargetReport]:
        out: list[TargetReport] = []
        for line in lines:
            out.extend(self.feed(line, t_rx_us))
        return out

    def feed(self, line: str | bytes, t_rx_us: int) -> list[TargetReport]:
        self._expire(t_rx_us)
        try:
            report = self._feed(line, int(t_rx_us))
        except AISDecodeError as err:
            self._reject(err, line)
            return []
        return [] if report is None else [report]

    # -- internals

    def _expire(self, t_rx_us: int) -> None:
        old = [k for k, p in self._pending.items() if t_rx_us - p.t_first_us > self.fragment_timeout_us]
        for k in old:
            del self._pending[k]
            self._reject(AISDecodeError("fragment_timeout", f"incomplete multi-part message {k}"))

    def _feed(self, line: str | bytes, t_rx_us: int) -> TargetReport | None:
        sentence = self._parse(line)
        if sentence.frag_cnt == 1:
            return self._message(sentence, t_rx_us)
        key = (sentence.type, sentence.seq_id, sentence.channel, sentence.frag_cnt)
        pend = self._pending.get(key)
        if sentence.frag_num == 1:
            if pend is not None:
                self._reject(AISDecodeError("fragment_incomplete", f"superseded multi-part message {key}"))
            if pend is None and len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].t_first_us)
                del self._pending[oldest]
                self._reject(AISDecodeError("fragment_overflow", f"too many multi-part messages, dropped {oldest}"))
            self._pending[key] = _Pending([sentence], t_rx_us)
            return None
        if pend is None or sentence.frag_num != len(pend.parts) + 1:
            if pend is not None:  # out of order: the message cannot be completed any more
                del self._pending[key]
            raise AISDecodeError("orphan_fragment", f"fragment {sentence.frag_num}/{sentence.frag_cnt} of {key}")
        pend.parts.append(sentence)
        if sentence.frag_num < sentence.frag_cnt:
            return None
        del self._pending[key]
        try:
            whole = AISSentence.assemble_from_iterable(pend.parts)
        except Exception as exc:  # pyais internals on odd input: never crash the link
            raise AISDecodeError("garbage", f"cannot assemble: {exc}") from exc
        return self._message(whole, t_rx_us)

    @staticmethod
    def _parse(line: str | bytes) -> AISSentence:
        if isinstance(line, str):
            raw = line.encode("ascii", errors="replace")
        elif isinstance(line, bytes | bytearray | memoryview):
            raw = bytes(line)
        else:
            raise AISDecodeError("garbage", f"not text: {type(line).__name__}")
        raw = raw.strip()
        if not raw:
            raise AISDecodeError("empty")
        if len(raw) > 1024:
            raise AISDecodeError("garbage", "line too long")
        try:
            sentence = NMEASentenceFactory.produce(raw)
        except AISBaseException as exc:
            # another NMEA sentence ($GPGGA, ...) is not an error of the AIS feed, just not ours
            other_nmea = type(exc).__name__ == "UnknownMessageException" and _OTHER_NMEA_RE.match(raw)
            reason = "not_ais" if other_nmea else "garbage"
            raise AISDecodeError(reason, str(exc)[:80]) from exc
        except Exception as exc:  # pyais raises plain ValueError/IndexError on some malformed input
            raise AISDecodeError("garbage", f"{type(exc).__name__}: {exc}"[:80]) from exc
        if not isinstance(sentence, AISSentence):
            raise AISDecodeError("not_ais", sentence.__class__.__name__)
        if not sentence.is_valid:
            raise AISDecodeError("bad_checksum")
        if not _SENTENCE_RE.match(sentence.raw):
            raise AISDecodeError("garbage", "malformed fields or payload characters")
        return sentence

    def _message(self, sentence: AISSentence, t_rx_us: int) -> TargetReport | None:
        if sentence.type == "VDO":
            raise AISDecodeError("own_ship_vdo")
        bits = len(sentence.payload) * 6 - sentence.fill_bits
        if bits < 38:
            raise AISDecodeError("truncated", f"{bits} bits")
        msg_type = sentence.ais_id
        if msg_type not in _MIN_BITS:
            raise AISDecodeError("unsupported_type", f"type {msg_type}")
        if bits < _MIN_BITS[msg_type]:
            raise AISDecodeError("truncated", f"type {msg_type} with {bits} bits")
        try:
            msg = sentence.decode()
        except Exception as exc:  # pyais: UnknownPartNoException, attrs errors on odd payloads
            raise AISDecodeError("decode_error", f"{type(exc).__name__}: {exc}"[:80]) from exc
        mmsi = int(msg.mmsi)
        if not 1 <= mmsi <= 999_999_999:
            raise AISDecodeError("bad_mmsi", str(mmsi))
        if self.own_mmsi is not None and mmsi == self.own_mmsi:
            raise AISDecodeError("own_mmsi", str(mmsi))
        if msg_type in (5, 19, 24):
            self._store_static(msg, msg_type, t_rx_us)
        if msg_type not in _POSITION_TYPES:
            self.accepted["static"] += 1
            return None
        return self._position(msg, msg_type, mmsi, t_rx_us)

    def _store_static(self, msg: Any, msg_type: int, t_rx_us: int) -> None:
        mmsi = int(msg.mmsi)
        old = self._static.pop(mmsi, None) or StaticData(mmsi)
        name, dims = old.name, old.dims
        if hasattr(msg, "shipname"):
            name = (msg.shipname or "").strip()
        if hasattr(msg, "to_bow"):  # 5, 19, 24 B (not the auxiliary-craft variant)
            d = (int(msg.to_bow), int(msg.to_stern), int(msg.to_port), int(msg.to_starboard))
            dims = d if _dims_ok(*d) else None
        self._static[mmsi] = StaticData(mmsi, name, dims, t_rx_us)
        while len(self._static) > self.max_vessels:  # dicts keep insertion order: oldest update first
            del self._static[next(iter(self._static))]

    def _position(self, msg: Any, msg_type: int, mmsi: int, t_rx_us: int) -> TargetReport:
        if self._origin is None:
            raise AISDecodeError("no_origin", str(mmsi))
        lat, lon, sog, cog, hdg = msg.lat, msg.lon, msg.speed, msg.course, msg.heading
        if lat is None or lon is None or not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise AISDecodeError("no_position", f"{mmsi}: lat {lat}, lon {lon}")
        if sog is None or sog >= 102.3:
            raise AISDecodeError("no_sog", str(mmsi))
        if sog >= 102.2:
            raise AISDecodeError("high_sog", f"{mmsi}: 102.2 kn or more")
        if cog is None or not 0.0 <= cog < 360.0:
            raise AISDecodeError("no_cog", f"{mmsi}: {cog}")
        heading = math.radians(hdg) if hdg is not None and 0 <= hdg < 360 else math.nan
        nav = int(msg.status) if msg_type in (1, 2, 3) else NAV_STATUS_UNDEFINED
        st = self._static.get(mmsi)
        report = _make_report(mmsi, t_rx_us, lat, lon, sog * KNOT, math.radians(cog), heading, nav,
                              st.dims if st else None, self._origin, "nmea")
        self.accepted["position"] += 1
        return report


# --------------------------------------------------------------------------- MAVLink AIS_VESSEL

_VESSEL_FIELDS = ("MMSI", "lat", "lon", "COG", "heading", "velocity", "navigational_status",
                  "dimension_bow", "dimension_stern", "dimension_port", "dimension_starboard", "tslc", "flags")


def _vessel_fields(msg: Any) -> dict[str, Any]:
    if isinstance(msg, Mapping):
        src = msg
        get = src.get
    else:
        get_type = getattr(msg, "get_type", None)
        if get_type is not None and get_type() != "AIS_VESSEL":
            raise AISDecodeError("wrong_message", str(get_type()))
        def get(k):  # noqa: E306
            return getattr(msg, k, None)
    out = {}
    for k in _VESSEL_FIELDS:
        v = get(k)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise AISDecodeError("missing_field", f"{k}={v!r}")
        out[k] = int(v)
    return out


def parse_ais_vessel(msg: Any, t_rx_us: int, origin: Origin, own_mmsi: int | None = None) -> TargetReport:
    """One AIS_VESSEL (pymavlink message or dict of its fields) -> ``TargetReport`` (``source="mavlink"``),
    valid at ``t_rx_us − tslc``; raises ``AISDecodeError`` when it cannot be used."""
    f = _vessel_fields(msg)
    mmsi, flags = f["MMSI"], f["flags"]
    if not 1 <= mmsi <= 999_999_999:
        raise AISDecodeError("bad_mmsi", str(mmsi))
    if own_mmsi is not None and mmsi == own_mmsi:
        raise AISDecodeError("own_mmsi", str(mmsi))
    lat, lon = f["lat"] * 1e-7, f["lon"] * 1e-7
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0) or (f["lat"] == 0 and f["lon"] == 0):
        raise AISDecodeError("no_position", f"{mmsi}: lat {lat}, lon {lon}")
    if not flags & AIS_FLAGS_VALID_VELOCITY:
        raise AISDecodeError("no_velocity", str(mmsi))
    if flags & AIS_FLAGS_HIGH_VELOCITY:
        raise AISDecodeError("high_velocity", f"{mmsi}: 52.6 m/s or more")
    if not flags & AIS_FLAGS_VALID_COG:
        raise AISDecodeError("no_cog", str(mmsi))
    if not 0 <= f["COG"] < 36000:
        raise AISDecodeError("no_cog", f"{mmsi}: COG {f['COG']} cdeg with VALID_COG set")
    heading = math.radians(f["heading"] / 100.0) if 0 <= f["heading"] < 36000 else math.nan
    dims = None
    if flags & AIS_FLAGS_VALID_DIMENSIONS:
        d = (f["dimension_bow"], f["dimension_stern"], f["dimension_port"], f["dimension_starboard"])
        dims = d if _dims_ok(*d) else None
    nav = f["navigational_status"] if 0 <= f["navigational_status"] <= 15 else NAV_STATUS_UNDEFINED
    t_valid = int(t_rx_us) - max(f["tslc"], 0) * US
    return _make_report(mmsi, t_valid, lat, lon, f["velocity"] / 100.0, math.radians(f["COG"] / 100.0),
                        heading, nav, dims, origin, "mavlink")


def ais_vessel_to_report(msg: Any, t_rx_us: int, origin: Origin, own_mmsi: int | None = None,
                         stats: Counter | None = None) -> TargetReport | None:
    """``parse_ais_vessel`` that returns None instead of raising, counting the reason in ``stats``."""
    try:
        return parse_ais_vessel(msg, t_rx_us, origin, own_mmsi)
    except AISDecodeError as err:
        if stats is not None:
            stats[err.reason] += 1
        log.debug("AIS_VESSEL rejected: %s", err)
        return None


def _same(a: TargetReport, b: TargetReport) -> bool:
    """Same content (NaN equals NaN), ignoring the validity time."""
    for x, y in ((a.x, b.x), (a.y, b.y), (a.vn, b.vn), (a.ve, b.ve), (a.radius, b.radius), (a.heading, b.heading)):
        if not (x == y or (math.isnan(x) and math.isnan(y))):
            return False
    return a.nav_status == b.nav_status


class AISVesselDeduper:
    """Drops AIS_VESSEL re-sends: same MMSI, same content and a validity time within ``tolerance_us`` of
    the last accepted one (``tslc`` is whole seconds, so a 30 s re-send lands up to ~1 s off). A report
    older than the last accepted one by more than the tolerance is ``out_of_order``. Entries not seen
    for ``horizon_us`` are forgotten, so memory stays bounded."""

    def __init__(self, tolerance_us: int = 1_500_000, horizon_us: int = 600 * US) -> None:
        self.tolerance_us = int(tolerance_us)
        self.horizon_us = int(horizon_us)
        self.dropped: Counter = Counter()
        self._last: dict[int, TargetReport] = {}
        self._calls = 0

    def accept(self, report: TargetReport) -> bool:
        """True if the report is new (and is remembered), False if it is a repeat or out of order."""
        return self.check(report) is None

    def check(self, report: TargetReport) -> str | None:
        """None if the report is new (and is remembered), else the reason it is dropped."""
        self._calls += 1
        if self._calls % 256 == 0:
            self.prune(report.t_us)
        last = self._last.get(report.target_id)
        if last is not None:
            dt = report.t_us - last.t_us
            reason = None
            if abs(dt) <= self.tolerance_us and _same(report, last):
                reason = "repeat"
            elif dt < -self.tolerance_us:
                reason = "out_of_order"
            if reason is not None:
                self.dropped[reason] += 1
                return reason
        self._last[report.target_id] = report
        return None

    def prune(self, t_us: int) -> None:
        for k in [k for k, r in self._last.items() if t_us - r.t_us > self.horizon_us]:
            del self._last[k]

    def __len__(self) -> int:
        return len(self._last)


class AISVesselReceiver(_Counted):
    """MAVLink AIS_VESSEL -> de-duplicated ``TargetReport``s; ``handle(msg, t_rx_us) -> TargetReport | None``."""

    _what = "AIS_VESSEL"

    def __init__(self, origin: Origin | None, own_mmsi: int | None = None,
                 deduper: AISVesselDeduper | None = None) -> None:
        super().__init__()
        self.origin = origin
        self.own_mmsi = own_mmsi
        self.deduper = deduper if deduper is not None else AISVesselDeduper()

    @classmethod
    def from_config(cls, cfg: AISConfig, origin: Origin | None = None) -> AISVesselReceiver:
        return cls(origin, cfg.own_mmsi, AISVesselDeduper(round(cfg.vessel_dedup_tolerance_s * US),
                                                          round(cfg.vessel_dedup_horizon_s * US)))

    def handle(self, msg: Any, t_rx_us: int) -> TargetReport | None:
        try:
            if self.origin is None:
                raise AISDecodeError("no_origin")
            report = parse_ais_vessel(msg, t_rx_us, self.origin, self.own_mmsi)
        except AISDecodeError as err:
            self._reject(err, getattr(msg, "MMSI", None) if not isinstance(msg, Mapping) else msg.get("MMSI"))
            return None
        reason = self.deduper.check(report)
        if reason is not None:  # an expected event, not an error: counted, logged at DEBUG only
            self.stats[reason] += 1
            log.debug("AIS_VESSEL %s dropped: %s", report.target_id, reason)
            return None
        self.accepted["position"] += 1
        return report


# --------------------------------------------------------------------------- link


class AISLink:
    """A line source plus a decoder: ``poll(t_rx_us) -> list[TargetReport]``; closes the source on exit."""

    def __init__(self, source: LineSource, decoder: AISDecoder) -> None:
        self.source = source
        self.decoder = decoder

    def poll(self, t_rx_us: int) -> list[TargetReport]:
        return self.decoder.feed_lines(self.source.poll(t_rx_us), t_rx_us)

    @property
    def stats(self) -> Counter:
        return self.decoder.stats

    def close(self) -> None:
        self.source.close()

    def __enter__(self) -> AISLink:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def open_ais_link(cfg: AISConfig, origin: Origin | None = None) -> AISLink:
    """The configured source (UDP or serial) and decoder."""
    if cfg.source == "serial":
        if not cfg.serial_device:
            raise AISLinkError("ais.serial_device: required when ais.source = 'serial'")
        source: LineSource = AISSerialSource(cfg.serial_device, cfg.serial_baud)
    else:
        source = AISUdpSource(cfg.udp_host, cfg.udp_port)
    return AISLink(source, AISDecoder.from_config(cfg, origin))
