"""companion/links/mavlink.py + mavlink_out.py against the real `sitl vehicle` process over loopback."""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.config import ConfigError  # noqa: E402
from companion.core.types import ThrusterCommand  # noqa: E402
from companion.links.mavlink import MavlinkConfig, MavlinkError, MavlinkLink, connect, waypoint  # noqa: E402
from companion.links.mavlink_out import (  # noqa: E402
    TYPE_MASK_VELOCITY,
    AttitudeTargetOutput,
    GuidedVelocityOutput,
    OutputConfig,
    OutputError,
    RcOverrideOutput,
    Setpoint,
    make_output,
)
from sitl.vehicle import VehicleProcess, free_udp_port  # noqa: E402

mav = mavutil.mavlink
LAT0, LON0 = 59.9, 10.7
pytestmark = pytest.mark.interop


@pytest.fixture
def links():
    made = []

    def make(url, **kw):
        link = MavlinkLink(MavlinkConfig(connection=url, **kw)).open()
        made.append(link)
        return link

    yield make
    for link in made:
        link.close()


def run_for(link, seconds, fn=None, period=0.1):
    """Poll the link for ``seconds``, calling ``fn()`` every ``period``."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if fn is not None:
            fn()
        link.poll(min(period, max(0.0, deadline - time.monotonic())))


def test_config_is_strict():
    cfg = MavlinkConfig.from_table({"connection": "udpin:127.0.0.1:14551", "sysid": 7})
    assert cfg.sysid == 7 and cfg.compid == 191 and cfg.origin is None
    with pytest.raises(ConfigError, match="mavlink.bogus"):
        MavlinkConfig.from_table({"connection": "x", "bogus": 1})
    with pytest.raises(ConfigError, match="mavlink.sysid"):
        MavlinkConfig.from_table({"connection": "x", "sysid": 0})
    with pytest.raises(ConfigError, match="origin"):
        MavlinkConfig.from_table({"connection": "x", "origin_lat_deg": 59.0})
    with pytest.raises(ConfigError, match="output.mode"):
        OutputConfig.from_table({"mode": "joystick"})
    assert OutputConfig.from_table({"mode": "guided_velocity"}).rate_hz >= 5


def test_heartbeat_statustext_named_value_out():
    """What the link sends, seen by a plain pymavlink peer standing in for the autopilot."""
    port = free_udp_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    link = MavlinkLink(MavlinkConfig(connection=f"udpout:127.0.0.1:{port}", sysid=42, compid=191)).open()
    try:
        link.poll(0.05)
        hb = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb is not None and hb.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (42, 191)
        link.send_statustext("hello from the companion " * 3)  # 75 chars: two chunks
        link.send_named_value_float("mu_max", 0.25)
        got, nvf = [], None
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and (len(got) < 2 or nvf is None):
            m = peer.recv_match(type=["STATUSTEXT", "NAMED_VALUE_FLOAT"], blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                got.append(m)
            else:
                nvf = m
        assert "".join(m.text for m in got) == ("hello from the companion " * 3)
        assert got[0].id == got[1].id != 0 and [m.chunk_seq for m in got] == [0, 1]
        assert nvf.name == "mu_max" and nvf.value == pytest.approx(0.25)
        # 1 Hz heartbeat while polling
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 2.2:
            link.poll(0.05)
            while peer.recv_match(type="HEARTBEAT", blocking=False) is not None:
                n += 1
        assert 2 <= n <= 3
        with pytest.raises(MavlinkError, match="no autopilot HEARTBEAT"):
            link.wait_heartbeat(0.3)
    finally:
        link.close()
        peer.close()


def test_connect_rates_own_state_and_ais():
    with VehicleProcess("--duration", "60", "--heading", "30", "--vessel", "244000777:100:40:270:3",
                        print_state=0.5) as v:
        # the link's own origin 100 m south of the vehicle's: the boat sits at x = +100 m
        cfg = MavlinkConfig(connection=v.url(), origin_lat_deg=LAT0 - 100 / 111_412.0, origin_lon_deg=LON0)
        link, summary = connect(cfg)
        try:
            hb = summary.heartbeat
            assert (hb.type, hb.autopilot, hb.compid, hb.mode, hb.armed) == (
                mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, "MANUAL", False)
            assert link.target_system == 1
            assert all(summary.rates.values()) and set(summary.rates) >= {"GLOBAL_POSITION_INT", "ATTITUDE"}
            n0 = 0
            t0 = time.monotonic()
            seen = set()

            def count():
                nonlocal n0
                t_pos = link.last.get("GLOBAL_POSITION_INT", (0, None))[0]
                if t_pos not in seen:
                    seen.add(t_pos)
                    n0 += 1

            run_for(link, 1.5, count, period=0.01)
            assert n0 >= 10  # ~10 Hz asked (1 Hz before)
            st = link.own_state(123)
            assert st.t_us == 123 and st.pos_t_us is not None and st.att_t_us is not None
            assert st.x == pytest.approx(100.0, abs=1.0) and abs(st.y) < 1.0
            assert st.psi == pytest.approx(math.radians(30), abs=1e-3) and st.r == pytest.approx(0.0, abs=1e-6)
            assert link.gps is not None and link.gps.fix_type == 3
            deadline = time.monotonic() + 5
            reps = []
            while not reps and time.monotonic() < deadline:
                link.poll(0.2)
                reps = link.target_reports()
            assert reps and reps[0].target_id == 244000777 and reps[0].source == "mavlink"
            assert reps[0].x == pytest.approx(200.0, abs=15) and reps[0].ve == pytest.approx(-3.0, abs=0.05)
            assert time.monotonic() - t0 < 10
        finally:
            link.close()


def test_legacy_firmware_fallbacks(links):
    with VehicleProcess("--duration", "60", "--legacy-firmware") as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        assert link.set_message_interval("GLOBAL_POSITION_INT", 10) is False  # fell back to REQUEST_DATA_STREAM
        stamps = set()
        run_for(link, 1.5, lambda: stamps.add(link.last.get("GLOBAL_POSITION_INT", (0,))[0]), period=0.01)
        assert len(stamps) >= 10
        assert link.gcs_sysid() == 255  # from SYSID_MYGCS
        assert link.get_param("MAV_GCS_SYSID", retries=0) is None


def test_rc_override_output_confirms_and_releases(links):
    with VehicleProcess("--duration", "60", "--speedup", "2", print_state=0.25) as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        link.request_rates()
        assert link.arm(True) and link.armed
        assert link.set_mode("MANUAL") and link.mode == "MANUAL"
        out = make_output(link, OutputConfig(mode="rc_override"))
        assert isinstance(out, RcOverrideOutput) and out.required_mode == "MANUAL"
        out.start()
        assert out.gcs_sysid == 255
        assert (out.pwm(1.0), out.pwm(-1.0), out.pwm(0.0), out.pwm(-0.5)) == (1900, 1100, 1500, 1300)
        x0 = link.own_state().x
        run_for(link, 2.0, lambda: out.send(Setpoint(0, command=ThrusterCommand(0, 0.7, 0.7))))
        assert out.confirmed
        assert link.own_state().x - x0 > 1.0
        servo = link.last["SERVO_OUTPUT_RAW"][1]
        assert (servo.servo1_raw, servo.servo3_raw) == (1780, 1780)
        out.neutral()  # failsafe stop: 1500 held as an override
        run_for(link, 0.5)
        assert v.states[-1][1]["servo"] == [1500, 1500] and v.states[-1][1]["cmd"] == [0.0, 0.0]
        out.send(Setpoint(0, command=ThrusterCommand(0, 0.5, -0.5)))
        run_for(link, 0.3)
        out.release()  # 0 = back to the radio: trims with no radio
        run_for(link, 0.5)
        assert v.states[-1][1]["servo"] == [1500, 1500]


def test_rc_override_unconfirmed_is_an_error(links):
    with VehicleProcess("--duration", "60", "--speedup", "2") as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        link.request_rates()
        out = RcOverrideOutput(link, OutputConfig(mode="rc_override", confirm_timeout_s=0.8))
        out.start()  # not armed: the servos stay at trim
        with pytest.raises(OutputError, match="SERVO_OUTPUT_RAW did not follow"):
            run_for(link, 3.0, lambda: out.send(Setpoint(0, command=ThrusterCommand(0, 0.6, 0.6))))


def test_guided_velocity_output_caps_turns_and_holds(links):
    with VehicleProcess("--duration", "60", "--speedup", "4") as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        link.request_rates()
        assert link.arm(True) and link.set_mode("GUIDED")
        out = make_output(link, OutputConfig(mode="guided_velocity"))
        out.start()
        assert isinstance(out, GuidedVelocityOutput) and out.wp_speed == pytest.approx(2.1, abs=1e-3)
        assert out.velocity((0.0, 5.0)) == pytest.approx((0.0, out.wp_speed))
        assert TYPE_MASK_VELOCITY == 3559
        run_for(link, 2.5, lambda: out.send(Setpoint(0, v_r=(0.0, 5.0))))  # 10 s simulated, course east
        st = link.own_state()
        assert abs(math.degrees(st.psi) - 90.0) < 15.0 and st.ve > 0.8
        assert st.speed_over_ground < out.wp_speed + 0.3
        out.neutral()
        assert link._wait_heartbeat_state(lambda hb: hb.mode == "HOLD", 3.0)


def test_attitude_target_output_steers_to_course(links):
    with VehicleProcess("--duration", "60", "--speedup", "4", "--heading", "0") as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        link.request_rates()
        assert link.arm(True) and link.set_mode("GUIDED")
        out = AttitudeTargetOutput(link, OutputConfig(mode="attitude_target", yaw_gain=0.8, max_yaw_rate_rps=0.4))
        out.start()
        thrust, rate = out.thrust_rate(Setpoint(0, u_c=1.0, psi_c=math.radians(-60), psi=0.0, psi_c_dot=0.0))
        assert thrust == pytest.approx(1.0 / out.wp_speed) and rate == pytest.approx(-0.4)

        def send():
            st = link.own_state()
            out.send(Setpoint(0, u_c=1.0, psi_c=math.radians(-60), psi=st.psi))

        run_for(link, 3.0, send)  # 12 s simulated
        st = link.own_state()
        assert abs(math.degrees(st.psi) + 60.0) < 15.0
        assert st.speed_over_ground == pytest.approx(1.0, abs=0.5)
        out.neutral()
        with pytest.raises(ValueError):
            out.send(Setpoint(0))


def test_mission_upload_download_helpers(links):
    with VehicleProcess("--duration", "60") as v:
        link = links(v.url())
        link.wait_heartbeat(5)
        link.poll(1.2)
        items = [waypoint(0, LAT0, LON0), waypoint(1, LAT0 + 0.0003, LON0), waypoint(2, LAT0 + 0.0003, LON0 + 0.0004)]
        assert link.upload_mission(items)
        got = link.download_mission()
        assert [(i.seq, i.x, i.y, i.command) for i in got] == [(i, it.x, it.y, 16) for i, it in enumerate(items)]
        ned = link.mission_waypoints_ned(got)
        assert len(ned) == 2 and ned[0][0] == pytest.approx(33.4, abs=0.5) and ned[1][1] == pytest.approx(22.3, abs=0.5)
        assert link.set_mode("AUTO") and link.mode == "AUTO"
