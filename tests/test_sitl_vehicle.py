"""sitl vehicle: ArduPilot Rover's rules in-process, then the real process over loopback with pymavlink."""

from __future__ import annotations

import math
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.config import load_boat  # noqa: E402
from sitl import vehicle_modes as vm  # noqa: E402
from sitl.vehicle import BoatWorld, VehicleProcess, VehicleServer, World, free_udp_port, parse_vessel  # noqa: E402

mav = mavutil.mavlink
ORIGIN = (59.9, 10.7, 0.0)


# --------------------------------------------------------------------------- in-process rules


def test_pwm_mapping_round_trip():
    assert vm.pwm_to_cmd(1500) == 0.0
    assert vm.pwm_to_cmd(1900) == 1.0 and vm.pwm_to_cmd(1100) == -1.0
    assert vm.pwm_to_cmd(1300) == pytest.approx(-0.5)
    assert vm.pwm_to_cmd(2100) == 1.0  # clamped
    for c in (-1.0, -0.3, 0.0, 0.45, 1.0):
        assert vm.pwm_to_cmd(vm.cmd_to_pwm(c)) == pytest.approx(c, abs=2e-3)


def test_override_rules_sysid_release_and_expiry():
    ap = vm.RoverAutopilot()
    ap.arm(True)
    s = vm.VehicleTruth()
    chans = [1800, 1500, 1300] + [vm.UINT16_MAX] * 5 + [0] * 10
    assert not ap.rc_override(200, chans, 0.0)  # not the GCS id: dropped
    assert ap.step(0.0, s) == (0.0, 0.0)
    assert ap.rc_override(255, chans, 0.0)
    left, right = ap.step(0.1, s)
    assert left == pytest.approx(0.75) and right == pytest.approx(-0.5)  # ch1 -> left, ch3 -> right
    assert ap.servo_pwm() == (1800, 1300)
    # UINT16_MAX leaves a channel as it is, 0 releases ch1-8
    ap.rc_override(255, [vm.UINT16_MAX, vm.UINT16_MAX, 0] + [vm.UINT16_MAX] * 5 + [0] * 10, 1.0)
    assert ap.step(1.0, s) == (pytest.approx(0.75), 0.0)
    # ch9-18: 0 and UINT16_MAX ignore, UINT16_MAX-1 releases
    ap.rc_override(255, [vm.UINT16_MAX] * 8 + [1600] + [0] * 9, 1.0)
    assert ap.overrides[9] == 1600
    ap.rc_override(255, [vm.UINT16_MAX] * 8 + [vm.UINT16_MAX - 1] + [0] * 9, 1.0)
    assert 9 not in ap.overrides
    # expiry after RC_OVERRIDE_TIME (3 s) from the last override
    assert ap.step(3.9, s)[0] > 0
    assert ap.step(4.1, s) == (0.0, 0.0)
    assert ap.servo_pwm() == (1500, 1500)
    # a simulated radio channel reads its value when not overridden
    ap.radio[7] = 1900
    assert ap.rc_in(7, 5.0) == 1900 and ap.rc_in(6, 5.0) == 1500
    # RC_OVERRIDE_TIME = 0 disables overrides
    ap.params["RC_OVERRIDE_TIME"] = 0
    assert not ap.rc_override(255, chans, 5.0)


def test_disarmed_and_hold_give_zero_thrust():
    ap = vm.RoverAutopilot()
    ap.rc_override(255, [1900, 1500, 1900] + [vm.UINT16_MAX] * 5, 0.0)
    assert ap.step(0.0, vm.VehicleTruth()) == (0.0, 0.0)  # disarmed
    ap.arm(True)
    assert ap.step(0.0, vm.VehicleTruth()) == (1.0, 1.0)
    ap.set_mode(vm.HOLD, 0.0)
    assert ap.step(0.0, vm.VehicleTruth()) == (0.0, 0.0)
    assert not ap.set_mode(vm.AUTO, 0.0)  # no mission
    assert not ap.set_mode(7, 0.0)  # not simulated


def test_guided_timeout_says_so_once():
    ap = vm.RoverAutopilot()
    ap.arm(True)
    ap.set_mode(vm.GUIDED, 0.0)
    ap.guided_velocity(0.0, 1.0, 0.0)
    left, right = ap.step(1.0, vm.VehicleTruth())
    assert left > right  # target east of a north-facing boat: turn to starboard
    assert ap.step(3.1, vm.VehicleTruth()) == (0.0, 0.0)
    ap.step(3.2, vm.VehicleTruth())
    assert ap.texts == [(mav.MAV_SEVERITY_WARNING, vm.GUIDED_TIMEOUT_TEXT)]


def _server(**kw) -> VehicleServer:
    world = BoatWorld(load_boat("otter"), ORIGIN, **kw)
    assert isinstance(world, World)
    return VehicleServer(world, [], dt=0.05)


def test_in_process_auto_mission_reaches_waypoints():
    srv = _server()
    wps = [(0.0, 0.0), (30.0, 0.0), (30.0, 25.0)]
    srv.ap.set_mission([srv._home()] + [srv._waypoint(i, n, e) for i, (n, e) in enumerate(wps[1:], 1)])
    srv.ap.arm(True)
    assert srv.ap.set_mode(vm.AUTO, 0.0)
    reached = []
    for _ in range(int(80 / srv.dt)):
        reached += srv.ap.reached
        srv.step()
        if srv.ap.mission_done:
            break
    s = srv.world.truth()
    assert srv.ap.mission_done
    assert math.hypot(s.x - 30.0, s.y - 25.0) < 3.0


def test_in_process_guided_attitude_turns_at_rate():
    srv = _server()
    srv.ap.arm(True)
    srv.ap.set_mode(vm.GUIDED, 0.0)
    for _ in range(int(4 / srv.dt)):
        srv.ap.guided_attitude(0.2, 0.5, srv.t)
        srv.step()
    s = srv.world.truth()
    assert s.r == pytest.approx(0.2, abs=0.07)
    assert s.u == pytest.approx(0.5 * srv.ap.wp_speed, abs=0.4)


# --------------------------------------------------------------------------- over loopback


class Client:
    """A pymavlink GCS (sysid 255 unless told) listening where the vehicle sends."""

    def __init__(self, url: str, sysid: int = 255):
        self.c = mavutil.mavlink_connection(url, source_system=sysid, source_component=190)
        self.m = self.c.mav

    def recv(self, types, timeout=3.0, cond=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.c.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
            if msg is not None and (cond is None or cond(msg)):
                return msg
        return None

    def drain(self):
        while self.c.recv_match(blocking=False) is not None:
            pass

    def fresh(self, types, timeout=3.0, cond=None):
        """The next message after everything already queued."""
        self.drain()
        return self.recv(types, timeout, cond)

    def heartbeat(self, timeout=5.0):
        self.m.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return self.recv("HEARTBEAT", timeout, lambda m: m.get_srcComponent() == 1)

    def command(self, cmd, *p, timeout=2.0):
        p = list(p) + [0.0] * (7 - len(p))
        self.m.command_long_send(1, 1, cmd, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def arm_mode(self, mode):
        assert self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode) == 0
        hb = self.recv("HEARTBEAT", 3, lambda m: m.custom_mode == mode and m.base_mode & 128)
        assert hb is not None

    def param(self, name):
        self.m.param_request_read_send(1, 1, name.encode(), -1)
        msg = self.recv("PARAM_VALUE", 2, lambda m: m.param_id == name)
        return None if msg is None else msg.param_value

    def override(self, ch1, ch3):
        self.m.rc_channels_override_send(1, 1, ch1, 65535, ch3, 65535, 65535, 65535, 65535, 65535)

    def close(self):
        self.c.close()


@pytest.fixture
def client_factory():
    made = []

    def make(url, sysid=255):
        c = Client(url, sysid)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def _count(client, mtype, seconds):
    n, deadline = 0, time.monotonic() + seconds
    while time.monotonic() < deadline:
        if client.recv(mtype, deadline - time.monotonic()) is not None:
            n += 1
    return n


@pytest.mark.interop
def test_heartbeat_rates_and_params(client_factory):
    with VehicleProcess("--duration", "60") as v:
        c = client_factory(v.url())
        hb = c.heartbeat()
        assert hb is not None, v.lines
        assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.custom_mode) == (
            mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 0)
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert any(f"udpin:127.0.0.1:{v.ports[0]}" in line for line in v.lines)
        # ~1 Hz before any request
        assert 1 <= _count(c, "GLOBAL_POSITION_INT", 1.6) <= 3
        assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000) == 0
        c.m.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1)
        c.fresh("GLOBAL_POSITION_INT", 1)
        assert 22 <= _count(c, "GLOBAL_POSITION_INT", 1.5) <= 34  # 20 Hz
        assert 10 <= _count(c, "ATTITUDE", 1.5) <= 19  # 10 Hz via REQUEST_DATA_STREAM
        gps = c.recv("GPS_RAW_INT", 3)
        assert gps.fix_type == mav.GPS_FIX_TYPE_3D_FIX
        assert c.recv("SYS_STATUS", 3) is not None and c.recv("MISSION_CURRENT", 3) is not None
        assert c.param("MAV_GCS_SYSID") == 255 and c.param("RC_OVERRIDE_TIME") == 3
        assert c.param("PILOT_STEER_TYPE") == 1 and c.param("FS_GCS_ENABLE") is not None
        assert c.param("WP_SPEED") > 0
        assert c.param("NO_SUCH_PARAM") is None
        c.m.param_set_send(1, 1, b"WP_SPEED", 1.5, mav.MAV_PARAM_TYPE_REAL32)
        assert c.recv("PARAM_VALUE", 2, lambda m: m.param_id == "WP_SPEED").param_value == 1.5
        c.m.param_request_list_send(1, 1)
        first = c.recv("PARAM_VALUE", 2)
        assert first is not None and first.param_count >= 6
        assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, 7) == mav.MAV_RESULT_FAILED


@pytest.mark.interop
def test_rc_override_moves_boat_only_from_gcs_sysid_and_expires(client_factory):
    with VehicleProcess("--duration", "60", "--speedup", "2", "--rc", "7=1900", n_out=2) as v:
        c = client_factory(v.url(0))
        other = client_factory(v.url(1), sysid=200)  # a second GCS on its own endpoint
        assert c.heartbeat() is not None and other.heartbeat() is not None
        c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 100_000)
        c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
        c.arm_mode(0)
        p0 = c.fresh("GLOBAL_POSITION_INT", 2)
        # from sysid 200: ignored
        for _ in range(10):
            other.override(1900, 1900)
            time.sleep(0.05)
        s = c.fresh("SERVO_OUTPUT_RAW", 2)
        assert (s.servo1_raw, s.servo3_raw) == (1500, 1500)
        # from 255: servo1/servo3 follow ch1/ch3, the boat moves
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:
            c.override(1800, 1700)
            time.sleep(0.05)
        s = c.fresh("SERVO_OUTPUT_RAW", 2)
        assert (s.servo1_raw, s.servo3_raw) == (1800, 1700)
        p1 = c.fresh("GLOBAL_POSITION_INT", 2)
        moved = math.hypot(p1.lat - p0.lat, (p1.lon - p0.lon) * math.cos(math.radians(59.9))) * 0.0111
        assert moved > 2.0  # metres (1e-7 deg ~ 0.0111 m)
        assert p1.hdg > 0  # left harder: turned to starboard
        # no more overrides: RC_OVERRIDE_TIME (3 s sim = 1.5 s wall) later the servos are neutral
        t_stop = time.monotonic()
        s = c.fresh("SERVO_OUTPUT_RAW", 4, lambda m: m.servo1_raw == 1500 and m.servo3_raw == 1500)
        assert s is not None
        assert 1.0 < (time.monotonic() - t_stop) * 2 < 4.5
        rc = c.fresh("RC_CHANNELS", 3)
        assert rc.chan1_raw == 1500 and rc.chan3_raw == 1500 and rc.chan7_raw == 1900


@pytest.mark.interop
def test_guided_velocity_turns_then_times_out(client_factory):
    with VehicleProcess("--duration", "60", "--speedup", "4") as v:
        c = client_factory(v.url())
        assert c.heartbeat() is not None
        c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
        c.arm_mode(15)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:  # 10 s of simulated time, course east
            c.m.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 3559, 0, 0, 0,
                                                   0.0, 1.5, 0, 0, 0, 0, 0, 0)
            time.sleep(0.1)
        g = c.fresh("GLOBAL_POSITION_INT", 2)
        assert abs(g.hdg / 100.0 - 90.0) < 15.0
        assert g.vy > 80  # cm/s east
        txt = c.recv("STATUSTEXT", 4, lambda m: "target not received" in m.text)
        assert txt is not None and txt.text == vm.GUIDED_TIMEOUT_TEXT and txt.severity == mav.MAV_SEVERITY_WARNING
        time.sleep(1.0)
        g = c.fresh("GLOBAL_POSITION_INT", 2)
        assert math.hypot(g.vx, g.vy) < 60


@pytest.mark.interop
def test_mission_upload_auto_and_download(client_factory):
    with VehicleProcess("--duration", "120", "--speedup", "8", print_state=1.0) as v:
        c = client_factory(v.url())
        assert c.heartbeat() is not None
        lat0, lon0 = ORIGIN[0], ORIGIN[1]
        wps = [(lat0, lon0), (lat0 + 30 / 111_320, lon0), (lat0 + 30 / 111_320, lon0 + 25 / 55_800)]
        c.m.mission_count_send(1, 1, len(wps), 0)
        for _ in wps:
            req = c.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 3)
            assert req is not None
            la, lo = wps[req.seq]
            c.m.mission_item_int_send(1, 1, req.seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1, 0, 0, 0, 0,
                                      int(la * 1e7), int(lo * 1e7), 0, 0)
        ack = c.recv("MISSION_ACK", 3)
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        c.m.mission_request_list_send(1, 1, 0)
        assert c.recv("MISSION_COUNT", 2).count == 3
        c.m.mission_request_int_send(1, 1, 2, 0)
        it = c.recv("MISSION_ITEM_INT", 2)
        assert (it.seq, it.x, it.y) == (2, int(wps[2][0] * 1e7), int(wps[2][1] * 1e7))
        c.arm_mode(10)
        seen = set()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and seen != {1, 2}:
            m = c.recv("MISSION_ITEM_REACHED", 1)
            if m is not None:
                seen.add(m.seq)
        assert seen == {1, 2}
        time.sleep(0.5)
        st = v.states[-1][1]
        assert math.hypot(st["x"] - 30, st["y"] - 25) < 4


@pytest.mark.interop
def test_ais_vessel_and_nmea_and_tcp_endpoint(client_factory):
    import pyais

    ais_port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ais_port))
    sock.settimeout(5)
    from sitl.vehicle import free_tcp_port

    tcp = free_tcp_port()
    try:
        with VehicleProcess("--duration", "60", "--speedup", "2", "--vessel", "244000123:300:0:180:4:TESTER",
                            "--ais-udp", f"127.0.0.1:{ais_port}", extra_out=[f"tcpin:127.0.0.1:{tcp}"]) as v:
            c = client_factory(v.url())
            ais = c.recv("AIS_VESSEL", 6)
            assert ais is not None and ais.MMSI == 244000123
            assert ais.velocity == 400 and ais.COG == 18000
            assert ais.flags & mav.AIS_FLAGS_VALID_VELOCITY and ais.flags & mav.AIS_FLAGS_VALID_COG
            data, _ = sock.recvfrom(4096)
            lines = data.decode().split()
            assert lines[0].startswith("!AIVDM")
            decoded = pyais.decode(lines[0]).asdict()
            assert decoded["mmsi"] == 244000123 and decoded["speed"] == pytest.approx(7.8, abs=0.1)
            time.sleep(0.3)
            t = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp}", source_system=255, source_component=190)
            try:
                t.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                hb = t.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
                assert hb is not None and hb.type == mav.MAV_TYPE_SURFACE_BOAT
            finally:
                t.close()
    finally:
        sock.close()


@pytest.mark.interop
def test_scenario_world_serves_route_and_traffic(client_factory):
    with VehicleProcess("--scenario", "fig08_head_on", "--duration", "60", "--speedup", "4") as v:
        c = client_factory(v.url())
        assert c.heartbeat() is not None, v.lines
        c.m.mission_request_list_send(1, 1, 0)
        cnt = c.recv("MISSION_COUNT", 3)
        assert cnt is not None and cnt.count >= 2  # home + the scenario's route
        ais = c.recv("AIS_VESSEL", 8)
        assert ais is not None and ais.MMSI > 0


def test_parse_vessel_rejects_garbage():
    v = parse_vessel("123:10:20:90:2")
    assert v.ve == pytest.approx(2.0) and abs(v.vn) < 1e-9
    with pytest.raises(ValueError):
        parse_vessel("1:2:3")
