"""A MAVLink UDP relay between `sitl vehicle` and the daemon that injects telemetry faults (tests only).

The vehicle sends to ``vehicle_port`` (its ``--out udpout:127.0.0.1:PORT``); the relay forwards every datagram
to the daemon's ``udpin`` port from one socket (so the daemon sees one autopilot address) and the daemon's
replies back to the vehicle. ``fault`` (set from the test thread) rewrites the autopilot's telemetry on the
way: re-encoded with the autopilot's own system / component id, as a faulty autopilot would send it.

Faults: ``"drop"`` (nothing reaches the daemon), ``"freeze"`` (GLOBAL_POSITION_INT / ATTITUDE repeated as
last seen), ``"yaw_nan"`` (ATTITUDE yaw NaN), ``"lat91"`` (GLOBAL_POSITION_INT at lat 91°, lon 181°),
``"jump"`` (GLOBAL_POSITION_INT 0.01° of latitude, ~1.1 km, north), ``"no_fix"`` (GPS_RAW_INT fix type 0).
"""

from __future__ import annotations

import math
import os
import socket
import threading

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink


class MavlinkRelay:
    def __init__(self, daemon_port: int):
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", 0))
        self.vehicle_port = self.a.getsockname()[1]
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        for s in (self.a, self.b):
            s.settimeout(0.05)
        self.vehicle_addr = None
        self.fault: str | None = None
        self.rewritten = 0
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoders: dict[tuple[int, int], mav.MAVLink] = {}
        self._frozen: dict[str, bytes] = {}
        self._stop = False
        self._threads = [threading.Thread(target=self._up, daemon=True),
                         threading.Thread(target=self._down, daemon=True)]
        for t in self._threads:
            t.start()

    def _encoder(self, msg) -> mav.MAVLink:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        if key not in self._encoders:
            self._encoders[key] = mav.MAVLink(None, srcSystem=key[0], srcComponent=key[1])
        return self._encoders[key]

    def _rewrite(self, data: bytes) -> bytes | None:
        fault = self.fault
        if fault is None:
            return data
        if fault == "drop":
            return None
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - not ours to judge: forward as is
            return data
        if len(msgs) != 1:
            return data
        m = msgs[0]
        t = m.get_type()
        enc = self._encoder(m)
        if fault == "freeze" and t in ("GLOBAL_POSITION_INT", "ATTITUDE"):
            self._frozen.setdefault(t, data)
            self.rewritten += 1
            return self._frozen[t]
        if fault == "yaw_nan" and t == "ATTITUDE":
            out = mav.MAVLink_attitude_message(m.time_boot_ms, m.roll, m.pitch, math.nan, m.rollspeed,
                                               m.pitchspeed, m.yawspeed)
        elif fault in ("lat91", "jump") and t == "GLOBAL_POSITION_INT":
            lat, lon = (910_000_000, 1_810_000_000) if fault == "lat91" else (m.lat + 100_000, m.lon)
            out = mav.MAVLink_global_position_int_message(m.time_boot_ms, lat, lon, m.alt, m.relative_alt,
                                                          m.vx, m.vy, m.vz, m.hdg)
        elif fault == "no_fix" and t == "GPS_RAW_INT":
            out = mav.MAVLink_gps_raw_int_message(m.time_usec, 0, m.lat, m.lon, m.alt, m.eph, m.epv, m.vel, m.cog,
                                                  0)
        else:
            if fault != "freeze":
                self._frozen.clear()
            return data
        self.rewritten += 1
        return out.pack(enc)

    def _up(self) -> None:
        while not self._stop:
            try:
                data, addr = self.a.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.vehicle_addr = addr
            if self.fault != "freeze":
                self._frozen.clear()
            out = self._rewrite(data)
            if out is not None:
                try:
                    self.b.sendto(out, self.daemon_addr)
                except OSError:
                    pass

    def _down(self) -> None:
        while not self._stop:
            try:
                data, _addr = self.b.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            if self.vehicle_addr is not None and self.fault != "drop":
                try:
                    self.a.sendto(data, self.vehicle_addr)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop = True
        for t in self._threads:
            t.join(2)
        self.a.close()
        self.b.close()
