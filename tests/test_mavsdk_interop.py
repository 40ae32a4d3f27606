"""MAVSDK (4.x, the native ctypes binding; no mavsdk_server) against the `sitl vehicle` process.

MAVSDK 4 no longer has ``mavsdk.System(mavsdk_server_address=...)`` (that was the gRPC wrapper, now
``mavsdk-grpc``): a `Mavsdk` instance takes connection URLs and hands out `System`s.
"""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl.vehicle import VehicleProcess  # noqa: E402

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

mav = mavutil.mavlink
pytestmark = pytest.mark.interop


def test_old_grpc_entry_point_is_gone():
    with pytest.raises(TypeError, match="mavsdk-grpc"):
        mavsdk.System(mavsdk_server_address=None)


def test_mavsdk_reads_position_and_heading_of_the_plant():
    # endpoint 0 for MAVSDK, endpoint 1 for a pymavlink GCS that drives the boat
    with VehicleProcess("--duration", "90", "--speedup", "1", "--heading", "20", n_out=2, print_state=0.1) as v:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        gcs = mavutil.mavlink_connection(v.url(1), source_system=255, source_component=190)
        try:
            assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{v.ports[0]}")) == 0  # ConnectionResult.SUCCESS
            system = sdk.first_autopilot(10.0)
            assert system is not None, v.lines
            assert system.autopilot_type() == Autopilot.ARDUPILOT
            tel = Telemetry(system)

            gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
            for msg_id in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE):
                gcs.mav.command_long_send(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 100_000, 0, 0, 0, 0, 0)
            gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            # drive: forward with a gentle turn to starboard, so position and heading both change
            t0 = time.monotonic()
            samples = []
            while time.monotonic() - t0 < 6.0:
                gcs.mav.rc_channels_override_send(1, 1, 1850, 65535, 1750, 65535, 65535, 65535, 65535, 65535)
                while gcs.recv_match(blocking=False) is not None:
                    pass
                time.sleep(0.1)
                if time.monotonic() - t0 > 3.0:
                    now = time.monotonic()
                    samples.append((now, tel.position(), tel.heading(), tel.attitude_euler()))
            assert samples
            checked = 0
            for now, pos, hdg, att in samples:
                truth = v.state_at(now)
                assert truth is not None
                if truth["armed"] is not True:
                    continue
                # 10 Hz telemetry + 0.1 s state prints: the two can be ~0.25 s apart at ~2 m/s, 0.1 rad/s
                d_n = (pos.latitude_deg - truth["lat"]) * 111_412.0
                d_e = (pos.longitude_deg - truth["lon"]) * 111_412.0 * math.cos(math.radians(truth["lat"]))
                assert math.hypot(d_n, d_e) < 1.5
                d_h = (hdg.heading_deg - truth["psi_deg"] + 180.0) % 360.0 - 180.0
                d_y = (att.yaw_deg - truth["psi_deg"] + 180.0) % 360.0 - 180.0
                assert abs(d_h) < 4.0 and abs(d_y) < 4.0
                checked += 1
            assert checked >= 10
            p_first, p_last = samples[0][1], samples[-1][1]
            moved = math.hypot((p_last.latitude_deg - p_first.latitude_deg) * 111_412.0,
                               (p_last.longitude_deg - p_first.longitude_deg) * 55_800.0)
            assert moved > 2.0  # MAVSDK saw the boat move, not a stale fix
            last = v.states[-1][1]
            assert math.hypot(last["x"], last["y"]) > 5.0 and last["psi_deg"] > 25.0  # it did move and turn
        finally:
            gcs.close()
            sdk.destroy()
