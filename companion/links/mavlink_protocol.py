"""The request/response protocols on top of `companion.links.mavlink.MavlinkLink`: parameters and missions.

`ParamsAndMissions` is mixed into `MavlinkLink`; it needs the link's ``mav`` (sender), ``target_system`` /
``target_component``, ``origin`` and ``poll(timeout_s, until=...)``, which only ever shows it messages from the
locked autopilot. `MavlinkError` is the link's error: the autopilot did not answer, refused, or is not what
the configuration expects.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.core.geometry import geodetic_to_ned  # noqa: E402

mav = mavutil.mavlink


class MavlinkError(RuntimeError):
    """The autopilot did not answer, refused, or is not what the configuration expects."""


@dataclass
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it (x, y in 1e-7 degrees for global frames)."""

    seq: int
    frame: int
    command: int
    x: int
    y: int
    z: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    current: int = 0
    autocontinue: int = 1

    @property
    def lat(self) -> float:
        return self.x / 1e7

    @property
    def lon(self) -> float:
        return self.y / 1e7


def waypoint(seq: int, lat: float, lon: float, alt: float = 0.0) -> MissionItem:
    """A NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT."""
    return MissionItem(seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT,
                       int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt))


def _text(v: Any) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", errors="replace")
    return str(v).rstrip("\x00")


class ParamsAndMissions:
    """PARAM_REQUEST_READ / PARAM_SET and the mission protocol (download, upload, waypoints in NED)."""

    # ------------------------------------------------------------------ params
    def get_param(self, name: str, timeout_s: float = 1.0, retries: int = 2) -> float | None:
        for _ in range(retries + 1):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            msg = self.poll(timeout_s, until=lambda m: m.get_type() == "PARAM_VALUE" and _text(m.param_id) == name)
            if msg is not None:
                return float(msg.param_value)
        return None

    def set_param(self, name: str, value: float, timeout_s: float = 1.0, retries: int = 2) -> bool:
        for _ in range(retries + 1):
            self.mav.param_set_send(self.target_system, self.target_component, name.encode(), float(value),
                                    mav.MAV_PARAM_TYPE_REAL32)
            msg = self.poll(timeout_s, until=lambda m: m.get_type() == "PARAM_VALUE" and _text(m.param_id) == name)
            if msg is not None:
                return abs(msg.param_value - value) <= 1e-6 * max(1.0, abs(value))
        return False

    def gcs_sysid(self) -> int:
        """The autopilot's GCS system id: MAV_GCS_SYSID (Rover 4.7) or SYSID_MYGCS (≤ 4.6)."""
        for name in ("MAV_GCS_SYSID", "SYSID_MYGCS"):
            v = self.get_param(name, retries=1)
            if v is not None:
                return int(v)
        raise MavlinkError("autopilot has neither MAV_GCS_SYSID nor SYSID_MYGCS")

    # ------------------------------------------------------------------ missions
    def download_mission(self, timeout_s: float = 1.0, retries: int = 3) -> list[MissionItem]:
        """MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT/MISSION_ITEM_INT … -> MISSION_ACK."""
        count = None
        for _ in range(retries + 1):
            self.mav.mission_request_list_send(self.target_system, self.target_component,
                                               mav.MAV_MISSION_TYPE_MISSION)
            msg = self.poll(timeout_s, until=lambda m: m.get_type() == "MISSION_COUNT")
            if msg is not None:
                count = msg.count
                break
        if count is None:
            raise MavlinkError("mission download: no MISSION_COUNT")
        items: list[MissionItem] = []
        while len(items) < count:
            seq = len(items)
            for _ in range(retries + 1):
                self.mav.mission_request_int_send(self.target_system, self.target_component, seq,
                                                  mav.MAV_MISSION_TYPE_MISSION)
                msg = self.poll(timeout_s, until=lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s)
                if msg is not None:
                    items.append(MissionItem(msg.seq, msg.frame, msg.command, msg.x, msg.y, msg.z,
                                             (msg.param1, msg.param2, msg.param3, msg.param4), msg.current,
                                             msg.autocontinue))
                    break
            else:
                raise MavlinkError(f"mission download: no MISSION_ITEM_INT {seq}")
        self.mav.mission_ack_send(self.target_system, self.target_component, mav.MAV_MISSION_ACCEPTED,
                                  mav.MAV_MISSION_TYPE_MISSION)
        return items

    def upload_mission(self, items: list[MissionItem], timeout_s: float = 5.0) -> bool:
        """MISSION_COUNT, then answer MISSION_REQUEST_INT / MISSION_REQUEST until MISSION_ACK.
        ArduPilot keeps seq 0 as home: pass the home (or a placeholder) as item 0."""
        items = [MissionItem(i, it.frame, it.command, it.x, it.y, it.z, it.params, 0, it.autocontinue)
                 for i, it in enumerate(items)]
        self.mav.mission_count_send(self.target_system, self.target_component, len(items),
                                    mav.MAV_MISSION_TYPE_MISSION)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.poll(min(1.0, deadline - time.monotonic()),
                            until=lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                return msg.type == mav.MAV_MISSION_ACCEPTED
            if 0 <= msg.seq < len(items):
                it = items[msg.seq]
                self.mav.mission_item_int_send(self.target_system, self.target_component, it.seq, it.frame,
                                               it.command, it.current, it.autocontinue, *it.params, it.x, it.y,
                                               it.z, mav.MAV_MISSION_TYPE_MISSION)
        return False

    def mission_waypoints_ned(self, items: list[MissionItem]) -> list[tuple[float, float]]:
        """NAV_WAYPOINT items after seq 0 (home) as local NED (north, east), m."""
        if self.origin is None:
            raise MavlinkError("no origin yet: wait for a position fix or configure one")
        out = []
        for it in items:
            if it.seq == 0 or it.command != mav.MAV_CMD_NAV_WAYPOINT:
                continue
            n, e = geodetic_to_ned(it.lat, it.lon, self.origin)
            out.append((float(n), float(e)))
        return out
