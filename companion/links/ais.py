"""AIS in over NMEA 0183: the link (a line source plus `AISDecoder`, with bounded work per poll), and the
one import point of the AIS modules (everything is re-exported here).

- `companion.links.ais_nmea`: ``!AIVDM`` lines -> ``TargetReport`` (pyais), types 1-3, 18, 19, 21, 27.
- `companion.links.ais_vessel`: MAVLink ``AIS_VESSEL`` -> ``TargetReport``.
- `companion.links.ais_common`: configuration, local frame, hull geometry, unknown speed / course,
  rejection counting, the per-MMSI rate limit.
- `companion.links.nmea_io`: the UDP and serial line sources.

See docs/ais.md for what reaches the tracker and what it costs.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable

from companion.core.types import TargetReport
from companion.links.ais_common import (
    KNOT,
    LOG_INTERVAL_US,
    AISConfig,
    AISDecodeError,
    LocalFrame,
    Origin,
    StaticData,
    hull_centre_offset,
    hull_radius,
    log,
)
from companion.links.ais_nmea import AISDecoder
from companion.links.ais_vessel import (
    AIS_FLAGS_HIGH_VELOCITY,
    AIS_FLAGS_VALID_COG,
    AIS_FLAGS_VALID_DIMENSIONS,
    AIS_FLAGS_VALID_VELOCITY,
    AISVesselDeduper,
    AISVesselReceiver,
    ais_vessel_to_report,
    parse_ais_vessel,
)
from companion.links.nmea_io import AISLinkError, AISSerialSource, AISUdpSource, LineSource

__all__ = [
    "AIS_FLAGS_HIGH_VELOCITY", "AIS_FLAGS_VALID_COG", "AIS_FLAGS_VALID_DIMENSIONS", "AIS_FLAGS_VALID_VELOCITY",
    "KNOT", "AISConfig", "AISDecodeError", "AISDecoder", "AISLink", "AISLinkError", "AISSerialSource",
    "AISUdpSource", "AISVesselDeduper", "AISVesselReceiver", "LineSource", "LocalFrame", "StaticData",
    "ais_vessel_to_report", "hull_centre_offset", "hull_radius", "open_ais_link", "parse_ais_vessel",
]

# --------------------------------------------------------------------------- link


class AISLink:
    """A line source plus a decoder, with bounded work per poll: ``poll(t_rx_us) -> list[TargetReport]``.

    Per poll (one control tick): the source is read only while fewer than ``max_lines_per_poll`` lines wait
    (the UDP source reads at most 64 datagrams / ``max_bytes_per_poll``; the rest waits in the socket buffer,
    whose overflow the kernel drops and the source counts as ``kernel_dropped``), taking at most
    ``max_lines_per_poll`` lines into a backlog of at most ``max_backlog_lines`` (the lines of those datagrams
    beyond that are dropped by the source without being split, counted ``budget``); then lines are
    decoded from the backlog until ``max_lines_per_poll`` lines are done or ``poll_budget_us`` of wall time
    (``clock_us``, reading included) is used. The rest is carried to the next poll with its receive time. So
    one poll costs at most about the budget whatever arrives. ``rejected`` holds every count by reason:
    ``nmea.*`` (the line and the link) and ``ais.*`` (the decoded message). Closes the source on exit.
    """

    def __init__(self, source: LineSource, decoder: AISDecoder, *, max_lines_per_poll: int = 500,
                 poll_budget_us: int = 2000, max_backlog_lines: int = 5000,
                 clock_us: Callable[[], int] | None = None) -> None:
        self.source = source
        self.decoder = decoder
        self.max_lines_per_poll = int(max_lines_per_poll)
        self.poll_budget_us = int(poll_budget_us)
        self.max_backlog_lines = int(max_backlog_lines)
        self.clock_us = clock_us or (lambda: time.perf_counter_ns() // 1000)
        self._drop_logged = (0, 0)  # (t_rx_us, dropped count) of the last drop log line
        self.polls_over_budget = 0  # polls that stopped decoding at the time budget
        self._backlog: deque[tuple[int, str | bytes]] = deque()

    @classmethod
    def from_config(cls, source: LineSource, cfg: AISConfig, origin: Origin | None = None) -> AISLink:
        return cls(source, AISDecoder.from_config(cfg, origin), max_lines_per_poll=cfg.max_lines_per_poll,
                   poll_budget_us=round(cfg.poll_budget_ms * 1000), max_backlog_lines=cfg.max_backlog_lines)

    @property
    def backlog(self) -> int:
        """Lines received and not decoded yet."""
        return len(self._backlog)

    def poll(self, t_rx_us: int) -> list[TargetReport]:
        t_rx_us = int(t_rx_us)
        clock = self.clock_us
        t_end = clock() + self.poll_budget_us
        backlog = self._backlog
        if len(backlog) < self.max_lines_per_poll:
            room = min(self.max_lines_per_poll, self.max_backlog_lines - len(backlog))
            lines = self.source.poll(t_rx_us, room)
            if lines:
                backlog.extend((t_rx_us, line) for line in lines)
            self._log_drops(t_rx_us)
        out: list[TargetReport] = []
        if not backlog:
            return out
        feed = self.decoder.feed
        for k in range(min(self.max_lines_per_poll, len(backlog))):
            if k % 4 == 3 and clock() > t_end:
                self.polls_over_budget += 1
                break
            t_line, line = backlog.popleft()
            out.extend(feed(line, t_line))
        return out

    @property
    def dropped(self) -> Counter:
        """Lines dropped for the backlog bound ('budget') and datagrams the kernel dropped ('kernel_dropped')."""
        st = getattr(self.source, "stats", {})
        return Counter({k: st[k] for k in ("budget", "kernel_dropped") if st.get(k)})

    def _log_drops(self, t_rx_us: int) -> None:
        """A WARNING at most once a minute while lines are being dropped."""
        st = getattr(self.source, "stats", None)
        n = st.get("budget", 0) + st.get("kernel_dropped", 0) if st else 0
        t_last, n_last = self._drop_logged
        if n > n_last and (n_last == 0 or t_rx_us - t_last >= LOG_INTERVAL_US or t_rx_us < t_last):
            self._drop_logged = (t_rx_us, n)
            log.warning("AIS NMEA input over its budget: %d lines/datagrams dropped (%s), %d since the last such "
                        "line; logged at most once a minute", n, dict(self.dropped), n - n_last)

    @property
    def stats(self) -> Counter:
        return self.decoder.stats

    @property
    def rejected(self) -> Counter:
        """All counts by reason: ``nmea.<reason>`` for lines (framing, checksum, fragments, budget, source
        errors) and ``ais.<reason>`` for decoded messages (no position, own MMSI, rate limited, ...)."""
        out: Counter = Counter()
        for reason, n in self.decoder.stats.items():
            out[("nmea." if reason in _LINE_REASONS else "ais.") + reason] += n
        for reason, n in getattr(self.source, "stats", {}).items():
            if reason not in ("datagrams", "lines", "bytes", "byte_cap"):
                out["nmea." + reason] += n
        return out

    def close(self) -> None:
        self.source.close()

    def __enter__(self) -> AISLink:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


_LINE_REASONS = frozenset(("empty", "garbage", "not_ais", "bad_checksum", "truncated", "orphan_fragment",
                           "fragment_timeout", "fragment_incomplete", "fragment_overflow", "budget"))


def open_ais_link(cfg: AISConfig, origin: Origin | None = None) -> AISLink:
    """The configured source (UDP or serial) and decoder."""
    if cfg.source == "serial":
        if not cfg.serial_device:
            raise AISLinkError("ais.serial_device: required when ais.source = 'serial'")
        source: LineSource = AISSerialSource(cfg.serial_device, cfg.serial_baud)
    else:
        source = AISUdpSource(cfg.udp_host, cfg.udp_port, max_bytes=cfg.max_bytes_per_poll)
    return AISLink.from_config(source, cfg, origin)
