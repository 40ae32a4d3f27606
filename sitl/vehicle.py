"""`sitl vehicle`: a simulated boat (and its traffic) behind a MAVLink endpoint that looks like ArduPilot Rover.

MAVLink: one or more pymavlink endpoints (``udpout:`` like MAVProxy's outputs, ``udpin:``, ``tcpin:``
like ArduPilot SITL's 5760, or serial). Telemetry goes to every endpoint; replies (PARAM_VALUE,
COMMAND_ACK, mission protocol) to the endpoint the request came from.

AIS: each traffic vessel is reported as MAVLink AIS_VESSEL on every endpoint and as ``!AIVDM`` over
UDP (``ais_udp``) at the world's reporting intervals, built by ``sitl/ais_encode.py``.

Modules: sitl/vehicle_world.py (``BoatWorld``, ``ScenarioWorld``), sitl/vehicle_mavlink.py
(``VehicleServer``: stepping, telemetry, AIS, the truth record), sitl/vehicle_handlers.py (inbound
messages), sitl/vehicle_modes.py (Rover's rules). This module: the CLI and ``VehicleProcess``.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import sys
import time
from collections.abc import Sequence

from .vehicle_mavlink import VehicleServer, client_hint  # noqa: F401 - re-exported
from .vehicle_world import BoatWorld, ScenarioWorld, VesselState, World, ais_interval, parse_vessel  # noqa: F401

# --------------------------------------------------------------------------- building and running


def build_world(args) -> World:
    """A world from CLI arguments: ``--scenario FILE`` or the built-in ``--boat/--lat/--lon``."""
    if args.scenario:
        from .scenario import load_scenario

        return ScenarioWorld(load_scenario(args.scenario), (args.lat, args.lon, args.alt), args.seed,
                             traffic_method=args.traffic_method)
    from companion.config import load_boat

    vessels = [parse_vessel(s) for s in (args.vessel or [])]
    return BoatWorld(load_boat(args.boat), (args.lat, args.lon, args.alt), math.radians(args.heading), vessels)


def add_arguments(ap) -> None:
    ap.add_argument("--scenario", metavar="NAME|FILE",
                    help="scenario name (config/scenarios/NAME.toml) or file: its boat, environment, traffic "
                         "(active vessels run the core pipeline), AIS and sensor models, own route as the "
                         "mission; else the built-in world below")
    ap.add_argument("--traffic-method", default="tvo", choices=("tvo", "vo", "vo-colregs"),
                    help="scenario: avoidance method of the active traffic vessels (default tvo)")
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
    ap.add_argument("--dt", type=float, default=None,
                    help="simulation step, s (default: the scenario's dt_s, else 0.02)")
    ap.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds of world time (simulated)")
    ap.add_argument("--start-when-driven", action="store_true",
                    help="hold the world at its initial state until the vehicle is armed and driven (RC override, "
                         "GUIDED target or AUTO): runs over MAVLink then start like lockstep runs")
    ap.add_argument("--record", metavar="FILE",
                    help="scenario: write the true own ship and traffic as JSON lines every log_dt_s of world time")
    ap.add_argument("--legacy-firmware", action="store_true",
                    help="behave like Rover <= 4.6 without SET_MESSAGE_INTERVAL: SYSID_MYGCS, REQUEST_DATA_STREAM only")
    ap.add_argument("--rc", action="append", metavar="CH=PWM",
                    help="simulated RC receiver: channel CH reads PWM µs (e.g. an operator switch), repeatable")
    ap.add_argument("--stats", metavar="FILE",
                    help="write the step pacing (sim rate, late steps, lag p99/max; sitl/pacing.py) as JSON at exit")
    ap.add_argument("--print-state", type=float, default=0.0, metavar="SECONDS",
                    help="print the true state as a JSON line every SECONDS of simulated time")


def run_vehicle(args) -> int:
    def addr(s: str) -> tuple[str, int]:
        host, _, port = s.rpartition(":")
        return host or "127.0.0.1", int(port)

    world = build_world(args)
    dt = args.dt if args.dt is not None else (world.scenario.dt_s if isinstance(world, ScenarioWorld) else 0.02)
    server = VehicleServer(world, args.out or ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14551"],
                           speedup=args.speedup, dt=dt, legacy=args.legacy_firmware,
                           ais_udp=[addr(s) for s in (args.ais_udp or [])], print_state_s=args.print_state,
                           wait_driven=args.start_when_driven, record=args.record)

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
        if args.stats:
            with open(args.stats, "w") as f:
                json.dump(server.pacing.to_dict(), f, indent=1)
    print(f"sitl vehicle: stopped at t = {server.t:.2f} s (world {server.world_time:.2f} s); longest step "
          f"{server.max_step_wall * 1000:.1f} ms wall, fell behind {server.lagging} times", file=sys.stderr, flush=True)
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
