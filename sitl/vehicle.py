"""`sitl vehicle`: a simulated boat (and its traffic) behind a MAVLink endpoint that looks like ArduPilot Rover.

The vehicle IS the outside world, so it may read the monotonic clock: it steps the world at a fixed
``dt`` of simulation time and paces the steps to wall time divided by ``speedup``. Everything it
reports (rates, timeouts, time_boot_ms) runs on simulation time, as ArduPilot SITL does with a speedup.

MAVLink: one or more pymavlink endpoints (``udpout:`` like MAVProxy's outputs, ``udpin:``, ``tcpin:``
like ArduPilot SITL's 5760, or serial). Telemetry goes to every endpoint; replies (PARAM_VALUE,
COMMAND_ACK, mission protocol) to the endpoint the request came from. The autopilot rules (modes,
overrides, GUIDED, AUTO) live in ``sitl/vehicle_modes.py``.

AIS: each traffic vessel is reported as MAVLink AIS_VESSEL on every endpoint and as ``!AIVDM`` over
UDP (``ais_udp``) at class A / class B reporting intervals, built by ``sitl/ais_encode.py``.

The world is anything that implements `World`: ``BoatWorld`` (one boat profile at a lat/lon, optional
constant-velocity vessels) is built in; scenario files give a ``ScenarioWorld`` (``sitl/scenario.py``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.core.geometry import geodetic_to_ned, ned_to_geodetic  # noqa: E402

from . import vehicle_modes as vm  # noqa: E402
from .vehicle_modes import MissionItem, RoverAutopilot, VehicleTruth  # noqa: E402

mav = mavutil.mavlink
KNOT = 1852.0 / 3600.0

# Messages the vehicle streams, with ArduPilot's stream group (REQUEST_DATA_STREAM).
STREAMED = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: mav.MAV_DATA_STREAM_RC_CHANNELS,
    mav.MAVLINK_MSG_ID_RC_CHANNELS: mav.MAV_DATA_STREAM_RC_CHANNELS,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: mav.MAV_DATA_STREAM_POSITION,
    mav.MAVLINK_MSG_ID_ATTITUDE: mav.MAV_DATA_STREAM_EXTRA1,
}
DEFAULT_INTERVAL_S = 1.0  # "about 1 Hz until rates are requested"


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
    """A scenario file's own boat (SimBoat with its environment) and traffic (sitl/traffic.py), at ``origin``.

    The own ship's route is preloaded as the mission; traffic is reported by the scenario's AIS model
    (intervals, noise, latency). Active traffic vessels follow their routes (no pipeline here).
    """

    def __init__(self, scenario, origin: tuple[float, float, float], seed: int | None = None):
        from .plant import SimBoat

        self.scenario = scenario
        self.origin = (float(origin[0]), float(origin[1]), float(origin[2]))
        profile = scenario.boat_profile()
        self.sim = scenario.make_world(seed)
        x0, y0 = scenario.own.start[:2]
        psi0 = scenario.own_heading()
        u0 = scenario.own.speed_mps
        self.boat = SimBoat(profile, (x0, y0, psi0), (u0, 0.0, 0.0))
        self.wp_speed = round(scenario.u_d(), 2)
        self.t_us = 0
        self._names = {s.id: s.name for s in scenario.traffic}

    def step(self, cmd_left: float, cmd_right: float, dt: float) -> None:
        b, env = self.boat, self.sim.environment
        self.sim.traffic.step(self.t_us, dt, b.p, b.v_ground, b.psi)
        env.step(dt)
        b.step(cmd_left, cmd_right, dt, env.current_ne(), env.tau_env(b.psi, b.nu))
        self.t_us += round(dt * 1e6)

    def truth(self) -> VehicleTruth:
        b = self.boat
        p, v = b.p, b.v_ground
        return VehicleTruth(float(p[0]), float(p[1]), float(v[0]), float(v[1]), b.psi, b.r)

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
        for r in self.sim.traffic.reports(self.t_us):
            name = self._names.get(r.target_id) or f"VESSEL{r.target_id % 1000}"
            out.append(VesselState(r.target_id, r.x, r.y, r.vn, r.ve, r.heading, name, "", self._dims(r.radius),
                                   r.nav_status))
        return out

    def route(self) -> Sequence[tuple[float, float]]:
        return [(float(a), float(b)) for a, b in self.scenario.route_waypoints()]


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


# --------------------------------------------------------------------------- the server


@dataclass
class _Endpoint:
    url: str
    conn: object
    last_rx: float = -math.inf


@dataclass
class _Upload:
    ep: _Endpoint
    sysid: int
    compid: int
    count: int
    items: list = field(default_factory=list)
    last_wall: float = 0.0
    retries: int = 0


def client_hint(url: str) -> str:
    """How a client connects to an endpoint the vehicle opened."""
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "udpout":
        return (f"{url}: pymavlink/companion 'udpin:{host}:{port}', MAVProxy '--master=udpin:{host}:{port}', "
                f"MAVSDK 'udpin://0.0.0.0:{port}'")
    if kind in ("udpin", "udp"):
        return f"{url}: pymavlink 'udpout:{host}:{port}', MAVSDK 'udpout://{host}:{port}'"
    if kind == "tcpin":
        return f"{url}: pymavlink 'tcp:{host}:{port}', MAVSDK 'tcpout://{host}:{port}'"
    return f"{url}: connect the other end of this link"


class VehicleServer:
    """ArduPilot-Rover-like MAVLink autopilot around a `World`.

    ``run(duration)`` paces the steps to the wall clock (``speedup``× faster); ``step()`` advances
    exactly one ``dt`` and handles whatever arrived, for callers that pace it themselves.
    """

    sysid = 1
    compid = 1

    def __init__(self, world: World, endpoints: Sequence[str], *, speedup: float = 1.0, dt: float = 0.02,
                 legacy: bool = False, ais_udp: Sequence[tuple[str, int]] = (), print_state_s: float = 0.0,
                 out: Callable[[str], None] | None = None):
        if speedup <= 0 or dt <= 0:
            raise ValueError("speedup and dt must be > 0")
        self.world = world
        self.urls = list(endpoints)
        self.speedup, self.dt, self.legacy = float(speedup), float(dt), bool(legacy)
        self.ap = RoverAutopilot(params=vm.default_params(world.wp_speed, legacy=legacy))
        self.t = 0.0  # simulation time, s
        self.endpoints: list[_Endpoint] = []
        self.intervals: dict[int, float] = {}  # msg id -> s (<= 0: off)
        self._next_send: dict[int, float] = {}
        self._next_hb = 0.0
        self._upload: _Upload | None = None
        self._ais_static_next: dict[int, float] = {}
        self.ais_udp = list(ais_udp)
        self._ais_sock: socket.socket | None = None
        self.print_state_s = float(print_state_s)
        self._next_print = 0.0
        self._out = out or (lambda s: print(s, flush=True))
        self._stop = False
        self.lagging = 0  # times the loop fell > 0.5 s behind the wall clock
        self.boot_wall = time.monotonic()
        self.counts: dict[str, int] = {}
        for mid in STREAMED:
            self.intervals[mid] = DEFAULT_INTERVAL_S
        route = list(world.route())
        if route:
            self.ap.set_mission([self._home()] + [self._waypoint(i + 1, n, e) for i, (n, e) in enumerate(route)])

    def _home(self) -> MissionItem:
        lat, lon, _h = self.world.origin
        return MissionItem(0, mav.MAV_FRAME_GLOBAL, vm.MAV_CMD_NAV_WAYPOINT, int(round(lat * 1e7)),
                           int(round(lon * 1e7)), 0.0)

    def _waypoint(self, seq: int, n: float, e: float) -> MissionItem:
        lat, lon = ned_to_geodetic(n, e, self.world.origin)
        return MissionItem(seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, vm.MAV_CMD_NAV_WAYPOINT,
                           int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), 0.0, ned=(n, e))

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        for url in self.urls:
            conn = mavutil.mavlink_connection(url, source_system=self.sysid, source_component=self.compid,
                                              autoreconnect=True)
            self.endpoints.append(_Endpoint(url, conn))
        if self.ais_udp:
            self._ais_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def close(self) -> None:
        for ep in self.endpoints:
            try:
                ep.conn.close()
            except OSError:
                pass
        self.endpoints.clear()
        if self._ais_sock is not None:
            self._ais_sock.close()
            self._ais_sock = None

    def stop(self) -> None:
        self._stop = True

    def banner(self) -> list[str]:
        lat, lon, _h = self.world.origin
        lines = [f"sitl vehicle: ArduPilot-Rover-like boat at {lat:.7f}, {lon:.7f}; sysid {self.sysid}, "
                 f"speedup {self.speedup:g}, dt {self.dt:g} s{' (legacy firmware)' if self.legacy else ''}"]
        lines += ["  MAVLink " + client_hint(u) for u in self.urls]
        lines += [f"  AIS NMEA !AIVDM over UDP to {h}:{p}" for h, p in self.ais_udp]
        return lines

    def run(self, duration: float | None = None) -> None:
        """Run until ``duration`` simulated seconds (None: until stop() / SIGTERM / SIGINT)."""
        wall0 = time.monotonic()
        n0 = 0
        n = 0
        while not self._stop and (duration is None or self.t < duration - 1e-9):
            due = wall0 + (n - n0 + 1) * self.dt / self.speedup
            now = time.monotonic()
            if now < due:
                self.poll()
                time.sleep(min(due - now, 0.002))
                continue
            if now - due > 0.5:  # fell behind (machine busy or speedup too high): drop the lost wall time
                if not self.lagging:
                    print(f"sitl vehicle: cannot keep up with speedup {self.speedup:g} at t = {self.t:.1f} s; "
                          "running slower", file=sys.stderr, flush=True)
                self.lagging += 1
                wall0, n0 = now, n
            self.step()
            n += 1

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        self.poll()
        self._service_upload()
        s = self.world.truth()
        left, right = self.ap.step(self.t, s)
        self.world.step(left, right, self.dt)
        self.t += self.dt
        self._telemetry()
        self._ais()
        if self.print_state_s > 0 and self.t >= self._next_print - 1e-9:
            self._next_print = self.t + self.print_state_s
            self._out(json.dumps(self.state()))

    def state(self) -> dict:
        s = self.world.truth()
        lat, lon = ned_to_geodetic(s.x, s.y, self.world.origin)
        return {"t": round(self.t, 4), "lat": float(lat), "lon": float(lon), "x": s.x, "y": s.y,
                "vn": s.vn, "ve": s.ve, "psi_deg": math.degrees(s.psi), "r": s.r,
                "mode": vm.MODE_NAMES.get(self.ap.mode, str(self.ap.mode)), "armed": self.ap.armed,
                "cmd": list(self.ap.cmd), "servo": list(self.ap.servo_pwm())}

    def poll(self) -> int:
        n = 0
        for ep in self.endpoints:
            for _ in range(200):
                try:
                    msg = ep.conn.recv_match(blocking=False)
                except (OSError, ConnectionError):
                    break
                if msg is None:
                    break
                n += 1
                ep.last_rx = time.monotonic()
                self._handle(ep, msg)
        return n

    # ------------------------------------------------------------------ sending
    def _broadcast(self, name: str, *args, **kw) -> None:
        for ep in self.endpoints:
            self._send(ep, name, *args, **kw)

    def _send(self, ep: _Endpoint, name: str, *args, **kw) -> None:
        try:
            getattr(ep.conn.mav, name + "_send")(*args, **kw)
        except (OSError, ConnectionError):
            pass

    @property
    def boot_ms(self) -> int:
        return int(self.t * 1000) & 0xFFFFFFFF

    def _telemetry(self) -> None:
        if self.t >= self._next_hb - 1e-9:
            self._next_hb = self.t + 1.0
            self._broadcast_message(mav.MAVLINK_MSG_ID_HEARTBEAT)
        for mid, interval in self.intervals.items():
            if interval <= 0:
                continue
            if self.t >= self._next_send.get(mid, 0.0) - 1e-9:
                nxt = self._next_send.get(mid, 0.0) + interval
                self._next_send[mid] = nxt if nxt > self.t else self.t + interval
                self._broadcast_message(mid)
        for sev, text in self.ap.texts:
            self._broadcast("statustext", sev, text.encode()[:50])
        self.ap.texts.clear()
        for seq in self.ap.reached:
            self._broadcast("mission_item_reached", seq)
            self._broadcast_message(mav.MAVLINK_MSG_ID_MISSION_CURRENT)
        self.ap.reached.clear()

    def _broadcast_message(self, mid: int) -> None:
        for ep in self.endpoints:
            self._send_message(ep, mid)

    def _send_message(self, ep: _Endpoint, mid: int) -> bool:
        ap, s = self.ap, self.world.truth()
        lat, lon = ned_to_geodetic(s.x, s.y, self.world.origin)
        alt_mm = int(round(self.world.origin[2] * 1000))
        lat_i, lon_i = int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))
        hdg_cd = int(round(math.degrees(s.psi) * 100)) % 36000
        sog = math.hypot(s.vn, s.ve)
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if ap.armed:
                base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
            if ap.mode == vm.MANUAL:
                base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            elif ap.mode in (vm.GUIDED, vm.AUTO):
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
                if ap.mode == vm.AUTO:
                    base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
            status = mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY
            self._send(ep, "heartbeat", mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, ap.mode,
                       status)
        elif mid == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self._send(ep, "global_position_int", self.boot_ms, lat_i, lon_i, alt_mm, 0,
                       int(round(s.vn * 100)), int(round(s.ve * 100)), 0, hdg_cd)
        elif mid == mav.MAVLINK_MSG_ID_ATTITUDE:
            self._send(ep, "attitude", self.boot_ms, 0.0, 0.0, s.psi, 0.0, 0.0, s.r)
        elif mid == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            cog = int(round(math.degrees(math.atan2(s.ve, s.vn)) * 100)) % 36000 if sog > 0.05 else 65535
            self._send(ep, "gps_raw_int", int(self.t * 1e6), mav.GPS_FIX_TYPE_3D_FIX, lat_i, lon_i, alt_mm,
                       80, 120, int(round(sog * 100)), cog, 12)
        elif mid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_GPS
                       | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS)
            self._send(ep, "sys_status", sensors, sensors, sensors, 100, 12600, -1, -1, 0, 0, 0, 0, 0, 0)
        elif mid == mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            left, right = ap.servo_pwm()
            self._send(ep, "servo_output_raw", int(self.t * 1e6) & 0xFFFFFFFF, 0, left, 0, right, 0, 0, 0, 0, 0)
        elif mid == mav.MAVLINK_MSG_ID_RC_CHANNELS:
            ch = [ap.rc_in(i, self.t) for i in range(1, 17)] + [0, 0]
            self._send(ep, "rc_channels", self.boot_ms, 16, *ch, 255)
        elif mid == mav.MAVLINK_MSG_ID_MISSION_CURRENT:
            total = max(len(ap.mission) - 1, 0)
            state = (mav.MISSION_STATE_NO_MISSION if total == 0 else mav.MISSION_STATE_COMPLETE if ap.mission_done
                     else mav.MISSION_STATE_ACTIVE if ap.mode == vm.AUTO else mav.MISSION_STATE_NOT_STARTED)
            self._send(ep, "mission_current", ap.mission_current, total, state, 1 if ap.mode == vm.AUTO else 2)
        elif mid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT)
            version = (4 << 24) | ((6 if self.legacy else 7) << 16) | (0 << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL
            self._send(ep, "autopilot_version", caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5A11)
        elif mid == mav.MAVLINK_MSG_ID_HOME_POSITION:
            self._send(ep, "home_position", int(round(self.world.origin[0] * 1e7)),
                       int(round(self.world.origin[1] * 1e7)), alt_mm, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        else:
            return False
        return True

    # ------------------------------------------------------------------ AIS
    def _ais(self) -> None:
        for v in self.world.ais_reports():
            self._send_ais(v)

    def _send_ais(self, v: VesselState) -> None:
        from . import ais_encode

        lat, lon = ned_to_geodetic(v.x, v.y, self.world.origin)
        lat, lon = float(lat), float(lon)
        fields = ais_encode.ais_vessel_fields(v.mmsi, lat, lon, v.sog, v.cog, v.heading, v.nav_status,
                                              dims=v.dims, name=v.name, callsign=v.callsign)
        msg = mav.MAVLink_ais_vessel_message(**fields)
        for ep in self.endpoints:
            try:
                ep.conn.mav.send(msg)
            except (OSError, ConnectionError):
                pass
        if self._ais_sock is None:
            return
        class_b = v.ais_class.upper() == "B"
        sentences = ais_encode.position_report_sentences(v.mmsi, lat, lon, v.sog, v.cog, v.heading,
                                                         v.nav_status, 18 if class_b else 1)
        if self.t >= self._ais_static_next.get(v.mmsi, 0.0):
            self._ais_static_next[v.mmsi] = self.t + 360.0
            a, b, c, d = v.dims or (0.0, 0.0, 0.0, 0.0)
            sentences += ais_encode.static_report_sentences(v.mmsi, v.name, a, b, c, d, 24 if class_b else 5,
                                                            callsign=v.callsign)
        data = "".join(s + "\r\n" for s in sentences).encode("ascii")
        for addr in self.ais_udp:
            try:
                self._ais_sock.sendto(data, addr)
            except OSError:
                pass

    # ------------------------------------------------------------------ receiving
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        return ts in (0, self.sysid)

    def _handle(self, ep: _Endpoint, msg) -> None:
        t = msg.get_type()
        self.counts[t] = self.counts.get(t, 0) + 1
        h = getattr(self, "_on_" + t.lower(), None)
        if h is not None and (t == "HEARTBEAT" or self._for_us(msg)):
            h(ep, msg)

    def _ack(self, ep: _Endpoint, msg, command: int, result: int) -> None:
        self._send(ep, "command_ack", command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_command_long(self, ep: _Endpoint, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._ack(ep, msg, msg.command, self._command(ep, msg.command, p))

    def _on_command_int(self, ep: _Endpoint, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._ack(ep, msg, msg.command, self._command(ep, msg.command, p))

    def _command(self, ep: _Endpoint, cmd: int, p: tuple) -> int:
        A, F, U = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_FAILED, mav.MAV_RESULT_UNSUPPORTED
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self.ap.arm(p[0] >= 0.5)
            self._broadcast_message(mav.MAVLINK_MSG_ID_HEARTBEAT)
            return A
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return U
            ok = self.ap.set_mode(int(p[1]), self.t)
            self._broadcast_message(mav.MAVLINK_MSG_ID_HEARTBEAT)
            return A if ok else F
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            if self.legacy:
                return U
            mid, us = int(p[0]), p[1]
            if mid not in STREAMED:
                return F
            self.intervals[mid] = DEFAULT_INTERVAL_S if us == 0 else -1.0 if us < 0 else us / 1e6
            self._next_send[mid] = self.t
            return A
        if cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            iv = self.intervals.get(mid, 0.0)
            self._send(ep, "message_interval", mid, -1 if iv <= 0 else int(iv * 1e6))
            return A
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return A if self._send_message(ep, int(p[0])) else F
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_message(ep, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return A
        if cmd == mav.MAV_CMD_MISSION_START:
            return A if self.ap.set_mode(vm.AUTO, self.t) else F
        return U

    def _on_set_mode(self, ep: _Endpoint, msg) -> None:
        if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.ap.set_mode(int(msg.custom_mode), self.t)
            self._broadcast_message(mav.MAVLINK_MSG_ID_HEARTBEAT)

    def _on_request_data_stream(self, ep: _Endpoint, msg) -> None:
        for mid, stream in STREAMED.items():
            if msg.req_stream_id in (mav.MAV_DATA_STREAM_ALL, stream):
                self.intervals[mid] = 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate > 0 \
                    else -1.0
                self._next_send[mid] = self.t

    def _on_rc_channels_override(self, ep: _Endpoint, msg) -> None:
        chans = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
        self.ap.rc_override(msg.get_srcSystem(), chans, self.t)

    def _on_set_position_target_local_ned(self, ep: _Endpoint, msg) -> None:
        if self.ap.mode != vm.GUIDED:
            return
        mask = msg.type_mask
        vel_ignore = (mask & 0b111000) == 0b111000
        if vel_ignore or msg.coordinate_frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED,
                                                       mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            return  # position targets are not simulated
        vn, ve = msg.vx, msg.vy
        if msg.coordinate_frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            psi = self.world.truth().psi
            vn, ve = math.cos(psi) * msg.vx - math.sin(psi) * msg.vy, math.sin(psi) * msg.vx + math.cos(psi) * msg.vy
        self.ap.guided_velocity(vn, ve, self.t)

    def _on_set_attitude_target(self, ep: _Endpoint, msg) -> None:
        if self.ap.mode != vm.GUIDED or msg.type_mask & 0b100 or math.isnan(msg.thrust):
            return  # yaw rate ignored: nothing Rover can do with it
        self.ap.guided_attitude(msg.body_yaw_rate, msg.thrust, self.t)

    # params
    def _param_value(self, ep: _Endpoint, name: str) -> None:
        names = list(self.ap.params)
        self._send(ep, "param_value", name.encode(), float(self.ap.params[name]), mav.MAV_PARAM_TYPE_REAL32,
                   len(names), names.index(name))

    def _on_param_request_read(self, ep: _Endpoint, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        names = list(self.ap.params)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._param_value(ep, names[msg.param_index])
        elif name in self.ap.params:
            self._param_value(ep, name)

    def _on_param_request_list(self, ep: _Endpoint, msg) -> None:
        for name in self.ap.params:
            self._param_value(ep, name)

    def _on_param_set(self, ep: _Endpoint, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if name in self.ap.params and math.isfinite(msg.param_value):
            self.ap.params[name] = float(msg.param_value)
            for e in self.endpoints:
                self._param_value(e, name)

    # mission protocol
    def _mission_ack(self, ep: _Endpoint, msg, result: int, mission_type: int = 0) -> None:
        self._send(ep, "mission_ack", msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)

    def _on_mission_count(self, ep: _Endpoint, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype != mav.MAV_MISSION_TYPE_MISSION:
            self._mission_ack(ep, msg, mav.MAV_MISSION_UNSUPPORTED if msg.count else mav.MAV_MISSION_ACCEPTED, mtype)
            return
        if msg.count == 0:
            self.ap.set_mission([])
            self._mission_ack(ep, msg, mav.MAV_MISSION_ACCEPTED)
            return
        self._upload = _Upload(ep, msg.get_srcSystem(), msg.get_srcComponent(), msg.count)
        self._request_next()

    def _request_next(self) -> None:
        u = self._upload
        if u is None:
            return
        u.last_wall = time.monotonic()
        self._send(u.ep, "mission_request_int", u.sysid, u.compid, len(u.items), mav.MAV_MISSION_TYPE_MISSION)

    def _service_upload(self) -> None:
        u = self._upload
        if u is not None and time.monotonic() - u.last_wall > 1.0:
            u.retries += 1
            if u.retries > 5:
                self._upload = None
                self.ap.texts.append((4, "Mission upload timed out"))
            else:
                self._request_next()

    def _on_mission_item_int(self, ep: _Endpoint, msg) -> None:
        self._mission_item(ep, msg, msg.x, msg.y)

    def _on_mission_item(self, ep: _Endpoint, msg) -> None:
        self._mission_item(ep, msg, int(round(msg.x * 1e7)), int(round(msg.y * 1e7)))

    def _mission_item(self, ep: _Endpoint, msg, x: int, y: int) -> None:
        u = self._upload
        if u is None or getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION:
            return
        if msg.seq != len(u.items):
            return  # a duplicate or out of order: the next request asks again
        item = MissionItem(msg.seq, msg.frame, msg.command, x, y, msg.z,
                           (msg.param1, msg.param2, msg.param3, msg.param4), msg.autocontinue)
        if item.command == vm.MAV_CMD_NAV_WAYPOINT and item.seq > 0:
            n, e = geodetic_to_ned(x / 1e7, y / 1e7, self.world.origin)
            item.ned = (float(n), float(e))
        u.items.append(item)
        if len(u.items) < u.count:
            u.retries = 0
            self._request_next()
            return
        self.ap.set_mission(u.items)
        self._upload = None
        self._mission_ack(ep, msg, mav.MAV_MISSION_ACCEPTED)
        self._broadcast_message(mav.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _mission(self) -> list[MissionItem]:
        return self.ap.mission or [self._home()]

    def _on_mission_request_list(self, ep: _Endpoint, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        count = len(self._mission()) if mtype == mav.MAV_MISSION_TYPE_MISSION else 0
        self._send(ep, "mission_count", msg.get_srcSystem(), msg.get_srcComponent(), count, mtype)

    def _on_mission_request_int(self, ep: _Endpoint, msg) -> None:
        items = self._mission()
        if getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(items):
            self._mission_ack(ep, msg, mav.MAV_MISSION_INVALID_SEQUENCE, getattr(msg, "mission_type", 0))
            return
        it = items[msg.seq]
        self._send(ep, "mission_item_int", msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame,
                   it.command, int(it.seq == self.ap.mission_current), it.autocontinue, *it.params, it.x, it.y,
                   it.z, mav.MAV_MISSION_TYPE_MISSION)

    _on_mission_request = _on_mission_request_int

    def _on_mission_set_current(self, ep: _Endpoint, msg) -> None:
        if 0 < msg.seq < len(self.ap.mission):
            self.ap.mission_current, self.ap.mission_done = msg.seq, False
        self._broadcast_message(mav.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _on_mission_clear_all(self, ep: _Endpoint, msg) -> None:
        if getattr(msg, "mission_type", 0) == mav.MAV_MISSION_TYPE_MISSION:
            self.ap.set_mission([])
        self._mission_ack(ep, msg, mav.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0))

    def _on_timesync(self, ep: _Endpoint, msg) -> None:
        if msg.tc1 == 0:
            self._send(ep, "timesync", int(self.t * 1e9), msg.ts1)


# --------------------------------------------------------------------------- building and running


def build_world(args) -> World:
    """A world from CLI arguments: ``--scenario FILE`` or the built-in ``--boat/--lat/--lon``."""
    if args.scenario:
        from .scenario import load_scenario

        return ScenarioWorld(load_scenario(args.scenario), (args.lat, args.lon, args.alt), args.seed)
    from companion.config import load_boat

    vessels = [parse_vessel(s) for s in (args.vessel or [])]
    return BoatWorld(load_boat(args.boat), (args.lat, args.lon, args.alt), math.radians(args.heading), vessels)


def add_arguments(ap) -> None:
    ap.add_argument("--scenario", help="scenario file (config/scenarios/*.toml); else the built-in world below")
    ap.add_argument("--seed", type=int, default=None, help="scenario: random seed (default: the scenario's)")
    ap.add_argument("--lat", type=float, default=59.9, help="origin latitude of the local frame, deg")
    ap.add_argument("--lon", type=float, default=10.7, help="origin longitude of the local frame, deg")
    ap.add_argument("--alt", type=float, default=0.0, help="origin height, m")
    ap.add_argument("--boat", default="otter", help="built-in world: boat profile name or path (default otter)")
    ap.add_argument("--heading", type=float, default=0.0, help="built-in world: initial heading, deg")
    ap.add_argument("--vessel", action="append", metavar="MMSI:N:E:COURSE_DEG:SPEED[:NAME]",
                    help="built-in world: a constant-velocity AIS vessel (repeatable)")
    ap.add_argument("--out", action="append", metavar="URL",
                    help="pymavlink endpoint, repeatable: udpout:HOST:PORT (default udpout:127.0.0.1:14550 "
                         "and udpout:127.0.0.1:14551), udpin:HOST:PORT, tcpin:HOST:PORT")
    ap.add_argument("--ais-udp", action="append", metavar="HOST:PORT",
                    help="send traffic as NMEA !AIVDM over UDP to HOST:PORT (repeatable)")
    ap.add_argument("--speedup", type=float, default=1.0, help="run K times faster than real time")
    ap.add_argument("--dt", type=float, default=0.02, help="simulation step, s")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    ap.add_argument("--legacy-firmware", action="store_true",
                    help="behave like Rover <= 4.6 without SET_MESSAGE_INTERVAL: SYSID_MYGCS, REQUEST_DATA_STREAM only")
    ap.add_argument("--rc", action="append", metavar="CH=PWM",
                    help="simulated RC receiver: channel CH reads PWM µs (e.g. an operator switch), repeatable")
    ap.add_argument("--print-state", type=float, default=0.0, metavar="SECONDS",
                    help="print the true state as a JSON line every SECONDS of simulated time")


def run_vehicle(args) -> int:
    def addr(s: str) -> tuple[str, int]:
        host, _, port = s.rpartition(":")
        return host or "127.0.0.1", int(port)

    world = build_world(args)
    server = VehicleServer(world, args.out or ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14551"],
                           speedup=args.speedup, dt=args.dt, legacy=args.legacy_firmware,
                           ais_udp=[addr(s) for s in (args.ais_udp or [])], print_state_s=args.print_state)

    for spec in args.rc or []:
        ch, _, pwm = spec.partition("=")
        server.ap.radio[int(ch)] = int(pwm)

    def on_signal(signum, frame):
        server.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    server.open()
    try:
        for line in server.banner():
            print(line, flush=True)
        server.run(args.duration)
    finally:
        server.close()
    print(f"sitl vehicle: stopped at t = {server.t:.2f} s", file=sys.stderr, flush=True)
    return 0


# --------------------------------------------------------------------------- a vehicle in a subprocess


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that was free a moment ago (bind to 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_tcp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class VehicleProcess:
    """``python -m sitl.cli vehicle`` in a subprocess, with ``n_out`` udpout endpoints on free ports.

    Use as a context manager: ``ports`` are where clients listen (``udpin:127.0.0.1:PORT``);
    ``states`` collects the ``--print-state`` JSON lines (with the wall time they arrived) and
    ``lines`` everything else it printed. Leaving the block terminates (then kills) the process.
    """

    def __init__(self, *args: str, n_out: int = 1, print_state: float = 0.0, host: str = "127.0.0.1",
                 extra_out: Sequence[str] = ()):
        self.ports = [free_udp_port(host) for _ in range(n_out)]
        self.host = host
        outs = [f"udpout:{host}:{p}" for p in self.ports] + list(extra_out)
        self.argv = [sys.executable, "-m", "sitl.cli", "vehicle", *[a for o in outs for a in ("--out", o)], *args]
        if print_state > 0:
            self.argv += ["--print-state", str(print_state)]
        self.proc = None
        self.lines: list[str] = []
        self.states: list[tuple[float, dict]] = []
        self._thread = None

    def url(self, i: int = 0) -> str:
        return f"udpin:{self.host}:{self.ports[i]}"

    def __enter__(self) -> VehicleProcess:
        import subprocess
        import threading

        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1)

        def read():
            for line in self.proc.stdout:
                line = line.rstrip("\n")
                if line.startswith("{"):
                    try:
                        self.states.append((time.monotonic(), json.loads(line)))
                        continue
                    except ValueError:
                        pass
                self.lines.append(line)

        self._thread = threading.Thread(target=read, daemon=True)
        self._thread.start()
        return self

    def state_at(self, wall: float) -> dict | None:
        """The last printed state that arrived at or before wall time ``wall``."""
        best = None
        for t, s in self.states:
            if t <= wall:
                best = s
        return best

    def __exit__(self, *exc) -> None:
        import subprocess

        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self._thread is not None:
            self._thread.join(2)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
