"""The daemon's inputs: bringing the autopilot link up, the typed per-tick records and gathering them.

At start (`make_link`, `bring_up`, `wait_position`): the autopilot's heartbeat, the telemetry rates, the mode
and arming the configuration asks for, a first position with a heading. Every control tick the daemon
(`companion.daemon.Daemon.poll`) drains the links without blocking and turns what they hold into one
`TickInputs` (`gather_inputs`): own state (GLOBAL_POSITION_INT + ATTITUDE), the target reports since the last
tick (AIS_VESSEL over MAVLink and/or AIS NMEA), and the autopilot's status. Receive times are on the daemon
clock (µs). Also here: the late-input counter and the tracker stage (reports in, `TargetSet` predicted to t),
with the target coasting / drop log lines.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from companion.core.tracker import Tracker
from companion.core.types import US, OwnState, TargetReport, TargetSet
from companion.links.ais import AISVesselReceiver
from companion.links.mavlink import MavlinkError, MavlinkLink

log = logging.getLogger("companion.daemon")


@dataclass(frozen=True)
class AutopilotStatus:
    """What the autopilot said, as of one tick (receive times on the daemon clock, µs)."""

    heartbeat_t_us: int | None
    mode: str | None
    armed: bool
    position_t_us: int | None
    gps_fix: int | None
    rc_pwm: int | None  # the operator channel
    mission_current: int | None


@dataclass(frozen=True)
class TickInputs:
    t_us: int
    own: OwnState | None
    reports: tuple[TargetReport, ...]
    autopilot: AutopilotStatus


def gather_inputs(link: MavlinkLink, ais_link, cfg, t_us: int) -> TickInputs:
    """Everything waiting on the links at ``t_us`` as one record (``cfg``: the `DaemonConfig`)."""
    link.poll(0.0)  # everything waiting, without blocking
    own = link.own_state(t_us)
    reports: list[TargetReport] = link.target_reports()
    if not cfg.ais_sources.ais_vessel:
        reports = []
    if ais_link is not None:
        if ais_link.decoder.origin is None and link.origin is not None:
            ais_link.decoder.origin = link.origin
        reports += ais_link.poll(t_us)
    hb = link.heartbeat
    rc = None
    ch = cfg.operator.channel
    if ch:
        got = link.last.get("RC_CHANNELS")
        if got is not None:
            rc = int(getattr(got[1], f"chan{ch}_raw"))
    mc = link.last.get("MISSION_CURRENT")
    pos_t = own.pos_t_us if own is not None else None
    status = AutopilotStatus(
        heartbeat_t_us=hb.t_us if hb else None, mode=hb.mode if hb else None, armed=bool(hb and hb.armed),
        position_t_us=pos_t, gps_fix=link.gps.fix_type if link.gps else None, rc_pwm=rc,
        mission_current=int(mc[1].seq) if mc else None)
    return TickInputs(t_us, own, tuple(reports), status)


class LateInputs:
    """A telemetry sample arriving more than two nominal periods after the previous one is a late input."""

    def __init__(self, position_hz: float, attitude_hz: float):
        self.position_hz, self.attitude_hz = position_hz, attitude_hz
        self.last_pos_rx: int | None = None
        self.last_att_rx: int | None = None

    def count(self, own: OwnState | None) -> int:
        """How many of ``own``'s samples (position, attitude) are new and late."""
        if own is None:
            return 0
        late = 0
        for attr, last_attr, hz in (("pos_t_us", "last_pos_rx", self.position_hz),
                                    ("att_t_us", "last_att_rx", self.attitude_hz)):
            t = getattr(own, attr)
            last = getattr(self, last_attr)
            if t is None or t == last:
                continue
            if last is not None and hz > 0 and t - last > 2.0 * US / hz:
                late += 1
            setattr(self, last_attr, t)
        return late


def make_link(cfg, clock: Callable[[], int]) -> MavlinkLink:
    """The MAVLink link of ``cfg`` (`DaemonConfig`) with its AIS_VESSEL receiver, not opened yet."""
    link = MavlinkLink(cfg.mavlink, clock=clock)
    link.ais = AISVesselReceiver.from_config(cfg.ais, link.origin)
    return link


def bring_up(link: MavlinkLink, cfg) -> None:
    """Wait for the autopilot, ask for the telemetry rates, set the mode and arm as ``cfg.start`` says."""
    hb = link.wait_heartbeat()
    log.info("autopilot sysid %d: %s, %s", hb.sysid, hb.mode, "armed" if hb.armed else "disarmed")
    rates = link.request_rates()
    log.info("telemetry rates: %s", ", ".join(f"{k} {'ok' if v else 'stream'}" for k, v in rates.items()))
    want = "AUTO" if cfg.takeover.mode == "on_risk" else cfg.required_mode
    if cfg.start.set_mode and link.mode != want:
        if not link.set_mode(want, timeout_s=cfg.start.mode_timeout_s):
            raise MavlinkError(f"start: autopilot did not switch to {want} (now {link.mode})")
        log.info("start: mode %s", want)
    if cfg.start.arm and not link.armed:
        if not link.arm(True, timeout_s=cfg.start.mode_timeout_s):
            raise MavlinkError("start: autopilot did not arm")
        log.info("start: armed")


def finite(own: OwnState) -> bool:
    return all(math.isfinite(v) for v in (own.x, own.y, own.vn, own.ve, own.psi))


def wait_position(link: MavlinkLink, now_us: Callable[[], int], timeout_s: float) -> OwnState:
    """Start-up: poll until the link has a position with a heading (MavlinkError after ``timeout_s`` wall)."""
    deadline = time.monotonic() + timeout_s
    while True:
        own = link.own_state(now_us())
        if own is not None and math.isfinite(own.psi):
            return own
        if time.monotonic() > deadline:
            raise MavlinkError("no position (GLOBAL_POSITION_INT + ATTITUDE) from the autopilot")
        link.poll(0.05)


_EVENT_MEANING = {
    "implausible_speed": "reported speed above the plausible maximum: position used, velocity not",
    "implausible_jump": "position jump beyond the plausible speed: held until the next report confirms it",
    "jump_confirmed": "the jump was confirmed: track re-initialised there",
    "track_cap_evicted": "dropped at the track cap for a more dangerous target",
}


class TargetTracking:
    """The tracker stage: reports in, `TargetSet` predicted to t; logs targets dropped, coasting on their
    Kalman filter, and reporting again. ``on_drop(mmsi)`` is called for each dropped target."""

    def __init__(self, tracker: Tracker, max_age_s: float, coast_s: float,
                 on_drop: Callable[[int], None] | None = None):
        self.tracker = tracker
        self.max_age_s, self.coast_s = max_age_s, coast_s
        self.on_drop = on_drop
        self.coasting: set[int] = set()
        self._event_logged: dict[tuple[int, str], int] = {}  # (mmsi, what) -> t_us last logged

    def _log_events(self, events) -> None:
        """The tracker's events (implausible targets, track cap), logged at most once per MMSI and kind per minute."""
        for t_us, mmsi, what in events:
            if what == "track_cap_evicted" and self.on_drop is not None:
                self.on_drop(mmsi)
            last = self._event_logged.get((mmsi, what))
            if last is not None and 0 <= t_us - last < 60 * US:
                continue
            if len(self._event_logged) > 4096:
                self._event_logged.clear()
            self._event_logged[(mmsi, what)] = t_us
            log.warning("target MMSI %d: %s (%s; logged at most once a minute)", mmsi, what.replace("_", " "),
                        _EVENT_MEANING.get(what, ""))

    def update(self, t: int, reports, own: OwnState | None = None) -> TargetSet:
        tracker = self.tracker
        if own is not None:  # the track cap keeps the targets most dangerous to own ship
            tracker.set_reference(own.x, own.y, own.vn, own.ve)
        for rep in reports:
            tracker.report(rep)
        self._log_events(tracker.pop_events())
        for i in tracker.drop_stale(t):
            log.warning("target MMSI %d dropped: no report for %.0f s", i, self.max_age_s)
            self.coasting.discard(i)
            if self.on_drop is not None:
                self.on_drop(i)
        coasting = set(tracker.coasting(t))
        for i in sorted(coasting - self.coasting):
            log.warning("target MMSI %d coasting on its Kalman filter: no report for %.0f s", i, self.coast_s)
        for i in sorted(self.coasting - coasting):
            if i in tracker.tracks:
                log.info("target MMSI %d reporting again", i)
        self.coasting = coasting
        return tracker.predict(t)
