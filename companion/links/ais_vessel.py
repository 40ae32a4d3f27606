"""MAVLink ``AIS_VESSEL`` (the autopilot's AIS receiver, e.g. ArduPilot's AIS library) -> ``TargetReport``.

Typed records in, typed records out; nothing reads a clock (every call takes ``t_rx_us``). Bad input never
raises out of ``AISVesselReceiver.handle``: it is rejected and counted in ``stats`` by reason (logged at most
once a minute per reason). Conventions: `companion.links.ais_common`.

- Validity comes from the ``flags`` bits, never from sentinel values: no ``VALID_VELOCITY`` -> speed
  unknown, no ``VALID_COG`` (or COG >= 36000 cdeg) -> course unknown, ``HIGH_VELOCITY`` (52.6 m/s or more,
  a lower bound only) -> speed unknown. None of these drops the vessel (see `ais_common.velocity_of`).
- Heading >= 36000 cdeg (ArduPilot sends 511·100) -> NaN. Dimensions only with ``VALID_DIMENSIONS``.
- ArduPilot re-sends an unchanged vessel every 30 s with ``tslc`` (seconds since last contact, whole
  seconds). A report is valid at ``t_rx − tslc`` and ``AISVesselDeduper`` drops re-sends (same MMSI, same
  content, validity time within a tolerance), or the tracker would see a stopped target.
- Per-MMSI rate limit (``AISConfig.min_report_interval_s``) after de-duplication: ``rate_limited``.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

from companion.core.types import NAV_STATUS_UNDEFINED, US, TargetReport
from companion.links.ais_common import (
    KNOT,
    AISConfig,
    AISDecodeError,
    Counted,
    InLocalFrame,
    LocalFrame,
    MmsiRateLimiter,
    Origin,
    dims_ok,
    make_report,
    velocity_of,
)

log = logging.getLogger("companion.links.ais")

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

DEFAULT_STATIONARY_MPS = AISConfig().stationary_sog_kn * KNOT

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


def parse_ais_vessel(msg: Any, t_rx_us: int, origin: Origin | LocalFrame, own_mmsi: int | None = None, *,
                     stationary_mps: float = DEFAULT_STATIONARY_MPS,
                     flagged: Counter | None = None) -> TargetReport:
    """One AIS_VESSEL (pymavlink message or dict of its fields) -> ``TargetReport`` (``source="mavlink"``),
    valid at ``t_rx_us − tslc``; raises ``AISDecodeError`` when it cannot be used. Unknown speed / course are
    counted in ``flagged`` and give a stationary or velocity-unknown report (never a rejection)."""
    f = _vessel_fields(msg)
    mmsi, flags = f["MMSI"], f["flags"]
    if not 1 <= mmsi <= 999_999_999:
        raise AISDecodeError("bad_mmsi", str(mmsi))
    if own_mmsi is not None and mmsi == own_mmsi:
        raise AISDecodeError("own_mmsi", str(mmsi))
    lat, lon = f["lat"] * 1e-7, f["lon"] * 1e-7
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0) or (f["lat"] == 0 and f["lon"] == 0):
        raise AISDecodeError("no_position", f"{mmsi}: lat {lat}, lon {lon}")
    flagged = Counter() if flagged is None else flagged
    sog = f["velocity"] / 100.0 if flags & AIS_FLAGS_VALID_VELOCITY else None
    if sog is not None and flags & AIS_FLAGS_HIGH_VELOCITY:
        flagged["high_velocity"] += 1
        sog = None
    cog = math.radians(f["COG"] / 100.0) if flags & AIS_FLAGS_VALID_COG and 0 <= f["COG"] < 36000 else None
    sog_mps, cog_rad = velocity_of(sog, cog, stationary_mps, flagged)
    heading = math.radians(f["heading"] / 100.0) if 0 <= f["heading"] < 36000 else math.nan
    dims = None
    if flags & AIS_FLAGS_VALID_DIMENSIONS:
        d = (f["dimension_bow"], f["dimension_stern"], f["dimension_port"], f["dimension_starboard"])
        dims = d if dims_ok(*d) else None
    nav = f["navigational_status"] if 0 <= f["navigational_status"] <= 15 else NAV_STATUS_UNDEFINED
    t_valid = int(t_rx_us) - max(f["tslc"], 0) * US
    frame = origin if isinstance(origin, LocalFrame) else LocalFrame(origin)
    return make_report(mmsi, t_valid, lat, lon, sog_mps, cog_rad, heading, nav, dims, frame, "mavlink")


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


class AISVesselReceiver(Counted, InLocalFrame):
    """MAVLink AIS_VESSEL -> de-duplicated, rate-limited ``TargetReport``s;
    ``handle(msg, t_rx_us) -> TargetReport | None``."""

    _what = "AIS_VESSEL"

    def __init__(self, origin: Origin | None, own_mmsi: int | None = None,
                 deduper: AISVesselDeduper | None = None, *, stationary_mps: float = DEFAULT_STATIONARY_MPS,
                 min_report_interval_us: int = 0) -> None:
        super().__init__()
        self.origin = origin
        self.own_mmsi = own_mmsi
        self.deduper = deduper if deduper is not None else AISVesselDeduper()
        self.stationary_mps = float(stationary_mps)
        self.rate_limit = MmsiRateLimiter(min_report_interval_us)

    @classmethod
    def from_config(cls, cfg: AISConfig, origin: Origin | None = None) -> AISVesselReceiver:
        return cls(origin, cfg.own_mmsi, AISVesselDeduper(round(cfg.vessel_dedup_tolerance_s * US),
                                                          round(cfg.vessel_dedup_horizon_s * US)),
                   stationary_mps=cfg.stationary_sog_kn * KNOT,
                   min_report_interval_us=round(cfg.min_report_interval_s * US))

    def handle(self, msg: Any, t_rx_us: int) -> TargetReport | None:
        t_rx_us = int(t_rx_us)
        try:
            if self._frame is None:
                raise AISDecodeError("no_origin")
            report = parse_ais_vessel(msg, t_rx_us, self._frame, self.own_mmsi,
                                      stationary_mps=self.stationary_mps, flagged=self.flagged)
        except AISDecodeError as err:
            self._reject(err, getattr(msg, "MMSI", None) if not isinstance(msg, Mapping) else msg.get("MMSI"),
                         t_rx_us)
            return None
        reason = self.deduper.check(report)
        if reason is not None:  # an expected event, not an error: counted, logged at DEBUG only
            self.stats[reason] += 1
            log.debug("AIS_VESSEL %s dropped: %s", report.target_id, reason)
            return None
        if not self.rate_limit.allow(report.target_id, t_rx_us):
            self._reject(AISDecodeError("rate_limited", str(report.target_id)), "", t_rx_us)
            return None
        self.accepted["position"] += 1
        return report
