"""The largest speed-up this machine sustains for a scenario over MAVLink, measured now (``calibrate``).

Over MAVLink the vehicle steps the world every ``dt`` of simulation time and the daemon runs its 100 Hz
control loop (avoidance at its own rate) — at speed-up K both must do K times their real-time work per wall
second, on a machine shared with whatever else runs. ``calibrate(scenario, method)`` times, in this process
and on this machine as loaded now:

- the vehicle's side: ``VehicleServer.step`` of the scenario's world (plant, environment, traffic with its
  active vessels' pipelines, sensor model, AIS, telemetry encoded and sent to a UDP port nobody reads);
- the daemon's side: ``Pipeline.step`` control ticks and ``Pipeline.decide`` calls with the scenario's
  number of targets in close quarters (closing head-on at three times the summed radii, the costly case).

- the scheduler: how late a 1 ms sleep wakes up (p99.5 of 1000; on a loaded machine this, not the work, is
  what makes a 100 Hz loop miss its ticks at a speed-up).

Two limits, the smaller wins: the CPU share, ``1 / (SAFETY × (vehicle + daemon))`` with both as wall seconds
per simulated second (the two processes may share one core); and the tick budget, each process's control
period / speed-up ≥ ``SAFETY × (its longest step's work + the wake-up delay)`` (the daemon's longest tick is
a control tick plus a close-quarters decision: it must end within one control period). Rounded down to 0.5, at most ``MAX_SPEEDUP``, at least ``MIN_SPEEDUP``. The run itself
then checks that it held (sitl/run_validity.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

SAFETY = 2.0  # the speed-up leaves half of the measured capacity unused
MAX_SPEEDUP = 10.0
MIN_SPEEDUP = 0.5


@dataclass(frozen=True)
class Calibration:
    speedup: float
    vehicle_ms_per_sim_s: float  # wall ms per simulated second
    daemon_ms_per_sim_s: float
    tick_ms: float  # one control tick (no avoidance), wall ms
    decide_ms: float  # one close-quarters decision, wall ms
    step_ms: float  # one vehicle step, wall ms
    wake_p99_ms: float  # how late a 1 ms sleep woke up, p99.5, wall ms
    cpu_speedup: float  # the CPU-share limit
    tick_speedup: float  # the tick-budget limit
    wall_s: float  # the calibration's own wall time

    def line(self) -> str:
        return (f"speed-up {self.speedup:g} (calibrated now: vehicle step {self.step_ms:.2f} ms, control tick "
                f"{self.tick_ms:.2f} ms, close-quarters decision {self.decide_ms:.2f} ms -> "
                f"{self.vehicle_ms_per_sim_s + self.daemon_ms_per_sim_s:.0f} ms wall per simulated s, CPU limit "
                f"{self.cpu_speedup:.1f}; wake-up delay p99.5 {self.wake_p99_ms:.2f} ms, tick limit "
                f"{self.tick_speedup:.1f}; safety factor {SAFETY:g})")

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _close_quarters_targets(scenario, own_p: np.ndarray, psi: float, own_radius: float):
    from companion.core.types import TargetSet

    specs = scenario.traffic or []
    n = max(1, len(specs))
    radii = np.array([float(getattr(s, "radius_m", 2.0)) for s in specs] or [2.0])
    ang = psi + np.linspace(-0.6, 0.6, n) if n > 1 else np.array([psi])
    dist = 3.0 * (own_radius + radii)
    p = own_p + np.c_[np.cos(ang) * dist, np.sin(ang) * dist]
    speed = max(0.3, float(scenario.own.speed_mps or 0.5))
    v = -np.c_[np.cos(ang), np.sin(ang)] * speed  # every one closing on own ship
    return TargetSet.of(np.arange(2, n + 2), p, v, radii)


def _time_daemon(scenario, method: str, n_ticks: int, n_decide: int) -> tuple[float, float, float, float]:
    """(tick_ms, decide_ms, control_hz, avoidance_hz)."""
    from companion.core.pipeline import Pipeline
    from companion.core.types import US, OwnState

    mcfg = scenario.own_method_config()
    boat = scenario.boat_profile()
    route = scenario.make_route()
    pipe = Pipeline(mcfg, boat, route, mode=method)
    p0 = np.asarray(scenario.own.start, dtype=float)
    psi = float(scenario.own_heading())
    u = float(scenario.own.speed_mps or 0.5)
    targets = _close_quarters_targets(scenario, p0, psi, boat.hull.radius_m)
    dt_us = round(mcfg.control.dt_s * US)

    def own(t_us: int) -> OwnState:
        return OwnState(t_us, float(p0[0]), float(p0[1]), u * math.cos(psi), u * math.sin(psi), psi, 0.0,
                        t_us, t_us)

    pipe.decide(own(0), targets)  # first call: kernels loaded
    w = time.perf_counter()
    for k in range(n_decide):
        pipe.decide(own(k * dt_us), targets)
    decide_s = (time.perf_counter() - w) / n_decide
    pipe.step(own(0), targets)  # the decision the ticks below hold
    pipe._next_avoidance_us = 1 << 62
    w = time.perf_counter()
    for k in range(1, n_ticks + 1):
        pipe.step(own(k * dt_us), targets)
    tick_s = (time.perf_counter() - w) / n_ticks
    return tick_s * 1e3, decide_s * 1e3, 1.0 / mcfg.control.dt_s, float(mcfg.control.avoidance_rate_hz)


def _time_vehicle(scenario, method: str, n_steps: int) -> float:
    """Wall ms of one ``VehicleServer.step`` of the scenario's world, telemetry sent to a UDP port."""
    from .mavlink_run import ORIGIN
    from .vehicle import free_udp_port
    from .vehicle_mavlink import VehicleServer
    from .vehicle_world import ScenarioWorld

    world = ScenarioWorld(scenario, ORIGIN, scenario.seed, traffic_method=method)
    server = VehicleServer(world, [f"udpout:127.0.0.1:{free_udp_port()}"], dt=scenario.dt_s, out=lambda s: None)
    server.open()
    try:
        for _ in range(20):
            server.step()
        w = time.perf_counter()
        for _ in range(n_steps):
            server.step()
        return (time.perf_counter() - w) / n_steps * 1e3
    finally:
        server.close()


def _wake_delay_p99_ms(n: int) -> float:
    """p99.5 of how late a 1 ms sleep wakes: a high percentile over ~1 s, because on a shared machine the load
    comes in bursts and a run needs its ticks on time through them (p99 of 300 sleeps caught a quiet moment
    and gave K = 9 where the run held at 1-2)."""
    late = np.empty(n)
    for i in range(n):
        w = time.perf_counter()
        time.sleep(0.001)
        late[i] = time.perf_counter() - w - 0.001
    return float(np.percentile(late, 99.5)) * 1e3


def calibrate(scenario, method: str = "tvo", *, n_ticks: int = 300, n_decide: int = 100,
              n_steps: int = 300, n_sleeps: int = 1000) -> Calibration:
    """Measure now; see the module docstring. Takes ~1-3 s of wall time."""
    from companion.warmup import warm_up

    warm_up()
    w0 = time.perf_counter()
    tick_ms, decide_ms, control_hz, avoid_hz = _time_daemon(scenario, method, n_ticks, n_decide)
    step_ms = _time_vehicle(scenario, method, n_steps)
    wake_ms = _wake_delay_p99_ms(n_sleeps)
    vehicle = step_ms / scenario.dt_s
    daemon = tick_ms * control_hz + decide_ms * avoid_hz
    cpu = 1000.0 / (SAFETY * (vehicle + daemon))
    # the tick that decides must end within one control period too (the latency check), so the worst tick
    # (control + a close-quarters decision), not the average, has to fit the budget
    daemon_tick_ms = tick_ms + decide_ms
    tick = min(1000.0 / control_hz / (SAFETY * (daemon_tick_ms + wake_ms)),
               scenario.dt_s * 1000.0 / (SAFETY * (step_ms + wake_ms)))
    k = min(MAX_SPEEDUP, max(MIN_SPEEDUP, math.floor(min(cpu, tick) * 2.0) / 2.0))
    return Calibration(k, vehicle, daemon, tick_ms, decide_ms, step_ms, wake_ms, cpu, tick,
                       time.perf_counter() - w0)
