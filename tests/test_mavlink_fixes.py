"""In-process checks of the link and output fixes: poll(0) drains, rc_override confirms against recent
overrides, guided_velocity asks for HOLD once per stop. Loopback sockets and fakes, no vehicle process."""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from companion.core.types import ThrusterCommand  # noqa: E402
from companion.links.mavlink import MavlinkConfig, MavlinkLink  # noqa: E402
from companion.links.mavlink_out import (  # noqa: E402
    AttitudeTargetOutput,
    GuidedVelocityOutput,
    OutputConfig,
    OutputError,
    RcOverrideOutput,
    Setpoint,
)
from sitl.vehicle import free_udp_port  # noqa: E402

mav = mavutil.mavlink


def test_poll_zero_drains_without_blocking():
    port = free_udp_port()
    link = MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{port}", heartbeat_hz=0.001)).open()
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        selects = []
        real_select = link.conn.select
        link.conn.select = lambda timeout: selects.append(timeout) or real_select(timeout)
        # the heartbeat first: the link accepts nothing before the autopilot's heartbeat has locked it
        tx.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 0)
        for i in range(20):
            tx.mav.global_position_int_send(i, 599000000 + i, 107000000, 0, 0, 100, 0, 0, 0)
        time.sleep(0.05)  # let loopback deliver
        assert link.drain() == 21  # every waiting message, in one call
        assert link.last["GLOBAL_POSITION_INT"][1].time_boot_ms == 19
        assert link.heartbeat is not None and link.mode == "HOLD"
        assert link.poll(0.0) is None and link.drain() == 0  # nothing waiting: returns at once
        assert selects == []  # a zero timeout never sleeps on the socket
        tx.mav.global_position_int_send(99, 599000000, 107000000, 0, 0, 0, 0, 0, 0)
        got = link.poll(2.0, until=lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        assert got is not None and got.time_boot_ms == 99
        for i in range(5):
            tx.mav.global_position_int_send(100 + i, 599000000, 107000000, 0, 0, 0, 0, 0, 0)
        time.sleep(0.05)
        assert link.drain(max_messages=3) == 3 and link.drain() == 2  # bounded per call
    finally:
        tx.close()
        link.close()


class FakeMav:
    def __init__(self):
        self.srcSystem = 1
        self.sent: list[tuple] = []

    def __getattr__(self, name):
        if name.endswith("_send"):
            return lambda *a: self.sent.append((name[:-5], self.srcSystem, a))
        raise AttributeError(name)


class FakeLink:
    """What the outputs use of `MavlinkLink`: a clock, `last`, `mav`, the target ids, params."""

    def __init__(self, params=None):
        self.t = 0
        self.last: dict = {}
        self.mav = FakeMav()
        self.target_system, self.target_component = 1, 1
        self.time_boot_ms = 0
        self.cfg = SimpleNamespace(servo_hz=5.0)
        self.params = {"MAV_GCS_SYSID": 255, "RC_OVERRIDE_TIME": 3, "PILOT_STEER_TYPE": 1, "WP_SPEED": 2.0,
                       **(params or {})}

    request_mode = MavlinkLink.request_mode  # the real one: it only needs mav and the target ids

    def clock(self) -> int:
        return self.t

    def get_param(self, name, **kw):
        return self.params.get(name)

    def gcs_sysid(self) -> int:
        return int(self.params["MAV_GCS_SYSID"])

    def set_message_interval(self, name, hz):
        return True

    def servo_report(self, left: int, right: int) -> None:
        self.last["SERVO_OUTPUT_RAW"] = (self.t, SimpleNamespace(servo1_raw=left, servo3_raw=right))


def _rc(link, **kw) -> RcOverrideOutput:
    out = RcOverrideOutput(link, OutputConfig(mode="rc_override", **kw))
    out.start()
    return out


def test_rc_override_confirms_against_any_recent_override():
    link = FakeLink()
    out = _rc(link)
    for i, c in enumerate((0.5, 0.6, 0.7, 0.8)):  # the command moves between probe and report (SPAE)
        link.t = i * 100_000
        out.send(Setpoint(link.t, command=ThrusterCommand(link.t, c, -c)))
    assert out._probe[1:] == (1700, 1300)
    link.t = 350_000
    link.servo_report(out.pwm(0.6), out.pwm(-0.6))  # follows the second override, not the probe
    out.check()
    assert out.confirmed
    assert all(src == 255 for name, src, _a in link.mav.sent if name == "rc_channels_override")


def test_rc_override_not_confirmed_by_trim_or_foreign_or_stale_pwm():
    link = FakeLink()
    out = _rc(link, confirm_timeout_s=1.0)
    link.servo_report(1700, 1300)  # a report from before the probe does not count
    link.t = 1
    out.send(Setpoint(1, command=ThrusterCommand(1, 0.5, -0.5)))
    out.check()
    assert not out.confirmed
    link.t = 200_000
    link.servo_report(1500, 1500)  # trim: proves nothing (disarmed / wrong GCS id look the same)
    out.check()
    link.t = 400_000
    link.servo_report(1850, 1850)  # never sent
    out.check()
    assert not out.confirmed
    link.t = 1_200_000
    with pytest.raises(OutputError, match="did not follow"):
        out.check()


def test_rc_override_neutral_trims_and_release_zeroes():
    link = FakeLink()
    out = _rc(link)
    out.neutral(hold=False)
    out.neutral()
    out.release()
    chans = [a[2:] for name, _s, a in link.mav.sent if name == "rc_channels_override"]
    assert [(c[0], c[2]) for c in chans] == [(1500, 1500), (1500, 1500), (0, 0)]


def _holds(link) -> int:
    return sum(1 for name, _s, a in link.mav.sent if name == "command_long" and a[2] == mav.MAV_CMD_DO_SET_MODE)


def _zero_targets(link) -> int:
    return sum(1 for name, _s, a in link.mav.sent if name == "set_position_target_local_ned" and a[7:9] == (0.0, 0.0))


def test_guided_velocity_hold_once_per_stop():
    link = FakeLink()
    out = GuidedVelocityOutput(link, OutputConfig(mode="guided_velocity"))
    out.start()
    for _ in range(5):  # a neutral stream at the setpoint rate
        out.neutral()
    assert _zero_targets(link) == 5 and _holds(link) == 1
    out.send(Setpoint(0, v_r=(1.0, 0.0)))  # commanding again: the next stop asks for HOLD again
    out.neutral()
    out.neutral()
    assert _holds(link) == 2 and out.holds == 2
    out.send(Setpoint(0, v_r=(1.0, 0.0)))
    out.neutral(hold=False)  # a failsafe stop whose state machine requests HOLD itself
    assert _holds(link) == 2 and _zero_targets(link) == 8
    hold = next(a for name, _s, a in link.mav.sent if name == "command_long")
    assert hold[5] == 4  # param2: custom mode 4 = HOLD


def test_every_output_takes_the_hold_argument():
    link = FakeLink()
    out = AttitudeTargetOutput(link, OutputConfig(mode="attitude_target"))
    out.start()
    out.neutral(hold=False)
    out.neutral()
    assert [name for name, _s, _a in link.mav.sent] == ["set_attitude_target"] * 2
