"""NMEA 0183 ``!AIVDM`` lines -> ``TargetReport`` (pyais): `AISDecoder`. The link around it is
`companion.links.ais`; conventions shared with AIS_VESSEL are `companion.links.ais_common`.

Messages used: position reports 1/2/3 (Class A), 18/19 (Class B), 27 (long-range, 1/10' and whole knots /
degrees), 21 (aid to navigation: buoys, beacons, virtual marks -> stationary targets with their dimensions);
static data 5, 19, 24 A/B are kept per MMSI and joined to position reports whichever arrives first. Others
(4 base station, 15, 20, ...) are ``unsupported_type``. A course or speed "not available" (COG 360, SOG
102.3, type 27 course 511 / speed 63) or a speed that is a lower bound (102.2 kn) never drops a vessel: see
`ais_common.velocity_of` (counted in ``flagged``).

- ``!AIVDO`` (own ship) and the configured own MMSI are dropped (``own_ship_vdo`` / ``own_mmsi``).
- Per-MMSI rate limit on position reports (``AISConfig.min_report_interval_s``): for a single-sentence
  message the type and MMSI are read from the first 7 payload characters, so a rate-limited report costs a
  few µs instead of a full pyais decode (``rate_limited``; see ``AISDecoder._fast_check`` for the order of
  checks).

Nothing here reads a clock: every call takes ``t_rx_us``. Bad input never raises out of ``AISDecoder.feed``:
it is rejected, counted in ``stats`` by reason and logged (at WARNING at most once a minute per reason).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from functools import reduce
from operator import xor
from typing import Any

from pyais.exceptions import AISBaseException
from pyais.messages import AISSentence, NMEASentenceFactory

from companion.core.types import NAV_STATUS_UNDEFINED, US, TargetReport
from companion.links.ais_common import (
    KNOT,
    LOG_INTERVAL_US,
    AISConfig,
    AISDecodeError,
    Counted,
    InLocalFrame,
    MmsiRateLimiter,
    Origin,
    StaticData,
    dims_ok,
    make_report,
    velocity_of,
)

__all__ = ["AISDecoder"]

# Minimum payload bits per message type (ITU-R M.1371; type 5 is often sent as 420 bits, 24A as 160):
# anything shorter is truncated, and pyais would decode the fields it can reach from partial bits.
_MIN_BITS = {1: 168, 2: 168, 3: 168, 5: 420, 18: 168, 19: 312, 21: 272, 24: 160, 27: 96}
_POSITION_TYPES = frozenset((1, 2, 3, 18, 19, 21, 27))
_STATIC_TYPES = frozenset((5, 19, 24))
_OTHER_NMEA_RE = re.compile(rb"^(\\[^\\]*\\)?[$!][A-Z]{5},")
_SENTENCE_RE = re.compile(rb"^![A-Z]{2}VD[MO],[1-9],[1-9],[0-9]?,[AB12]?,[0-W`-w]*,[0-5]\*[0-9A-Fa-f]{2}$")
# one-sentence VDM with at least 7 payload characters (type + repeat + MMSI = 38 bits): the fast path
_SINGLE_VDM_RE = re.compile(rb"^![A-Z]{2}VDM,1,1,[0-9]?,[AB12]?,([0-W`-w]{7})[0-W`-w]*,[0-5]\*([0-9A-Fa-f]{2})$")


_SIXBIT = bytes(((c - 48 - 8) if c - 48 > 40 else c - 48) & 0x3F for c in range(256))  # armour -> 6 bits


def _sixbit(payload7: bytes | str) -> int:
    """The first 42 bits of an armoured AIS payload (7 characters) as an integer."""
    b = (payload7.encode() if isinstance(payload7, str) else payload7).translate(_SIXBIT)
    return (b[0] << 36) | (b[1] << 30) | (b[2] << 24) | (b[3] << 18) | (b[4] << 12) | (b[5] << 6) | b[6]


@dataclass
class _Pending:
    parts: list[AISSentence]
    t_first_us: int


class AISDecoder(Counted, InLocalFrame):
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
                 fragment_timeout_us: int = 2 * US, max_pending: int = 32, max_vessels: int = 4096,
                 stationary_mps: float = AISConfig().stationary_sog_kn * KNOT,
                 min_report_interval_us: int = 0) -> None:
        super().__init__()
        self.own_mmsi = own_mmsi
        self.origin = origin
        self.fragment_timeout_us = int(fragment_timeout_us)
        self.max_pending = int(max_pending)
        self.max_vessels = int(max_vessels)
        self.stationary_mps = float(stationary_mps)
        self.rate_limit = MmsiRateLimiter(min_report_interval_us)
        self._pending: dict[tuple, _Pending] = {}
        self._expired_at: int | None = None  # fragments are expired once per receive time
        self._static: dict[int, StaticData] = {}

    @classmethod
    def from_config(cls, cfg: AISConfig, origin: Origin | None = None) -> AISDecoder:
        return cls(cfg.own_mmsi, origin, fragment_timeout_us=round(cfg.fragment_timeout_s * US),
                   max_pending=cfg.max_pending_messages, max_vessels=cfg.max_vessels,
                   stationary_mps=cfg.stationary_sog_kn * KNOT,
                   min_report_interval_us=round(cfg.min_report_interval_s * US))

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
        t_rx_us = int(t_rx_us)
        if self._pending and t_rx_us != self._expired_at:
            self._expire(t_rx_us)
        try:
            raw = line if type(line) is bytes and line[:1] == b"!" and line[-1:] > b" " else self._raw(line)
            early = self._fast_check(raw, t_rx_us)
            if early is not None:  # counted without building an exception: the flood path
                n = self.stats[early] = self.stats[early] + 1
                if n == 1 or t_rx_us - self._logged.get(early, (0, 0))[0] >= LOG_INTERVAL_US:
                    self.stats[early] -= 1
                    self._reject(AISDecodeError(early), line, t_rx_us)
                return []
            report = self._feed(raw, t_rx_us)
        except AISDecodeError as err:
            self._reject(err, line, t_rx_us)
            return []
        return [] if report is None else [report]

    # -- internals

    def _expire(self, t_rx_us: int) -> None:
        self._expired_at = t_rx_us
        old = [k for k, p in self._pending.items() if t_rx_us - p.t_first_us > self.fragment_timeout_us]
        for k in old:
            del self._pending[k]
            self._reject(AISDecodeError("fragment_timeout", f"incomplete multi-part message {k}"), "", t_rx_us)

    def _fast_check(self, raw: bytes, t_rx_us: int) -> str | None:
        """Single-sentence VDM: own MMSI, rate limit and checksum before the full decode; the reason to drop
        the line, or None to go on. A position report of an MMSI still within its rate-limit interval is
        dropped before its checksum is computed (an AIS checksum authenticates nothing: anyone can send a
        valid one); the checksum is checked before a report takes the MMSI's slot."""
        m = _SINGLE_VDM_RE.match(raw)
        if m is None:
            return None
        head = _sixbit(m.group(1))
        msg_type, mmsi = head >> 36, (head >> 4) & 0x3FFFFFFF
        position = msg_type in _POSITION_TYPES
        if position:
            if self.own_mmsi is not None and mmsi == self.own_mmsi:
                return "own_mmsi"
            if self.rate_limit.limited(mmsi, t_rx_us):
                return "rate_limited"
        if reduce(xor, raw[1:-3], 0) != int(m.group(2), 16):
            return "bad_checksum"
        if position:
            self.rate_limit.allow(mmsi, t_rx_us)
        return None

    def _feed(self, raw: bytes, t_rx_us: int) -> TargetReport | None:
        sentence = self._parse(raw)
        if sentence.frag_cnt == 1:
            return self._message(sentence, t_rx_us)
        key = (sentence.type, sentence.seq_id, sentence.channel, sentence.frag_cnt)
        pend = self._pending.get(key)
        if sentence.frag_num == 1:
            if pend is not None:
                self._reject(AISDecodeError("fragment_incomplete", f"superseded multi-part message {key}"), "",
                             t_rx_us)
            if pend is None and len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].t_first_us)
                del self._pending[oldest]
                self._reject(AISDecodeError("fragment_overflow", f"too many multi-part messages, dropped {oldest}"),
                             "", t_rx_us)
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
        return self._message(whole, t_rx_us, multipart=True)

    @staticmethod
    def _raw(line: str | bytes) -> bytes:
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
        return raw

    @staticmethod
    def _parse(raw: bytes) -> AISSentence:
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

    def _message(self, sentence: AISSentence, t_rx_us: int, multipart: bool = False) -> TargetReport | None:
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
        if multipart and msg_type in _POSITION_TYPES:  # single sentences were rate-limited in _fast_check
            mmsi = (_sixbit(sentence.payload[:7]) >> 4) & 0x3FFFFFFF
            if not self.rate_limit.allow(mmsi, t_rx_us):
                raise AISDecodeError("rate_limited", str(mmsi))
        try:
            msg = sentence.decode()
        except Exception as exc:  # pyais: UnknownPartNoException, attrs errors on odd payloads
            raise AISDecodeError("decode_error", f"{type(exc).__name__}: {exc}"[:80]) from exc
        mmsi = int(msg.mmsi)
        if not 1 <= mmsi <= 999_999_999:
            raise AISDecodeError("bad_mmsi", str(mmsi))
        if self.own_mmsi is not None and mmsi == self.own_mmsi:
            raise AISDecodeError("own_mmsi", str(mmsi))
        if msg_type in _STATIC_TYPES:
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
            dims = d if dims_ok(*d) else None
        self._static[mmsi] = StaticData(mmsi, name, dims, t_rx_us)
        while len(self._static) > self.max_vessels:  # dicts keep insertion order: oldest update first
            del self._static[next(iter(self._static))]

    def _position(self, msg: Any, msg_type: int, mmsi: int, t_rx_us: int) -> TargetReport:
        if self._frame is None:
            raise AISDecodeError("no_origin", str(mmsi))
        lat, lon = msg.lat, msg.lon
        if lat is None or lon is None or not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise AISDecodeError("no_position", f"{mmsi}: lat {lat}, lon {lon}")
        if msg_type == 21:  # aid to navigation: fixed (or moored floating) mark, its own dimensions
            d = (int(msg.to_bow), int(msg.to_stern), int(msg.to_port), int(msg.to_starboard))
            self.accepted["aton"] += 1
            return make_report(mmsi, t_rx_us, lat, lon, 0.0, math.nan, math.nan, NAV_STATUS_UNDEFINED,
                               d if dims_ok(*d) else None, self._frame, "nmea")
        sog, cog, hdg = msg.speed, msg.course, getattr(msg, "heading", None)
        if msg_type == 27:  # whole knots (63: not available), whole degrees (511: not available)
            sog_ok = sog is not None and 0 <= sog < 63
            cog_ok = cog is not None and 0 <= cog < 360
        else:
            sog_ok = sog is not None and 0 <= sog < 102.2
            cog_ok = cog is not None and 0.0 <= cog < 360.0
            if sog is not None and 102.2 <= sog < 102.3:  # "102.2 kn or more": a lower bound only
                self.flagged["high_sog"] += 1
        sog_mps, cog_rad = velocity_of(sog * KNOT if sog_ok else None, math.radians(cog) if cog_ok else None,
                                       self.stationary_mps, self.flagged)
        heading = math.radians(hdg) if hdg is not None and 0 <= hdg < 360 else math.nan
        nav = int(msg.status) if msg_type in (1, 2, 3, 27) else NAV_STATUS_UNDEFINED
        st = self._static.get(mmsi)
        report = make_report(mmsi, t_rx_us, lat, lon, sog_mps, cog_rad, heading, nav,
                             st.dims if st else None, self._frame, "nmea")
        self.accepted["position"] += 1
        return report


