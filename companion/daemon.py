"""`companion run --config FILE`: the real-time loop between the autopilot, AIS and the core.

The daemon is the one place every input and output passes, so a flight recorder can tap it (``taps``):

    inputs = poll(t)               typed records: OwnState, TargetReports, AutopilotStatus
      -> tracker                   reports in, TargetSet predicted to t
      -> failsafe.update(...)      state + actions (companion/failsafe.py, pure)
      -> pipeline.step / decide    rc_override: the whole core (SPAE, allocation) every control tick;
                                   guided_velocity / attitude_target: guidance + avoidance only (decide)
      -> output adapter            companion/links/mavlink_out.py, at output.rate_hz

Time: one injected clock (``clock_ns``, time.monotonic_ns by default) scaled by ``time_scale`` gives the
daemon's time; everything (ticks, timeouts, receive stamps, rates) runs on it, so a SITL vehicle running
``--speedup K`` is matched with ``--time-scale K``. The loop is fixed-rate at the method's
``control.dt_s`` (100 Hz by default); avoidance runs at ``control.avoidance_rate_hz``. A tick that
starts a whole period late is an overrun (the schedule then restarts from now); a telemetry sample
arriving more than two nominal periods after the previous one is a late input. Both are counted and
shown in the status line and the log.

Neutral per output mode (DESIGN §8): failsafe stop -> rc_override 1500 µs on both paddles,
guided_velocity zero velocity (plus the configured action, HOLD), attitude_target zero thrust and yaw
rate. Orderly exit -> rc_override release (0), guided_velocity zero velocity then HOLD, attitude_target
zero. A failure (exception) exits through the failsafe stop.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import signal
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.config import ConfigError, load_boat, load_method
from companion.core.geometry import geodetic_to_ned, wrap_angle
from companion.core.guidance import Route
from companion.core.pipeline import Pipeline
from companion.core.tracker import Tracker
from companion.core.types import US, Diagnostics, OwnState, TargetReport, TargetSet, ThrusterCommand
from companion.daemon_config import DaemonConfig, load_daemon_config
from companion.failsafe import ENGAGED, FailsafeMachine, Inputs, RiskSummary, State, assess_risk
from companion.links.ais import AISVesselReceiver, open_ais_link
from companion.links.mavlink import ROVER_MODES, MavlinkError, MavlinkLink, mav
from companion.links.mavlink_out import OutputError, Setpoint, make_output

log = logging.getLogger("companion.daemon")

STATE_CODES = {s: i for i, s in enumerate(State)}  # NAMED_VALUE_FLOAT CA_STATE


# --------------------------------------------------------------------------- typed records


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


@dataclass
class LoopStats:
    """Loop counters. Latency = a new GLOBAL_POSITION_INT received -> the tick that used it done (decision
    made, setpoint out when due), on the daemon clock; the last ``LAT_KEEP`` samples are kept for the
    median and the 99th percentile."""

    LAT_KEEP = 100_000

    ticks: int = 0
    overruns: int = 0
    late_inputs: int = 0
    errors: int = 0
    setpoints: int = 0
    neutrals: int = 0
    max_tick_us: int = 0
    lat_n: int = 0
    lat_sum_us: int = 0
    lat_max_us: int = 0
    window_ticks: int = 0
    window_t0_us: int = 0
    rate_hz: float = 0.0
    lat_samples: deque = field(default_factory=lambda: deque(maxlen=LoopStats.LAT_KEEP))
    # position received -> the first setpoint sent after it (includes waiting for the setpoint schedule)
    sp_lat_samples: deque = field(default_factory=lambda: deque(maxlen=LoopStats.LAT_KEEP))

    def latency(self, us: int) -> None:
        self.lat_n += 1
        self.lat_sum_us += us
        self.lat_max_us = max(self.lat_max_us, us)
        self.lat_samples.append(us)

    def setpoint_latency(self, us: int) -> None:
        self.sp_lat_samples.append(us)

    @staticmethod
    def _pct_ms(samples, q: float) -> float:
        if not samples:
            return float("nan")
        return float(np.percentile(np.fromiter(samples, dtype=np.int64), q)) / 1000.0

    @property
    def lat_mean_ms(self) -> float:
        return self.lat_sum_us / self.lat_n / 1000.0 if self.lat_n else float("nan")

    def lat_percentile_ms(self, q: float) -> float:
        return self._pct_ms(self.lat_samples, q)

    def sp_lat_percentile_ms(self, q: float) -> float:
        return self._pct_ms(self.sp_lat_samples, q)

    @property
    def lat_median_ms(self) -> float:
        return self.lat_percentile_ms(50.0)

    @property
    def lat_p99_ms(self) -> float:
        return self.lat_percentile_ms(99.0)


# --------------------------------------------------------------------------- helpers


def scaled_clock(clock_ns: Callable[[], int], scale: float) -> Callable[[], int]:
    """Daemon time in µs from a nanosecond clock: (clock − start) × scale."""
    t0 = clock_ns()
    if scale == 1.0:
        return lambda: (clock_ns() - t0) // 1000
    return lambda: int((clock_ns() - t0) * scale) // 1000


def _dedupe(points: list[tuple[float, float]], tol: float = 0.5) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for p in points:
        if not out or math.hypot(p[0] - out[-1][0], p[1] - out[-1][1]) > tol:
            out.append(p)
    return out


class DecisionLog:
    """A tap writing the avoidance decisions as JSON lines (``companion run --decisions FILE``).

    One line per decision: ``t`` (daemon time, s), ``t_ap`` (the autopilot's time, s: GLOBAL_POSITION_INT
    ``time_boot_ms`` of the position used plus the daemon time since it arrived — with a SITL vehicle that is
    simulation time, which lets `sitl.mavlink_run` line decisions up with the vehicle's truth), ``state``,
    guidance ``psi_d``/``u_d`` (from v_d), ``psi_c``/``u_c``, ``boxed``, ``goal``, and per target ``ids``,
    ``mu``, ``enc``. Flushed about once a second of wall time; a killed daemon leaves whole lines."""

    def __init__(self, path, daemon: Daemon):
        self.f = open(path, "w", buffering=1 << 16)  # noqa: SIM115 - closed by close()
        self.daemon = daemon
        self._flush_wall = time.monotonic()

    def __call__(self, kind: str, t_us: int, rec: Any) -> None:
        if kind != "decision":
            return
        d: Diagnostics = rec
        link = self.daemon.link
        t_ap = None
        got = link.last.get("GLOBAL_POSITION_INT") if link is not None else None
        if got is not None:
            t_ap = got[1].time_boot_ms / 1000.0 + (t_us - got[0]) / US
        vn, ve = d.v_d
        row = {"t": t_us / US, "t_ap": t_ap, "state": str(self.daemon.fsm.state),
               "psi_d": math.atan2(ve, vn), "u_d": math.hypot(vn, ve), "psi_c": d.psi_c, "u_c": d.u_c,
               "boxed": bool(d.boxed_in), "goal": bool(d.goal_reached),
               "ids": [int(i) for i in d.target_ids.tolist()], "mu": [float(m) for m in d.mu_comp.tolist()],
               "enc": list(d.encounter)}
        self.f.write(json.dumps(row) + "\n")
        now = time.monotonic()
        if now - self._flush_wall >= 1.0:
            self._flush_wall = now
            self.f.flush()

    def close(self) -> None:
        self.f.close()


def encounter_text(enc: str, mmsi: int) -> str:
    return {
        "head_on": f"head-on with MMSI {mmsi}: altering to starboard, passing port to port",
        "crossing_give_way": f"give-way to MMSI {mmsi}, passing astern",
        "overtaking": f"overtaking MMSI {mmsi}, keeping clear",
        "rule18_give_way": f"give-way to MMSI {mmsi} (restricted vessel)",
        "crossing_stand_on": f"stand-on for MMSI {mmsi}, keeping course and speed",
        "overtaken": f"overtaken by MMSI {mmsi}, keeping course and speed",
    }.get(enc, f"{enc} with MMSI {mmsi}")


class RateLimiter:
    def __init__(self, min_interval_us: int):
        self.min_interval_us = int(min_interval_us)
        self._last: dict[str, int] = {}

    def ok(self, key: str, t_us: int) -> bool:
        last = self._last.get(key)
        if last is not None and t_us - last < self.min_interval_us:
            return False
        self._last[key] = t_us
        return True


# --------------------------------------------------------------------------- the daemon


class Daemon:
    """Built from a `DaemonConfig`; ``start()`` connects and prepares, ``run()`` loops, ``shutdown()`` exits."""

    def __init__(self, cfg: DaemonConfig, *, clock_ns: Callable[[], int] = time.monotonic_ns,
                 time_scale: float = 1.0, sleep: Callable[[float], None] = time.sleep,
                 out: Callable[[str], None] | None = None):
        if not time_scale > 0:
            raise ValueError("time_scale must be > 0")
        self.cfg = cfg
        self.time_scale = float(time_scale)
        self.now_us = scaled_clock(clock_ns, self.time_scale)
        self.sleep = sleep
        self.out = out or (lambda s: print(s, flush=True))
        self.method = load_method(cfg.method)
        if cfg.route.speed_mps is not None:  # the route's own speed replaces the method's guidance u_d
            g = dataclasses.replace(self.method.guidance, u_d_mps=cfg.route.speed_mps)
            self.method = dataclasses.replace(self.method, guidance=g)
        self.boat = load_boat(cfg.boat)
        self.dt_us = max(1, round(self.method.control.dt_s * US))
        self.avoid_period_us = max(1, round(US / self.method.control.avoidance_rate_hz))
        self.setpoint_period_us = max(1, round(US / cfg.output.rate_hz))
        self.link: MavlinkLink | None = None
        self.ais_link = None
        self.output = None
        self.pipeline: Pipeline | None = None
        self.tracker = Tracker(self.method.tracker, own_id=cfg.ais.own_mmsi)
        self.fsm = FailsafeMachine(cfg.failsafe, cfg.takeover, cfg.operator, cfg.required_mode)
        self.stats = LoopStats()
        self.taps: list[Callable[[str, int, Any], None]] = []  # recorder hook: (kind, t_us, record)
        self.mission_seqs: list[int | None] = []  # per route waypoint: its mission seq (None: start point)
        self.decision_diag: Diagnostics | None = None
        self.last_psi_c: tuple[int, float] | None = None
        self.psi_c_dot = 0.0
        self._next_decide_us = 0
        self._next_setpoint_us = 0
        self._next_status_us = 0
        self._next_nvf_us = 0
        self._last_pos_rx: int | None = None
        self._last_att_rx: int | None = None
        self._lat_seen_us: int | None = None
        self._sp_wait_rx: int | None = None  # receive time of the oldest position no setpoint has followed yet
        self._coasting: set[int] = set()
        self._encounters: dict[int, str] = {}
        self._announce = RateLimiter(round(cfg.announce.min_interval_s * US))
        self._stop = False
        self._run_t0_us = self._run_t1_us = 0
        self._was_commanding = False
        self.exit_reason = ""

    # ------------------------------------------------------------------ records
    def _tap(self, kind: str, t_us: int, rec: Any) -> None:
        for tap in self.taps:
            tap(kind, t_us, rec)

    # ------------------------------------------------------------------ start
    def start(self) -> None:
        cfg = self.cfg
        link = MavlinkLink(cfg.mavlink, clock=self.now_us)
        link.ais = AISVesselReceiver.from_config(cfg.ais, link.origin)
        self.link = link
        link.open()
        self.out(f"companion: connecting {cfg.mavlink.connection} (output {cfg.output.mode}, takeover "
                 f"{cfg.takeover.mode}, time scale {self.time_scale:g})")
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
        own = self._wait_position()
        route = self._route(own)
        self.pipeline = Pipeline(self.method, self.boat, route, cfg.pipeline_mode)
        if cfg.route.from_mission:
            self._sync_leg()
        self.output = make_output(link, cfg.output)
        self.output.start()
        if cfg.ais_sources.nmea:
            self.ais_link = open_ais_link(cfg.ais, link.origin)
            log.info("AIS NMEA on %s", getattr(self.ais_link.source, "port", cfg.ais.serial_device))
        self.out(f"companion: route {len(route)} waypoints, origin {link.origin[0]:.7f}, {link.origin[1]:.7f}; "
                 f"control {1e6 / self.dt_us:.0f} Hz, avoidance {1e6 / self.avoid_period_us:.0f} Hz, "
                 f"setpoints {1e6 / self.setpoint_period_us:.0f} Hz")

    def _wait_position(self) -> OwnState:
        link = self.link
        deadline = time.monotonic() + self.cfg.mavlink.heartbeat_timeout_s
        while True:
            own = link.own_state(self.now_us())
            if own is not None and math.isfinite(own.psi):
                return own
            if time.monotonic() > deadline:
                raise MavlinkError("no position (GLOBAL_POSITION_INT + ATTITUDE) from the autopilot")
            link.poll(0.05)

    def _route(self, own: OwnState) -> Route:
        cfg, link = self.cfg, self.link
        if cfg.route.from_mission:
            items = link.download_mission()
            nav = [it for it in items if it.seq > 0 and it.command == mav.MAV_CMD_NAV_WAYPOINT]
            if not nav:
                raise MavlinkError("route.from_mission: the autopilot's mission has no NAV_WAYPOINT items")
            pts = [tuple(float(v) for v in geodetic_to_ned(it.lat, it.lon, link.origin)) for it in nav]
            seqs: list[int | None] = [it.seq for it in nav]
            log.info("mission: %d items, %d waypoints", len(items), len(nav))
        else:
            pts = [tuple(float(v) for v in geodetic_to_ned(lat, lon, link.origin)) for lat, lon in cfg.route.waypoints]
            seqs = [None] * len(pts)
        if cfg.route.start_at_position:
            pts = [(own.x, own.y), *pts]
            seqs = [None, *seqs]
        keep = _dedupe(pts)
        # keep the seqs of the kept points (dedupe drops later duplicates)
        out_seqs, j = [], 0
        for p, s in zip(pts, seqs, strict=True):
            if j < len(keep) and p == keep[j]:
                out_seqs.append(s)
                j += 1
        self.mission_seqs = out_seqs
        if len(keep) < 2:
            raise ConfigError("route: fewer than 2 distinct points (own position and one waypoint at least)")
        return Route(np.array(keep), loop=cfg.route.loop)

    def _sync_leg(self) -> None:
        """Start guidance on the leg that ends at the autopilot's current mission item."""
        got = self.link.last.get("MISSION_CURRENT")
        if got is None or self.pipeline is None:
            return
        seq = int(got[1].seq)
        if seq in self.mission_seqs:
            leg = max(0, self.mission_seqs.index(seq) - 1)
            if leg < self.pipeline.guidance.route.n_legs:
                self.pipeline.guidance.reset(leg)

    def next_mission_seq(self) -> int | None:
        """The mission item ahead along the route (the end of the guidance's current leg)."""
        if self.pipeline is None:
            return None
        n = len(self.mission_seqs)
        k = self.pipeline.guidance.leg + 1
        for j in range(k, k + n):
            s = self.mission_seqs[j % n] if self.cfg.route.loop else (self.mission_seqs[j] if j < n else None)
            if s is not None:
                return s
        return next((s for s in reversed(self.mission_seqs) if s is not None), None)

    # ------------------------------------------------------------------ inputs
    def poll(self, t_us: int) -> TickInputs:
        link = self.link
        link.poll(0.0)  # everything waiting, without blocking
        own = link.own_state(t_us)
        reports: list[TargetReport] = link.target_reports()
        if not self.cfg.ais_sources.ais_vessel:
            reports = []
        if self.ais_link is not None:
            if self.ais_link.decoder.origin is None and link.origin is not None:
                self.ais_link.decoder.origin = link.origin
            reports += self.ais_link.poll(t_us)
        hb = link.heartbeat
        rc = None
        ch = self.cfg.operator.channel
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
        self._late(own)
        rec = TickInputs(t_us, own, tuple(reports), status)
        self._tap("inputs", t_us, rec)
        return rec

    def _late(self, own: OwnState | None) -> None:
        if own is None:
            return
        c = self.cfg.mavlink
        for attr, last_attr, hz in (("pos_t_us", "_last_pos_rx", c.position_hz), ("att_t_us", "_last_att_rx",
                                                                                   c.attitude_hz)):
            t = getattr(own, attr)
            last = getattr(self, last_attr)
            if t is None or t == last:
                continue
            if last is not None and hz > 0 and t - last > 2.0 * US / hz:
                self.stats.late_inputs += 1
            setattr(self, last_attr, t)

    # ------------------------------------------------------------------ one tick
    def tick(self) -> None:
        t = self.now_us()
        inp = self.poll(t)
        pos_rx = inp.own.pos_t_us if inp.own is not None else None
        new_pos = pos_rx is not None and pos_rx != self._lat_seen_us
        if new_pos and self._sp_wait_rx is None:
            self._sp_wait_rx = pos_rx
        targets = self._track(t, inp.reports)
        own = inp.own if inp.own is not None and self._finite(inp.own) else None
        engaged_before = self.fsm.state in ENGAGED
        # avoidance decision at its own rate (risk for on_risk, v_R for the guided outputs)
        tick = None
        if own is not None and self.pipeline is not None:
            if self.cfg.output.mode == "rc_override" and engaged_before:
                tick = self.pipeline.step(own, targets)
                if tick.diagnostics.avoidance_ran:
                    self._new_decision(t, tick.diagnostics)
            elif t >= self._next_decide_us:
                self._next_decide_us = t + self.avoid_period_us
                d = self.pipeline.decide(own, targets)
                self._new_decision(t, d.diagnostics)
        risk = self._risk()
        st = inp.autopilot
        fs = self.fsm.update(Inputs(t_us=t, heartbeat_t_us=st.heartbeat_t_us, mode=st.mode, armed=st.armed,
                                    position_t_us=st.position_t_us, gps_fix=st.gps_fix, operator_pwm=st.rc_pwm,
                                    risk=risk))
        if fs.transition is not None:
            self._on_transition(fs.transition)
        for a in fs.actions:
            self._action(a.kind, a.arg, t)
        if fs.command and not self._was_commanding and self.cfg.output.mode == "rc_override":
            self.pipeline.controller.reset()
        self._was_commanding = fs.command
        if not fs.command:
            self._sp_wait_rx = None  # setpoint latency only counts while commanding
        if fs.command and own is not None:
            if self.cfg.output.mode == "rc_override" and tick is None:
                tick = self.pipeline.step(own, targets)
            if t >= self._next_setpoint_us:
                self._schedule_setpoint(t)
                self._send(self._setpoint(t, own, tick))
        elif fs.neutral and t >= self._next_setpoint_us:
            self._schedule_setpoint(t)
            self._neutral_failsafe()
        elif not fs.command and not fs.neutral:
            self._next_setpoint_us = t
        if self.output is not None and fs.command:
            self.output.check()  # rc_override: SERVO_OUTPUT_RAW must follow (raises OutputError)
        if new_pos:  # telemetry in -> decision made and (when due) setpoint out, on the daemon clock
            self._lat_seen_us = pos_rx
            self.stats.latency(self.now_us() - pos_rx)
        self._announce_values(t, fs.state)
        self._status(t)

    def _schedule_setpoint(self, t: int) -> None:
        """Next setpoint one period after the last one was due (not after this tick: on a 100 Hz tick grid a
        50 Hz stream would otherwise slip to ~40 Hz); from now when a whole period was missed."""
        nxt = self._next_setpoint_us + self.setpoint_period_us
        self._next_setpoint_us = nxt if nxt > t else t + self.setpoint_period_us

    @staticmethod
    def _finite(own: OwnState) -> bool:
        return all(math.isfinite(v) for v in (own.x, own.y, own.vn, own.ve, own.psi))

    def _track(self, t: int, reports) -> TargetSet:
        for rep in reports:
            self.tracker.report(rep)
        for i in self.tracker.drop_stale(t):
            log.warning("target MMSI %d dropped: no report for %.0f s", i, self.method.tracker.max_age_s)
            self._coasting.discard(i)
            self._encounters.pop(i, None)
        coasting = set(self.tracker.coasting(t))
        for i in sorted(coasting - self._coasting):
            log.warning("target MMSI %d coasting on its Kalman filter: no report for %.0f s", i,
                        self.method.tracker.coast_s)
        for i in sorted(self._coasting - coasting):
            if i in self.tracker.tracks:
                log.info("target MMSI %d reporting again", i)
        self._coasting = coasting
        return self.tracker.predict(t)

    def _new_decision(self, t: int, diag: Diagnostics) -> None:
        self.decision_diag = diag
        if self.last_psi_c is not None and t > self.last_psi_c[0]:
            rate = float(wrap_angle(diag.psi_c - self.last_psi_c[1])) / ((t - self.last_psi_c[0]) / US)
            lim = self.boat.limits.max_yaw_rate_rps
            self.psi_c_dot = min(lim, max(-lim, rate))
        self.last_psi_c = (t, diag.psi_c)
        self._tap("decision", t, diag)
        # encounters opening: announce the decision (the daemon's own, so only when it drives the boat)
        for mmsi, enc in zip(diag.target_ids.tolist(), diag.encounter, strict=False):
            prev = self._encounters.get(mmsi, "none")
            if enc != prev:
                self._encounters[mmsi] = enc
                if enc != "none":
                    log.info("encounter %s with MMSI %d", enc, mmsi)
                    if self.fsm.state in ENGAGED or self.cfg.takeover.mode == "always":
                        self._statustext(encounter_text(enc, mmsi), f"enc:{mmsi}:{enc}", t)

    def _risk(self) -> RiskSummary:
        d = self.decision_diag
        if d is None:
            return RiskSummary()
        return assess_risk(d.target_ids, d.mu_comp, d.tcpa, d.encounter, self.cfg.takeover)

    # ------------------------------------------------------------------ outputs
    def _setpoint(self, t: int, own: OwnState, tick) -> Setpoint:
        d = self.decision_diag
        mode = self.cfg.output.mode
        if mode == "rc_override":
            return Setpoint(t, command=tick.command)
        if mode == "guided_velocity":
            return Setpoint(t, v_r=d.v_r)
        return Setpoint(t, u_c=d.u_c, psi_c=d.psi_c, psi_c_dot=self.psi_c_dot, psi=own.psi)

    def _send(self, sp: Setpoint) -> None:
        self.output.send(sp)
        self.stats.setpoints += 1
        if self._sp_wait_rx is not None:
            self.stats.setpoint_latency(self.now_us() - self._sp_wait_rx)
            self._sp_wait_rx = None
        self._tap("setpoint", sp.t_us, sp)

    def _neutral_failsafe(self) -> None:
        """Failsafe stop: 1500 µs / zero velocity / zero thrust and rate. No HOLD from the output: requesting
        HOLD is the failsafe machine's action (once per failsafe, and not for a lost GPS fix, which resumes)."""
        o = self.output
        if o is None:
            return
        try:
            o.neutral(hold=False)
        except OSError as exc:
            log.debug("neutral: %s", exc)
        self.stats.neutrals += 1
        self._tap("setpoint", self.now_us(), Setpoint(self.now_us(), command=ThrusterCommand.neutral(self.now_us())))

    def _set_mode_nowait(self, name: str) -> None:
        """DO_SET_MODE without waiting for the ack (the loop never blocks); the heartbeat confirms it."""
        link = self.link
        link.mav.command_long_send(link.target_system, link.target_component, mav.MAV_CMD_DO_SET_MODE, 0,
                                   mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ROVER_MODES[name], 0, 0, 0, 0, 0)

    def _action(self, kind: str, arg: str, t: int) -> None:
        link = self.link
        try:
            if kind == "set_mode":
                log.info("requesting mode %s", arg)
                self._set_mode_nowait(arg)
            elif kind == "handback":
                seq = self.next_mission_seq()
                if seq is not None:
                    link.mav.mission_set_current_send(link.target_system, link.target_component, seq)
                log.info("hand back: MISSION_SET_CURRENT %s, mode AUTO", seq)
                self._set_mode_nowait("AUTO")
                self._statustext(f"hand back to AUTO at mission item {seq}", "handback", t, force=True)
            elif kind == "release":
                if self.cfg.output.mode == "rc_override" and self.output is not None:
                    self.output.release()
                    log.info("RC overrides released")
        except OSError as exc:
            log.warning("action %s %s failed: %s", kind, arg, exc)

    # ------------------------------------------------------------------ announce / status
    def _statustext(self, text: str, key: str, t: int, severity: int = 6, force: bool = False) -> None:
        if not self.cfg.announce.statustext or self.link is None:
            return
        if not force and not self._announce.ok(key, t):
            return
        try:
            self.link.send_statustext(text, severity)
        except OSError as exc:
            log.debug("statustext: %s", exc)

    def _on_transition(self, tr) -> None:
        level = logging.WARNING if tr.new in (State.FAILSAFE, State.PILOT, State.DISABLED) else logging.INFO
        log.log(level, "%s", tr)
        sev = 4 if level == logging.WARNING else 6
        self._statustext(f"companion {tr.new}: {tr.reason}", f"state:{tr.new}", tr.t_us, sev,
                         force=tr.new in (State.PILOT, State.DISABLED, State.FAILSAFE, State.TAKING_OVER))

    def _announce_values(self, t: int, state: State) -> None:
        a = self.cfg.announce
        if not a.named_values or a.named_value_hz <= 0 or t < self._next_nvf_us or self.link is None:
            return
        self._next_nvf_us = t + round(US / a.named_value_hz)
        cpa, tcpa, mu = self._nearest()
        vals = {"CA_STATE": float(STATE_CODES[state]), "CA_NTGT": float(len(self.tracker)), "CA_CPA": cpa,
                "CA_TCPA": tcpa, "CA_MU": mu}
        d = self.decision_diag
        if d is not None:
            vals["CA_PSIC"] = math.degrees(d.psi_c)
            vals["CA_UC"] = d.u_c
        try:
            for k, v in vals.items():
                if math.isfinite(v):
                    self.link.send_named_value_float(k, v)
        except OSError:
            pass

    def _nearest(self) -> tuple[float, float, float]:
        d = self.decision_diag
        if d is None or d.target_ids.size == 0:
            return float("nan"), float("nan"), float("nan")
        closing = d.tcpa > 0
        mu = float(np.max(d.mu_comp))
        if not closing.any():
            return float("nan"), float("nan"), mu
        i = int(np.argmin(np.where(closing, d.dcpa, np.inf)))
        return float(d.dcpa[i]), float(d.tcpa[i]), mu

    def status_line(self, t: int) -> str:
        s, link = self.stats, self.link
        cpa, tcpa, mu = self._nearest()
        cpa_s = f"{cpa:.0f}m/{tcpa:.0f}s" if math.isfinite(cpa) else "-"
        return (f"companion t={t / US:.1f}s state={self.fsm.state} mode={link.mode if link else '-'} "
                f"armed={'yes' if link and link.armed else 'no'} tgts={len(self.tracker)} cpa={cpa_s} "
                f"mu={mu:.2f} loop={s.rate_hz:.1f}Hz overruns={s.overruns} late={s.late_inputs} "
                f"lat={s.lat_mean_ms:.1f}/{s.lat_max_us / 1000:.1f}ms sp={s.setpoints} neutral={s.neutrals} "
                f"reason={self.fsm.reason!r}")

    def _status(self, t: int) -> None:
        s = self.stats
        s.ticks += 1
        s.window_ticks += 1
        iv = self.cfg.status.interval_s
        if iv <= 0 or t < self._next_status_us:
            return
        span = t - s.window_t0_us
        if span > 0 and s.window_t0_us:
            s.rate_hz = s.window_ticks * US / span
        s.window_ticks, s.window_t0_us = 0, t
        self._next_status_us = t + round(iv * US)
        line = self.status_line(t)
        self.out(line)
        log.debug("%s", line)

    # ------------------------------------------------------------------ run / stop
    def stop(self, reason: str = "stop requested") -> None:
        self._stop = True
        self.exit_reason = reason

    def run(self, duration_s: float | None = None) -> None:
        """Fixed-rate loop on the daemon clock until ``stop()`` or ``duration_s`` of daemon time."""
        t0 = self._run_t0_us = self._run_t1_us = self.now_us()
        end = None if duration_s is None else t0 + round(duration_s * US)
        next_t = t0
        consecutive_errors = 0
        while not self._stop:
            now = self.now_us()
            if end is not None and now >= end:
                self.exit_reason = self.exit_reason or f"duration {duration_s:g} s reached"
                break
            if now < next_t:
                self.sleep((next_t - now) / US / self.time_scale)
                continue
            if now - next_t >= self.dt_us:  # started a whole period late: overrun, restart the schedule
                self.stats.overruns += 1
                if self.stats.overruns in (1, 10, 100) or self.stats.overruns % 1000 == 0:
                    log.warning("loop overrun #%d: tick %.1f ms late", self.stats.overruns, (now - next_t) / 1000)
                next_t = now
            next_t += self.dt_us
            try:
                self.tick()
                consecutive_errors = 0
            except OutputError:
                raise
            except Exception:
                consecutive_errors += 1
                self.stats.errors += 1
                log.exception("tick failed (%d in a row): failsafe neutral", consecutive_errors)
                self._neutral_failsafe()
                if consecutive_errors >= 100:
                    raise
            self._run_t1_us = self.now_us()
            self.stats.max_tick_us = max(self.stats.max_tick_us, self._run_t1_us - now)

    def shutdown(self, failure: bool = False) -> None:
        """Neutral per mode (DESIGN §8): orderly exit releases / stops; a failure stops (1500 µs / zero / HOLD)."""
        o, link = self.output, self.link
        try:
            if o is not None and link is not None and link.conn is not None:
                engaged = self.fsm.engaged or self.fsm.state in ENGAGED
                mode = self.cfg.output.mode
                if failure:
                    if engaged or mode != "guided_velocity":
                        o.neutral()  # rc 1500 / zero velocity + HOLD / zero thrust and rate
                    log.warning("failure exit: %s neutral sent", mode)
                elif engaged:
                    if mode == "rc_override":
                        o.release()
                    else:
                        o.neutral()  # guided_velocity: zero velocity then HOLD; attitude_target: zero
                    log.info("exit: %s neutral sent", mode)
                if engaged:
                    self._statustext(f"companion stopped: {self.exit_reason or 'exit'}", "exit", self.now_us(),
                                     force=True)
        except Exception as exc:  # noqa: BLE001 - best effort on the way out
            log.warning("neutral on exit failed: %s", exc)
        finally:
            if self.ais_link is not None:
                self.ais_link.close()
            if link is not None:
                link.close()
        s = self.stats
        st = self.stats_dict()
        self.out(f"companion: exit ({self.exit_reason or ('failure' if failure else 'done')}); ticks {s.ticks}, "
                 f"loop {st['loop_hz']:.1f} Hz, overruns {s.overruns}, late inputs {s.late_inputs}, errors "
                 f"{s.errors}, setpoints {s.setpoints}, neutral {s.neutrals}, max tick {s.max_tick_us / 1000:.1f} ms, "
                 f"latency mean {s.lat_mean_ms:.1f} ms median {s.lat_median_ms:.1f} ms p99 {s.lat_p99_ms:.1f} ms "
                 f"max {s.lat_max_us / 1000:.1f} ms ({s.lat_n} samples)")

    def stats_dict(self) -> dict:
        """The loop's numbers (daemon time; latency in ms) for ``--stats FILE`` and tools/measure_daemon.py."""
        s = self.stats
        span = (self._run_t1_us - self._run_t0_us) / US if self._run_t1_us > self._run_t0_us else 0.0
        return {"ticks": s.ticks, "run_s": span, "loop_hz": s.ticks / span if span > 0 else float("nan"),
                "nominal_hz": US / self.dt_us, "overruns": s.overruns, "late_inputs": s.late_inputs,
                "errors": s.errors, "setpoints": s.setpoints, "neutrals": s.neutrals,
                "max_tick_ms": s.max_tick_us / 1000.0, "latency_n": s.lat_n, "latency_mean_ms": s.lat_mean_ms,
                "latency_median_ms": s.lat_median_ms, "latency_p99_ms": s.lat_p99_ms,
                "latency_max_ms": s.lat_max_us / 1000.0, "setpoint_latency_n": len(s.sp_lat_samples),
                "setpoint_latency_median_ms": s.sp_lat_percentile_ms(50.0),
                "setpoint_latency_p99_ms": s.sp_lat_percentile_ms(99.0), "time_scale": self.time_scale}


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="companion run", description="the companion daemon: MAVLink autopilot + AIS "
                                 "-> TVO collision avoidance -> setpoints")
    ap.add_argument("--config", required=True, help="daemon config TOML (see config/rover.toml)")
    ap.add_argument("--time-scale", type=float, default=1.0,
                    help="run the daemon clock K times faster than real time (match `sitl vehicle --speedup K`)")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many seconds of daemon time")
    ap.add_argument("--log-level", default=None, choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                    help="override status.log_level")
    ap.add_argument("--check", action="store_true", help="check the configuration and exit")
    ap.add_argument("--decisions", metavar="FILE", help="write every avoidance decision as a JSON line to FILE")
    ap.add_argument("--stats", metavar="FILE", help="write the loop's numbers (rate, overruns, latency median/p99) "
                    "as JSON to FILE at exit")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = load_daemon_config(args.config)
        load_method(cfg.method)
        load_boat(cfg.boat)
    except ConfigError as exc:
        print(f"companion run: configuration error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        print(f"companion run: {args.config}: ok (output {cfg.output.mode}, takeover {cfg.takeover.mode})")
        return 0
    if args.time_scale <= 0:
        print("companion run: --time-scale must be > 0", file=sys.stderr)
        return 2
    logging.basicConfig(level=getattr(logging, args.log_level or cfg.status.log_level),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    daemon = Daemon(cfg, time_scale=args.time_scale)

    def on_signal(signum, frame):
        daemon.stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    decisions = None
    if args.decisions:
        decisions = DecisionLog(args.decisions, daemon)
        daemon.taps.append(decisions)
    failure = False
    rc = 0
    try:
        daemon.start()
        daemon.run(args.duration)
    except (MavlinkError, OutputError, ConfigError) as exc:
        log.error("%s", exc)
        print(f"companion run: {exc}", file=sys.stderr)
        daemon.exit_reason = str(exc)
        failure, rc = True, 3
    except Exception as exc:
        log.exception("daemon failed")
        daemon.exit_reason = f"{type(exc).__name__}: {exc}"
        failure, rc = True, 1
    finally:
        daemon.shutdown(failure)
        if decisions is not None:
            decisions.close()
        if args.stats:
            with open(args.stats, "w") as f:
                json.dump(daemon.stats_dict(), f, indent=1)
    return rc


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
