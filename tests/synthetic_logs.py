"""Logs written the way other tools write them, for `companion report` and `companion sim --from-log` tests.

A known encounter: own ship north at 2 m/s from the origin (``own_at``), a ship from 200 m ahead and
10 m to starboard south at 3 m/s (``ship_at``): closest approach 10 m at t = 40 s, starboard to starboard —
unless the own track is given (``own_at`` replaced), e.g. one that alters to starboard in time."""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.core.geometry import ned_to_geodetic  # noqa: E402
from sitl.ais_encode import ais_vessel_fields  # noqa: E402

ORIGIN = (59.9, 10.7, 0.0)
MMSI = 257123000
T0_EPOCH_S = 1_766_000_000.0
DIMS = (6.0, 4.0, 2.0, 2.0)  # bow, stern, port, starboard: 10 m x 4 m
Track = Callable[[float], tuple[float, float]]


def own_at(t: float) -> tuple[float, float]:
    return 2.0 * t, 0.0


def ship_at(t: float) -> tuple[float, float]:
    return 200.0 - 3.0 * t, 10.0


def latlon(n: float, e: float) -> tuple[float, float]:
    lat, lon = ned_to_geodetic(n, e, ORIGIN)[:2]
    return float(lat), float(lon)


def write_pymavlink_tlog(path: Path, own: Track = own_at, ship: Track = ship_at, ship_v=(-3.0, 0.0),
                         duration_s: float = 80.0) -> None:
    """As MAVProxy writes a tlog: 8-byte big-endian epoch µs, then the packet; the autopilot is sysid 1.
    GLOBAL_POSITION_INT and ATTITUDE at 10 Hz (velocity and heading from the track), AIS_VESSEL every 2 s."""
    ap = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dt = 0.1
    with path.open("wb") as f:
        def put(t: float, msg) -> None:
            f.write(struct.pack(">Q", int(round((T0_EPOCH_S + t) * 1e6))) + msg.pack(ap))

        for k in range(int(round(duration_s / dt)) + 1):
            t = k * dt
            (n0, e0), (n1, e1) = own(t), own(t + dt)
            vn, ve = (n1 - n0) / dt, (e1 - e0) / dt
            lat, lon = latlon(n0, e0)
            put(t, ap.global_position_int_encode(int(t * 1000), round(lat * 1e7), round(lon * 1e7), 0, 0,
                                                 round(vn * 100), round(ve * 100), 0, 0))
            put(t, ap.attitude_encode(int(t * 1000), 0.0, 0.0, math.atan2(ve, vn), 0.0, 0.0, 0.0))
            if k % 20 == 0:
                slat, slon = latlon(*ship(t))
                sog, cog = math.hypot(*ship_v), math.atan2(ship_v[1], ship_v[0])
                put(t, ap.ais_vessel_encode(**ais_vessel_fields(MMSI, slat, slon, sog, cog, cog, dims=DIMS,
                                                                  name="TESTSHIP")))
