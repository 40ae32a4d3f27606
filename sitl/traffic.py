"""Other vessels for the SITL: scripted behaviours, rule breakers, active vessels, AIS-like reports.

Conventions (docs/design.md §3): NED, x north, y east; heading from north clockwise, radians inside (degrees only in
the spec fields ``*_deg``); time in integer µs at the boundaries, seconds inside a step.

Behaviours share one interface: ``step(t_s, dt, world)`` advancing ``p (2,)``, ``v (2,)`` (over ground),
``psi`` (heading), with ``world`` a :class:`World` view (own ship's true state and every vessel's state).
Scripted vessels move exactly along their path (no dynamics); an ``Active`` vessel has a first-order,
rate-limited speed and heading response towards the ``(u_c, psi_c)`` its ``decide`` callable returns. The
runner injects ``decide`` (built on ``companion.core.pipeline``); without one, an active vessel follows its
route and ignores everyone (``route_follow_decide``).

AIS-like reports (``Traffic.reports``) are sampled from the true state at a per-vessel interval (class A
default by speed: 10 s below 14 kn, 6 s below 23 kn, 2 s above; turning rates are not modelled) with
uniform jitter, Gaussian position/velocity/heading noise, and delivered ``latency_s`` after their sample
time. ``TargetReport.t_us`` is the sample time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.config import _p
from companion.core.types import US, TargetReport, TargetSet

from .sensors import wrap_heading

KNOT = 1852.0 / 3600.0  # m/s


def _choice(*choices: str, default: Any = None) -> Any:
    meta = {"choices": choices}
    if default is None:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- specs (scenario file)


@dataclass(frozen=True, kw_only=True)
class ConstantSpec:
    """``kind = "constant"``: straight line at the vessel's ``heading_deg`` and ``speed_mps``."""

    kind: str = _choice("constant", default="constant")


@dataclass(frozen=True, kw_only=True)
class WaypointsSpec:
    """``kind = "waypoints"``: along the polyline start -> waypoints[0] -> ... at constant speed."""

    kind: str = _choice("waypoints", default="waypoints")
    waypoints: tuple[tuple[float, ...], ...]  # [[x north, y east], ...], m
    speed_mps: float = _p("m/s", 0.0, lo_open=True)
    loop: bool = True  # after the last waypoint go back to the first; false: stop at the last


@dataclass(frozen=True, kw_only=True)
class SinusoidalSpec:
    """``kind = "sinusoidal"``: along a waypoint loop at u(t) = mean + amplitude sin(2π t/period + phase)."""

    kind: str = _choice("sinusoidal", default="sinusoidal")
    waypoints: tuple[tuple[float, ...], ...]
    loop: bool = True
    mean_mps: float = _p("m/s", 0.0, lo_open=True)
    amplitude_mps: float = _p("m/s", 0.0)  # must be < mean_mps (speed stays positive)
    period_s: float = _p("s", 0.0, lo_open=True)
    phase_deg: float = _p("deg", -360.0, 360.0, default=0.0)


@dataclass(frozen=True, kw_only=True)
class RuleBreakerSpec:
    """``kind = "rule_breaker"``: a straight course at ``heading_deg``/``speed_mps`` that never gives way.

    ``mode = "never_give_way"`` holds course and speed whatever happens (a give-way vessel that does not act);
    ``mode = "wrong_way"`` turns to port by ``turn_deg`` at ``turn_rate_dps`` (once) when the own ship comes
    within ``trigger_range_m`` (the wrong way in a head-on or crossing), then holds the new course.
    """

    kind: str = _choice("rule_breaker", default="rule_breaker")
    mode: str = _choice("never_give_way", "wrong_way", default="never_give_way")
    trigger_range_m: float = _p("m", 0.0, lo_open=True, default=20.0)
    turn_deg: float = _p("deg", 0.0, 180.0, lo_open=True, default=45.0)
    turn_rate_dps: float = _p("deg/s", 0.0, lo_open=True, default=5.0)


@dataclass(frozen=True, kw_only=True)
class ActiveSpec:
    """``kind = "active"``: runs a controller (the same core pipeline, injected by the runner).

    Kinematic response: u' = clip((u_c - u)/speed_tau_s, ±max surge acc), ψ' = clip(wrap(ψ_c - ψ)/heading_tau_s,
    ±max yaw rate), the limits from the boat profile ``boat``.
    """

    kind: str = _choice("active", default="active")
    route: tuple[tuple[float, ...], ...]  # [[x, y], ...] after the start, m
    loop: bool = False
    boat: str = "paper_usv"  # boat profile (config/boats/<name>.toml): radius default and limits
    method: str | None = None  # method config of its pipeline; None: the scenario's method
    u_d_mps: float = _p("m/s", 0.0, lo_open=True)  # desired speed along the route
    speed_tau_s: float = _p("s", 0.0, lo_open=True, default=1.0)
    heading_tau_s: float = _p("s", 0.0, lo_open=True, default=1.0)


@dataclass(frozen=True, kw_only=True)
class TrackSpec:
    """``kind = "track"``: a recorded track replayed — ``points`` [[x, y], ...] at ``times_s`` (scenario time,
    increasing), linear between them; before the first time at the first point, after the last one on at the
    last segment's velocity (``companion sim --from-log``)."""

    kind: str = _choice("track", default="track")
    times_s: tuple[float, ...]
    points: tuple[tuple[float, ...], ...]


BehaviourSpec = ConstantSpec | WaypointsSpec | SinusoidalSpec | RuleBreakerSpec | ActiveSpec | TrackSpec
BEHAVIOUR_KINDS: dict[str, type] = {
    "constant": ConstantSpec,
    "waypoints": WaypointsSpec,
    "sinusoidal": SinusoidalSpec,
    "rule_breaker": RuleBreakerSpec,
    "active": ActiveSpec,
    "track": TrackSpec,
}


@dataclass(frozen=True, kw_only=True)
class AisSpec:
    """AIS-like report generation for one vessel (scenario ``traffic[i].ais``)."""

    interval_s: float | None = _p("s", 0.0, lo_open=True, default=None)  # None: class A by speed (10/6/2 s)
    jitter_s: float = _p("s", 0.0, default=0.0)  # each interval +U(-jitter, +jitter); first report at U(0, jitter)
    pos_sigma_m: float = _p("m", 0.0, default=0.0)  # per axis
    vel_sigma_mps: float = _p("m/s", 0.0, default=0.0)  # per axis
    heading_sigma_deg: float = _p("deg", 0.0, default=0.0)
    latency_s: float = _p("s", 0.0, default=0.0)  # sample -> delivery
    enabled: bool = True  # false: the vessel sends no reports (invisible to the own ship)


def class_a_interval_s(speed_mps: float) -> float:
    """ITU-R M.1371 class A reporting interval while not turning: 10 s / 6 s / 2 s by speed."""
    kn = speed_mps / KNOT
    if kn <= 14.0:
        return 10.0
    if kn <= 23.0:
        return 6.0
    return 2.0


@dataclass(frozen=True, kw_only=True)
class VesselSpec:
    """One traffic vessel (scenario ``[[traffic]]``)."""

    id: int = _p("-", 1.0)  # MMSI-like id
    name: str = ""
    radius_m: float = _p("m", 0.0, lo_open=True)  # configuration radius r_o (Table 1: 2, 3.5, 4.5, 5.5)
    start: tuple[float, ...]  # [x north, y east], m
    heading_deg: float | None = _p("deg", -360.0, 360.0, default=None)  # required by constant/rule_breaker
    speed_mps: float | None = _p("m/s", 0.0, default=None)  # required by constant/rule_breaker
    behaviour: BehaviourSpec | None = None
    nav_status: int = _p("-", 0.0, 15.0, default=0)  # AIS navigational status (0 under way using engine)
    ais: AisSpec = field(default_factory=AisSpec)


# --------------------------------------------------------------------------- world view


@dataclass
class World:
    """What a behaviour may look at during ``step``: true own-ship state and all vessels."""

    t_us: int
    own_id: int
    own_p: np.ndarray
    own_v: np.ndarray
    own_psi: float
    own_radius: float
    vessels: list[Vessel]

    def others(self, me: Vessel) -> TargetSet:
        """True state of everyone but ``me`` (the own ship included) as a TargetSet."""
        ids = [self.own_id] + [o.spec.id for o in self.vessels if o is not me]
        p = [self.own_p] + [o.p for o in self.vessels if o is not me]
        v = [self.own_v] + [o.v for o in self.vessels if o is not me]
        r = [self.own_radius] + [o.spec.radius_m for o in self.vessels if o is not me]
        st = [0] + [o.spec.nav_status for o in self.vessels if o is not me]
        return TargetSet.of(ids, np.array(p), np.array(v), np.array(r), st)


# --------------------------------------------------------------------------- behaviours


class Vessel:
    """Base: state p (2,), v (2,) over ground, psi; subclasses implement ``step``."""

    active = False

    def __init__(self, spec: VesselSpec):
        self.spec = spec
        self.p = np.array(spec.start[:2], dtype=float)
        self.psi = math.radians(spec.heading_deg or 0.0)
        self.u = float(spec.speed_mps or 0.0)
        self.v = self.u * np.array([math.cos(self.psi), math.sin(self.psi)])
        # the vessel's own guidance (what it would do without avoiding): for stand-on judgement
        self.psi_d = self.psi
        self.u_d = self.u

    def step(self, t_s: float, dt: float, world: World) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _set_velocity(self, u: float, psi: float) -> None:
        self.u, self.psi = u, wrap_heading(psi)
        self.v = u * np.array([math.cos(self.psi), math.sin(self.psi)])


class ConstantVelocity(Vessel):
    """Straight line at constant speed and heading."""

    def step(self, t_s: float, dt: float, world: World) -> None:
        self.p = self.p + self.v * dt


class _PathFollower:
    """Exact motion along a polyline by arc length (lead-in from the start, then the waypoints, looped)."""

    def __init__(self, start: np.ndarray, waypoints: np.ndarray, loop: bool):
        self.loop = loop
        self.wps = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        self.target = 0  # index of the waypoint being approached
        self.done = False
        if np.hypot(*(self.wps[0] - start)) < 1e-9:
            self.target = 1 % len(self.wps)
            if len(self.wps) == 1 or (self.target == 0 and not loop):
                self.done = True

    def advance(self, p: np.ndarray, dist: float) -> tuple[np.ndarray, float | None]:
        """Move ``dist`` metres along the path from ``p``; returns (new p, heading of the current leg)."""
        heading = None
        p = p.copy()
        for _ in range(10_000):  # guards against zero-length loops
            if self.done:
                break
            d = self.wps[self.target] - p
            leg = math.hypot(d[0], d[1])
            if leg > 1e-12:
                heading = math.atan2(d[1], d[0])
            if dist < leg:
                p += d / leg * dist
                break
            p = self.wps[self.target].copy()
            dist -= leg
            nxt = self.target + 1
            if nxt >= len(self.wps):
                if not self.loop:
                    self.done = True
                    break
                nxt = 0
            self.target = nxt
        if not self.done:
            d = self.wps[self.target] - p
            if math.hypot(d[0], d[1]) > 1e-12:
                heading = math.atan2(d[1], d[0])
        return p, heading


class WaypointLoop(Vessel):
    """Constant speed along waypoints (looped or stopping at the last)."""

    def __init__(self, spec: VesselSpec):
        super().__init__(spec)
        b: WaypointsSpec = spec.behaviour  # type: ignore[assignment]
        self.path = _PathFollower(self.p, np.array(b.waypoints, dtype=float), b.loop)
        self._init_heading()
        self.u = self.u_d = self._speed(0.0)
        self._set_velocity(0.0 if self.path.done else self.u, self.psi)
        self.psi_d = self.psi

    def _init_heading(self) -> None:
        if not self.path.done:
            d = self.path.wps[self.path.target] - self.p
            self.psi = math.atan2(d[1], d[0])

    def _speed(self, t_s: float) -> float:
        return self.spec.behaviour.speed_mps  # type: ignore[union-attr]

    def step(self, t_s: float, dt: float, world: World) -> None:
        u = self._speed(t_s + 0.5 * dt)  # midpoint speed: exact mean for the sinusoid
        p_new, heading = self.path.advance(self.p, u * dt)
        self.p = p_new
        if heading is not None:
            self.psi = heading
        self.u_d = self.u = 0.0 if self.path.done else self._speed(t_s + dt)
        self.psi_d = self.psi
        self._set_velocity(self.u, self.psi)


class SinusoidalSpeed(WaypointLoop):
    """Waypoint loop at u(t) = mean + amplitude sin(2π t / period + phase) (Fig 12's star)."""

    def _speed(self, t_s: float) -> float:
        b: SinusoidalSpec = self.spec.behaviour  # type: ignore[assignment]
        return b.mean_mps + b.amplitude_mps * math.sin(2.0 * math.pi * t_s / b.period_s + math.radians(b.phase_deg))


class RuleBreaker(Vessel):
    """Never gives way; ``wrong_way`` turns to port when the own ship comes within the trigger range."""

    def __init__(self, spec: VesselSpec):
        super().__init__(spec)
        self.b: RuleBreakerSpec = spec.behaviour  # type: ignore[assignment]
        self.triggered_at_s: float | None = None
        self._target_psi: float | None = None

    def step(self, t_s: float, dt: float, world: World) -> None:
        b = self.b
        if b.mode == "wrong_way":
            if self.triggered_at_s is None:
                rng = math.hypot(*(world.own_p - self.p))
                if rng <= b.trigger_range_m:
                    self.triggered_at_s = t_s
                    self._target_psi = self.psi - math.radians(b.turn_deg)  # port = anticlockwise
            if self._target_psi is not None:
                err = wrap_heading(self._target_psi - self.psi)
                step = math.radians(b.turn_rate_dps) * dt
                self._set_velocity(self.u, self.psi + max(-step, min(step, err)))
                self.psi_d = self.psi
        self.p = self.p + self.v * dt


Decide = Callable[["Active", int, TargetSet], tuple[float, float]]


def route_follow_decide(vessel: Active, t_us: int, others: TargetSet) -> tuple[float, float]:
    """Fallback controller: steer straight at the next route waypoint at u_d, ignoring everyone."""
    return vessel.u_d_route, vessel.route_heading()


class Active(Vessel):
    """Runs ``decide(vessel, t_us, others) -> (u_c, psi_c)``; kinematic first-order, rate-limited response."""

    active = True

    def __init__(self, spec: VesselSpec, decide: Decide | None = None, boat=None):
        super().__init__(spec)
        self.b: ActiveSpec = spec.behaviour  # type: ignore[assignment]
        if boat is None:
            from companion.config import load_boat

            boat = load_boat(self.b.boat)
        self.boat = boat
        self.decide: Decide = decide or route_follow_decide
        self.route = np.array(self.b.route, dtype=float).reshape(-1, 2)
        self.loop = self.b.loop
        self.u_d_route = self.b.u_d_mps
        self.wp_index = 0
        self.acceptance_m = max(2.0, spec.radius_m)
        self.u_c, self.psi_c = self.u, self.psi
        self.psi_d, self.u_d = self.route_heading(), self.u_d_route

    def route_heading(self) -> float:
        """Bearing to the current route waypoint (advances the index on arrival; holds heading at the end)."""
        for _ in range(2 * len(self.route) + 1):
            if self.wp_index >= len(self.route):
                break
            d = self.route[self.wp_index] - self.p
            if math.hypot(d[0], d[1]) > self.acceptance_m:
                return math.atan2(d[1], d[0])
            self.wp_index += 1
            if self.wp_index >= len(self.route) and self.loop:
                self.wp_index = 0
        return self.psi

    @property
    def done(self) -> bool:
        return not self.loop and self.wp_index >= len(self.route)

    def step(self, t_s: float, dt: float, world: World) -> None:
        self.psi_d = self.route_heading()
        self.u_d = 0.0 if self.done else self.u_d_route
        u_c, psi_c = self.decide(self, world.t_us, world.others(self))
        if self.done:
            u_c = 0.0
        self.u_c, self.psi_c = float(u_c), float(psi_c)
        lim = self.boat.limits
        du = (self.u_c - self.u) / self.b.speed_tau_s
        du = max(-lim.max_surge_acc_mps2, min(lim.max_surge_acc_mps2, du))
        dpsi = wrap_heading(self.psi_c - self.psi) / self.b.heading_tau_s
        dpsi = max(-lim.max_yaw_rate_rps, min(lim.max_yaw_rate_rps, dpsi))
        u = min(max(0.0, self.u + du * dt), lim.top_speed_mps)
        v_old = self.v
        self._set_velocity(u, self.psi + dpsi * dt)
        self.p = self.p + 0.5 * (v_old + self.v) * dt


class RecordedTrack(Vessel):
    """Moves exactly along a recorded track (`TrackSpec`): position interpolated in time."""

    def __init__(self, spec: VesselSpec):
        super().__init__(spec)
        b: TrackSpec = spec.behaviour  # type: ignore[assignment]
        self.times = np.asarray(b.times_s, dtype=float)
        self.points = np.asarray(b.points, dtype=float).reshape(-1, 2)
        self._place(0.0)

    def _place(self, t_s: float) -> None:
        t, pts = self.times, self.points
        if len(t) == 1:
            self.p, v = pts[0].copy(), np.zeros(2)
        else:
            k = int(np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 2))
            v = (pts[k + 1] - pts[k]) / (t[k + 1] - t[k])
            self.p = pts[0].copy() if t_s < t[0] else pts[k] + v * (t_s - t[k])
            if t_s < t[0]:
                v = np.zeros(2)
        u = float(math.hypot(v[0], v[1]))
        if u > 1e-9:
            self.psi = math.atan2(v[1], v[0])
        self.u = self.u_d = u
        self.psi_d = self.psi
        self.v = v

    def step(self, t_s: float, dt: float, world: World) -> None:
        self._place(t_s + dt)


def make_vessel(spec: VesselSpec, decide: Decide | None = None) -> Vessel:
    b = spec.behaviour
    if isinstance(b, TrackSpec):
        return RecordedTrack(spec)
    if b is None or isinstance(b, ConstantSpec):
        return ConstantVelocity(spec)
    if isinstance(b, SinusoidalSpec):
        return SinusoidalSpeed(spec)
    if isinstance(b, WaypointsSpec):
        return WaypointLoop(spec)
    if isinstance(b, RuleBreakerSpec):
        return RuleBreaker(spec)
    if isinstance(b, ActiveSpec):
        return Active(spec, decide)
    raise TypeError(f"unknown behaviour {b!r}")


# --------------------------------------------------------------------------- traffic


@dataclass(frozen=True)
class TrafficState:
    """True state of all vessels (spec order) for metrics and the RunLog."""

    ids: np.ndarray  # (N,) int64
    names: tuple[str, ...]
    p: np.ndarray  # (N, 2)
    v: np.ndarray  # (N, 2) over ground
    psi: np.ndarray  # (N,)
    radius: np.ndarray  # (N,)
    nav_status: np.ndarray  # (N,) int64
    active: np.ndarray  # (N,) bool
    psi_d: np.ndarray  # (N,) own guidance heading of each vessel
    u_d: np.ndarray  # (N,) own guidance speed


class _AisChannel:
    def __init__(self, spec: VesselSpec, rng: np.random.Generator):
        self.cfg = spec.ais
        self.rng = rng
        self.next_us = round(rng.uniform(0.0, self.cfg.jitter_s) * US) if self.cfg.jitter_s > 0 else 0
        self.pending: deque[tuple[int, TargetReport]] = deque()
        self.sent = 0

    def interval_s(self, speed: float) -> float:
        base = self.cfg.interval_s if self.cfg.interval_s is not None else class_a_interval_s(speed)
        if self.cfg.jitter_s > 0:
            return max(0.5 * base, base + self.rng.uniform(-self.cfg.jitter_s, self.cfg.jitter_s))
        return base

    def sample(self, t_us: int, vessel: Vessel) -> None:
        c = self.cfg
        if not c.enabled or t_us < self.next_us:
            return
        speed = float(np.hypot(*vessel.v))
        n = self.rng.standard_normal(5)
        rep = TargetReport(
            target_id=vessel.spec.id,
            t_us=t_us,
            x=float(vessel.p[0] + c.pos_sigma_m * n[0]),
            y=float(vessel.p[1] + c.pos_sigma_m * n[1]),
            vn=float(vessel.v[0] + c.vel_sigma_mps * n[2]),
            ve=float(vessel.v[1] + c.vel_sigma_mps * n[3]),
            radius=float(vessel.spec.radius_m),
            heading=wrap_heading(vessel.psi + math.radians(c.heading_sigma_deg) * n[4]),
            nav_status=int(vessel.spec.nav_status),
            source="sitl",
        )
        self.pending.append((t_us + round(c.latency_s * US), rep))
        self.sent += 1
        self.next_us = t_us + max(1, round(self.interval_s(speed) * US))


class Traffic:
    """All traffic vessels: ``step`` them in lockstep, collect AIS-like ``reports``, read true ``states``.

    ``decide`` is either one callable shared by all active vessels or a factory ``decide_factory(spec) ->
    callable`` (one pipeline per vessel); active vessels without one follow their route blindly.
    """

    def __init__(
        self,
        specs,
        seed: int | np.random.SeedSequence = 0,
        *,
        own_id: int = 0,
        own_radius: float = 2.0,
        decide: Decide | None = None,
        decide_factory: Callable[[VesselSpec], Decide] | None = None,
    ):
        self.specs = tuple(specs)
        ids = [s.id for s in self.specs]
        if len(set(ids)) != len(ids) or own_id in ids:
            raise ValueError(f"vessel ids must be unique and differ from own id {own_id}: {ids}")
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        rngs = [np.random.default_rng(s) for s in ss.spawn(max(1, len(self.specs)))]
        self.own_id, self.own_radius = own_id, own_radius
        self.vessels: list[Vessel] = []
        for s in self.specs:
            d = decide_factory(s) if (decide_factory is not None and isinstance(s.behaviour, ActiveSpec)) else decide
            self.vessels.append(make_vessel(s, d))
        self._ais = [_AisChannel(s, r) for s, r in zip(self.specs, rngs, strict=False)]
        self.t_us = 0
        self._sampled_at: int | None = None

    def __len__(self) -> int:
        return len(self.vessels)

    def _world(self, t_us: int, own_p, own_v, own_psi) -> World:
        own_v = np.asarray(own_v, dtype=float)
        if own_psi is None:
            own_psi = math.atan2(own_v[1], own_v[0]) if np.hypot(*own_v) > 1e-9 else 0.0
        return World(t_us, self.own_id, np.asarray(own_p, dtype=float), own_v, float(own_psi), self.own_radius,
                     self.vessels)

    def _sample(self, t_us: int) -> None:
        if self._sampled_at == t_us:
            return
        self._sampled_at = t_us
        for ch, ves in zip(self._ais, self.vessels, strict=True):
            ch.sample(t_us, ves)

    def step(self, t_us: int, dt: float, own_p, own_v, own_psi: float | None = None) -> None:
        """Sample AIS at ``t_us`` (state before the step), then advance every vessel from ``t_us`` by ``dt``."""
        t_us = int(t_us)
        self._sample(t_us)
        world = self._world(t_us, own_p, own_v, own_psi)
        t_s = t_us / US
        # active vessels decide on the state at t (all of them before anyone moves)
        for ves in self.vessels:
            ves.step(t_s, dt, world)
        self.t_us = t_us + round(dt * US)

    def reports(self, t_us: int) -> list[TargetReport]:
        """Reports delivered by ``t_us`` (sample time + latency <= t_us) and not yet returned, in time order."""
        t_us = int(t_us)
        if t_us == self.t_us:
            self._sample(t_us)  # a report due exactly now, with zero latency, is seen this tick
        out: list[TargetReport] = []
        for ch in self._ais:
            while ch.pending and ch.pending[0][0] <= t_us:
                out.append(ch.pending.popleft()[1])
        out.sort(key=lambda r: (r.t_us, r.target_id))
        return out

    def states(self) -> TrafficState:
        vs = self.vessels
        n = len(vs)
        return TrafficState(
            ids=np.array([v.spec.id for v in vs], dtype=np.int64),
            names=tuple(v.spec.name for v in vs),
            p=np.array([v.p for v in vs], dtype=float).reshape(n, 2),
            v=np.array([v.v for v in vs], dtype=float).reshape(n, 2),
            psi=np.array([v.psi for v in vs], dtype=float),
            radius=np.array([v.spec.radius_m for v in vs], dtype=float),
            nav_status=np.array([v.spec.nav_status for v in vs], dtype=np.int64),
            active=np.array([v.active for v in vs], dtype=bool),
            psi_d=np.array([v.psi_d for v in vs], dtype=float),
            u_d=np.array([v.u_d for v in vs], dtype=float),
        )

    def targets_true(self) -> TargetSet:
        """Ground truth as a TargetSet (for tests of the core without the tracker)."""
        s = self.states()
        return TargetSet.of(s.ids, s.p, s.v, s.radius, s.nav_status)

    def reports_sent(self) -> dict[int, int]:
        return {s.id: ch.sent for s, ch in zip(self.specs, self._ais, strict=True)}
