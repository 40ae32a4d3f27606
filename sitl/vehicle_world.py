"""The worlds behind `sitl vehicle`: own boat truth, traffic and AIS, stepped by the vehicle (no I/O).

``BoatWorld``: one boat profile at a lat/lon with constant-velocity vessels (``--vessel``), truth as the
autopilot's telemetry. ``ScenarioWorld``: a scenario file (``--scenario``) as `sitl.runner.run_lockstep`
runs it — the scenario's boat, environment (current, wind, waves), traffic including active vessels that
run their own `companion.core.pipeline.Pipeline`, the AIS model (intervals, noise, latency), and the own
ship's telemetry through `sitl.sensors.SensorModel` (rates, noise, latency) instead of ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .vehicle_modes import VehicleTruth

KNOT = 1852.0 / 3600.0

# --------------------------------------------------------------------------- the world


@dataclass
class VesselState:
    """One traffic vessel as AIS would report it (local NED, SI)."""

    mmsi: int
    x: float
    y: float
    vn: float
    ve: float
    heading: float = float("nan")  # rad; NaN = not available
    name: str = ""
    callsign: str = ""
    dims: tuple[float, float, float, float] | None = None  # A, B, C, D (m from antenna)
    nav_status: int = 0  # 0 = under way using engine
    ais_class: str = "A"

    @property
    def sog(self) -> float:
        return math.hypot(self.vn, self.ve)

    @property
    def cog(self) -> float:
        return math.atan2(self.ve, self.vn) if self.sog > 0.05 else float("nan")


@runtime_checkable
class World(Protocol):
    """What `VehicleServer` needs from a simulation: own boat truth and traffic, stepped by dt."""

    origin: tuple[float, float, float]  # lat deg, lon deg, height m of the local NED origin
    wp_speed: float  # m/s: the WP_SPEED the vehicle starts with

    def step(self, cmd_left: float, cmd_right: float, dt: float) -> None: ...

    def truth(self) -> VehicleTruth: ...

    def vessels(self) -> Sequence[VesselState]:
        """True state of every traffic vessel now."""
        ...

    def ais_reports(self) -> Sequence[VesselState]:
        """AIS position reports due since the last call (as the vessels' transponders would send them)."""
        ...

    def route(self) -> Sequence[tuple[float, float]]:
        """Own route (north, east) waypoints preloaded as the mission ([] for none)."""
        ...

    # Optional (``ScenarioWorld``): ``sensed() -> (VehicleTruth | None, new_pos, new_att)`` with
    # ``sensor_every_step``, the telemetry through a sensor model; ``record_header() -> dict`` and
    # ``record_row() -> dict`` for ``--record`` (sitl/truth_log.py).


class BoatWorld:
    """One boat profile at ``origin`` (heading ``psi0``), no disturbances; constant-velocity vessels
    reporting at the class A/B intervals of `ais_interval`."""

    def __init__(self, profile, origin: tuple[float, float, float], psi0: float = 0.0,
                 vessels: Sequence[VesselState] = (), current_ne: tuple[float, float] = (0.0, 0.0)):
        from .plant import SimBoat

        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self.boat = SimBoat(profile, (0.0, 0.0, psi0))
        self.wp_speed = round(0.7 * profile.limits.top_speed_mps, 2)
        self._vessels = [VesselState(**{**v.__dict__}) for v in vessels]
        self.current_ne = current_ne
        self.t = 0.0
        # stagger the first reports deterministically over the first 2 s
        self._ais_next = {v.mmsi: (v.mmsi % 997) / 997.0 * 2.0 for v in self._vessels}

    def step(self, cmd_left: float, cmd_right: float, dt: float) -> None:
        self.boat.step(cmd_left, cmd_right, dt, self.current_ne)
        for v in self._vessels:
            v.x += v.vn * dt
            v.y += v.ve * dt
        self.t += dt

    def truth(self) -> VehicleTruth:
        b = self.boat
        p, v = b.p, b.v_ground
        return VehicleTruth(float(p[0]), float(p[1]), float(v[0]), float(v[1]), b.psi, b.r)

    def vessels(self) -> Sequence[VesselState]:
        return self._vessels

    def ais_reports(self) -> Sequence[VesselState]:
        due = []
        for v in self._vessels:
            if self.t >= self._ais_next[v.mmsi] - 1e-9:
                self._ais_next[v.mmsi] = self.t + ais_interval(v)
                due.append(VesselState(**{**v.__dict__}))
        return due

    def route(self) -> Sequence[tuple[float, float]]:
        return []


class ScenarioWorld:
    """A scenario file's world as `sitl.runner.run_lockstep` builds it, at ``origin``.

    The own boat (``SimBoat`` of the scenario's profile, its start state), the environment, and the traffic
    with active vessels running their own `Pipeline` (``sitl.runner.active_factory``, method
    ``traffic_method``) are stepped in the runner's order (environment, boat, traffic). The own route is
    preloaded as the mission; traffic is reported by the scenario's AIS model (intervals, noise, latency);
    own telemetry comes through the scenario's `SensorModel` (``sensed``).
    """

    def __init__(self, scenario, origin: tuple[float, float, float], seed: int | None = None,
                 traffic_method: str = "tvo"):
        from .plant import SimBoat
        from .runner import active_factory  # the lockstep runner's factory: same brains for active vessels

        self.scenario = scenario
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        self.seed = scenario.seed if seed is None else int(seed)
        profile = scenario.boat_profile()
        self.own_radius = profile.hull.radius_m
        self.sim = scenario.make_world(self.seed, own_radius=self.own_radius,
                                       decide_factory=active_factory(scenario, scenario.own_method_config(),
                                                                      traffic_method))
        x0, y0 = scenario.own.start[:2]
        self.boat = SimBoat(profile, (x0, y0, scenario.own_heading()), (scenario.own.speed_mps, 0.0, 0.0))
        self.wp_speed = round(scenario.u_d(), 2)
        self.t_us = 0
        self._seen = (None, None)  # sample times of the last sensed position / attitude
        s = scenario.sensors
        self.sensor_every_step = s.perfect or not (math.isfinite(s.gnss.rate_hz) and math.isfinite(s.attitude.rate_hz))
        self._observe()

    def _observe(self) -> None:
        b = self.boat
        self.sim.sensors.observe(self.t_us, b.p, b.v_ground, b.psi, b.r)

    def step(self, cmd_left: float, cmd_right: float, dt: float) -> None:
        b, env = self.boat, self.sim.environment
        env.step(dt)
        tau_env = env.tau_env(b.psi, b.nu)
        b.step(cmd_left, cmd_right, dt, env.current_ne(), tau_env)
        self.sim.traffic.step(self.t_us, dt, b.p, b.v_ground, b.psi)
        self.t_us += round(dt * 1e6)
        self._observe()

    def truth(self) -> VehicleTruth:
        b = self.boat
        p, v = b.p, b.v_ground
        return VehicleTruth(float(p[0]), float(p[1]), float(v[0]), float(v[1]), b.psi, b.r)

    def sensed(self) -> tuple[VehicleTruth | None, bool, bool]:
        """What the autopilot's telemetry reports now: the sensor model's latest delivered samples (None
        until both have arrived) and whether the position / attitude sample is new since the last call."""
        own = self.sim.sensors.own_state(self.t_us)
        if own is None:
            return None, False, False
        new_pos, new_att = own.pos_t_us != self._seen[0], own.att_t_us != self._seen[1]
        self._seen = (own.pos_t_us, own.att_t_us)
        return VehicleTruth(own.x, own.y, own.vn, own.ve, own.psi, own.r), new_pos, new_att

    @staticmethod
    def _dims(radius: float) -> tuple[float, float, float, float]:
        # a hull whose half-diagonal is the configuration radius: half-length 0.8 r, half-beam 0.6 r
        return (0.8 * radius, 0.8 * radius, 0.6 * radius, 0.6 * radius)

    def vessels(self) -> Sequence[VesselState]:
        s = self.sim.traffic.states()
        return [VesselState(int(s.ids[i]), float(s.p[i, 0]), float(s.p[i, 1]), float(s.v[i, 0]), float(s.v[i, 1]),
                            float(s.psi[i]), s.names[i] or f"VESSEL{int(s.ids[i]) % 1000}", "",
                            self._dims(float(s.radius[i])), int(s.nav_status[i]))
                for i in range(len(s.ids))]

    def ais_reports(self) -> Sequence[VesselState]:
        out = []
        names = {s.id: s.name for s in self.scenario.traffic}
        for r in self.sim.traffic.reports(self.t_us):
            name = names.get(r.target_id) or f"VESSEL{r.target_id % 1000}"
            out.append(VesselState(r.target_id, r.x, r.y, r.vn, r.ve, r.heading, name, "", self._dims(r.radius),
                                   r.nav_status))
        return out

    def route(self) -> Sequence[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in self.scenario.route_waypoints()]

    # the truth record (sitl/truth_log.py)
    def record_header(self) -> dict:
        from .traffic import ActiveSpec

        sc = self.scenario
        return {"scenario": sc.name, "source": sc.source, "seed": self.seed, "origin": list(self.origin),
                "log_dt_s": sc.log_dt_s, "own": {"id": sc.own.id, "radius": self.own_radius},
                "targets": [{"id": v.id, "name": v.name or f"vessel {v.id}", "radius": v.radius_m,
                             "nav_status": v.nav_status, "active": isinstance(v.behaviour, ActiveSpec)}
                            for v in sc.traffic]}

    def record_row(self) -> dict:
        b = self.boat
        p, v = b.p, b.v_ground
        s = self.sim.traffic.states()
        tgt = [[float(s.p[i, 0]), float(s.p[i, 1]), float(s.v[i, 0]), float(s.v[i, 1]), float(s.psi[i]),
                float(s.psi_d[i]), float(s.u_d[i])] for i in range(len(s.ids))]
        return {"t": self.t_us / 1e6, "own": [float(p[0]), float(p[1]), float(v[0]), float(v[1]), float(b.psi),
                                            float(b.u)], "tgt": tgt}


def parse_vessel(spec: str) -> VesselState:
    """``MMSI:NORTH_M:EAST_M:COURSE_DEG:SPEED_MPS[:NAME]`` -> a constant-velocity vessel."""
    parts = spec.split(":")
    if len(parts) not in (5, 6):
        raise ValueError(f"--vessel {spec!r}: expected MMSI:NORTH:EAST:COURSE_DEG:SPEED[:NAME]")
    mmsi, n, e, c, s = int(parts[0]), float(parts[1]), float(parts[2]), math.radians(float(parts[3])), float(parts[4])
    name = parts[5] if len(parts) == 6 else f"VESSEL{mmsi % 1000}"
    return VesselState(mmsi, n, e, s * math.cos(c), s * math.sin(c), heading=c, name=name,
                       callsign=f"SIM{mmsi % 10000}", dims=(10.0, 5.0, 3.0, 3.0))


def ais_interval(v: VesselState) -> float:
    """Reporting interval, s (ITU-R M.1371): class A 10 s < 14 kn, 6 s < 23 kn, else 2 s; 180 s
    at anchor/moored. Class B "CS": 30 s above 2 kn, else 180 s."""
    kn = v.sog / KNOT
    if v.ais_class.upper() == "B":
        return 30.0 if kn > 2.0 else 180.0
    if v.nav_status in (1, 5) and kn < 3.0:
        return 180.0
    return 10.0 if kn < 14.0 else 6.0 if kn < 23.0 else 2.0

