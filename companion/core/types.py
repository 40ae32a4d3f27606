"""Typed records that cross the core's boundary. NED frame, radians, SI; time in integer µs.

These are the only things the links, the SITL and the recorder hand to the core or take from it,
so that every input and output can be recorded and replayed in one place.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

US = 1_000_000  # microseconds per second


def seconds(t_us: int) -> float:
    return t_us / US


@dataclass(frozen=True, slots=True)
class OwnState:
    """Own-ship measurements at tick time ``t_us`` (local NED, SI).

    ``pos_t_us`` and ``att_t_us`` are the sample times of the latest position/velocity and attitude
    measurements: the differentiator holds a sample until a newer one arrives (sensors are slower than
    the loop). ``r`` is the measured yaw rate (NaN when the source has none).
    """

    t_us: int
    x: float  # north, m
    y: float  # east, m
    vn: float  # velocity over ground, north, m/s
    ve: float  # velocity over ground, east, m/s
    psi: float  # heading, rad, (-pi, pi]
    r: float = float("nan")  # yaw rate, rad/s, clockwise positive
    pos_t_us: int | None = None
    att_t_us: int | None = None

    @property
    def speed_over_ground(self) -> float:
        return float(np.hypot(self.vn, self.ve))


# AIS navigational status codes that Rule 18 gives way to whatever the geometry.
NAV_STATUS_NOT_UNDER_COMMAND = 2
NAV_STATUS_RESTRICTED = 3
NAV_STATUS_CONSTRAINED_BY_DRAUGHT = 4
NAV_STATUS_FISHING = 7
NAV_STATUS_SAILING = 8
NAV_STATUS_UNDEFINED = 15
RULE18_STATUSES = (NAV_STATUS_NOT_UNDER_COMMAND, NAV_STATUS_RESTRICTED, NAV_STATUS_FISHING, NAV_STATUS_SAILING)


@dataclass(frozen=True, slots=True)
class TargetReport:
    """One position/velocity report of another vessel (from AIS, AIS_VESSEL or SITL), local NED.

    ``t_us`` is when the report was *valid* (receive time minus any age such as AIS_VESSEL tslc).
    ``radius`` is NaN when the report carries no dimensions (the tracker then keeps its own or the
    configured default). ``heading`` is NaN when unknown.
    """

    target_id: int  # MMSI
    t_us: int
    x: float
    y: float
    vn: float
    ve: float
    radius: float = float("nan")
    heading: float = float("nan")
    nav_status: int = NAV_STATUS_UNDEFINED
    source: str = "ais"


@dataclass(frozen=True)
class TargetSet:
    """All tracked targets predicted to one tick time, as arrays over targets (N rows)."""

    ids: np.ndarray  # (N,) int64, MMSI
    p: np.ndarray  # (N, 2) position north, east, m
    v: np.ndarray  # (N, 2) velocity north, east, m/s
    radius: np.ndarray  # (N,) configuration radius r_o (already inflated by uncertainty), m
    nav_status: np.ndarray  # (N,) int, AIS navigational status

    @staticmethod
    def empty() -> TargetSet:
        return TargetSet(
            ids=np.zeros(0, dtype=np.int64),
            p=np.zeros((0, 2)),
            v=np.zeros((0, 2)),
            radius=np.zeros(0),
            nav_status=np.zeros(0, dtype=np.int64),
        )

    @staticmethod
    def of(ids, p, v, radius, nav_status=None) -> TargetSet:
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        n = ids.shape[0]
        if nav_status is None:
            nav_status = np.full(n, NAV_STATUS_UNDEFINED)
        return TargetSet(
            ids=ids,
            p=np.asarray(p, dtype=float).reshape(n, 2),
            v=np.asarray(v, dtype=float).reshape(n, 2),
            radius=np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy(),
            nav_status=np.asarray(nav_status, dtype=np.int64).reshape(n),
        )

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True, slots=True)
class ThrusterCommand:
    """Normalised thruster commands in [-1, 1] (1 = full forward) for the two stern thrusters."""

    t_us: int
    left: float
    right: float
    saturated: bool = False

    @staticmethod
    def neutral(t_us: int) -> ThrusterCommand:
        return ThrusterCommand(t_us, 0.0, 0.0, False)


@dataclass(frozen=True)
class Diagnostics:
    """What one tick decided and why; recorded beside every command."""

    t_us: int
    target_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    mu_comp: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dcpa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tcpa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # obstacle shaped v_R
    encounter: tuple[str, ...] = ()  # COLREGS class per target ('none' when no encounter)
    v_d: tuple[float, float] = (0.0, 0.0)  # desired velocity (north, east), m/s
    v_r: tuple[float, float] = (0.0, 0.0)  # chosen collision-free velocity, m/s
    u_c: float = 0.0
    psi_c: float = 0.0
    boxed_in: bool = False  # no free velocity in the reachable set: max time-to-collision chosen
    candidates: int = 0  # candidates examined by the selection
    tau_surge: float = 0.0
    tau_yaw: float = 0.0
    saturated: bool = False  # allocation saturated (yaw kept, surge given up)
    # SPAE this tick (NaN where no controller ran: the guided outputs): planned (Eqs 26-27) and feedback accelerations
    u_dot_p: float = float("nan")  # m/s^2
    psi_ddot_p: float = float("nan")  # rad/s^2
    u_dot: float = float("nan")  # m/s^2
    psi_ddot: float = float("nan")  # rad/s^2
    avoidance_ran: bool = False  # this tick recomputed v_R (avoidance may run slower than control)
    goal_reached: bool = False
