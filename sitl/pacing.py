"""How well `sitl vehicle` kept its step rate: ``PacingStats`` (``sitl vehicle --stats FILE``).

The vehicle steps the world by a fixed ``dt`` of simulation time and paces step n to wall time
``wall0 + n·dt/speedup``. A step that starts after its due time is late by ``lag`` (in simulation seconds:
wall lag × speedup); a step more than one ``dt`` late means the world ran steps back to back to catch up,
so the other process saw simulation time jump. When the loop falls more than 0.5 s of wall time behind, the
schedule restarts from now (a resync: simulation time is lost against the wall clock, and against the
daemon's clock, which keeps running at ``speedup`` × wall).

Counted from the world's start (``--start-when-driven`` waits first), all on simulation time.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

import numpy as np


@dataclass
class PacingStats:
    dt_s: float
    speedup: float
    steps: int = 0
    late_steps: int = 0  # started more than one dt (simulation time) after their due time
    resyncs: int = 0
    max_step_wall_s: float = 0.0
    lags_s: array = field(default_factory=lambda: array("f"))  # per step, simulation s
    wall0: float | None = None
    sim0: float = 0.0
    wall1: float = 0.0
    sim1: float = 0.0

    def start(self, wall: float, sim: float) -> None:
        self.wall0, self.sim0, self.wall1, self.sim1 = wall, sim, wall, sim

    def step(self, wall: float, sim: float, lag_s: float, step_wall_s: float) -> None:
        """One step that started ``lag_s`` (simulation s) after its due time and took ``step_wall_s``."""
        if self.wall0 is None:
            return
        self.steps += 1
        if lag_s > self.dt_s:
            self.late_steps += 1
        self.lags_s.append(max(lag_s, 0.0))
        self.max_step_wall_s = max(self.max_step_wall_s, step_wall_s)
        self.wall1, self.sim1 = wall, sim

    def to_dict(self) -> dict:
        """``sim_rate``: simulation time / (wall time × speedup) since the world started (1.0 = kept pace)."""
        wall = self.wall1 - self.wall0 if self.wall0 is not None else 0.0
        sim = self.sim1 - self.sim0
        lags = np.frombuffer(self.lags_s, dtype=np.float32) if len(self.lags_s) else np.zeros(1, np.float32)
        return {"steps": self.steps, "dt_s": self.dt_s, "speedup": self.speedup, "sim_s": sim, "wall_s": wall,
                "sim_rate": sim / (wall * self.speedup) if wall > 0 else float("nan"),
                "late_steps": self.late_steps, "late_pct": 100.0 * self.late_steps / self.steps if self.steps else 0.0,
                "resyncs": self.resyncs, "lag_p99_ms": float(np.percentile(lags, 99)) * 1e3,
                "lag_max_ms": float(lags.max()) * 1e3, "max_step_ms": self.max_step_wall_s * 1e3}
