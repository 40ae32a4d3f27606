"""MAVLink link hygiene (issue 10, findings 1, 2, 5, 8 and the per-poll budget), with real processes and sockets.

- A flood of 1-byte datagrams from 2,000 source addresses: the daemon's loop keeps its rate (its own ``--stats``)
  and nothing is sent to any of them (udpin locks onto the autopilot's address).
- 1,000 garbage datagrams a second from another address: no heartbeat failsafe (per-address parsing).
- A spoofed autopilot (sysid 1 / compid 1 from another address) and a second system forwarded by the vehicle
  (sysid 255): neither toggles the operator switch nor latches a pilot takeover (sysid filter before storing).
- A second process on the daemon's port is refused with one line (no SO_REUSEADDR).
- `sitl vehicle` takes arm / mode commands only from its own and the GCS sysid.
"""

from __future__ import annotations

import errno
import json
import os
import random
import resource
import select
import socket
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from link_procs import daemon, daemon_config, free_udp_port, rejected_in_all, vehicle  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from companion.links.mavlink import MavlinkConfig, MavlinkError, MavlinkLink  # noqa: E402

mav = mavutil.mavlink
pytestmark = pytest.mark.interop


def _wait_active(d, v, timeout: float = 40.0) -> None:
    hit = d.wait_for(lambda line: "state=active" in line, timeout)
    assert hit is not None, f"daemon never active\n--- daemon\n{d.text()[-4000:]}\n--- vehicle\n{v.text()[-2000:]}"


def _failsafe_lines(d) -> list[str]:
    return [line for _t, _s, line in d.snapshot() if "-> failsafe" in line or "-> disabled" in line
            or "-> pilot" in line]


def _sockets(n: int) -> list[socket.socket]:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < n + 200:
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, n + 500), hard))
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


def _flood_run(tmp_path, n_addresses: int):
    """vehicle + daemon for 14 s of daemon time; with ``n_addresses``, 3 one-byte datagrams from each of that many
    source ports in ~1.5 s once the daemon is active. (stats, rejected, datagrams sent, datagrams received back,
    the daemon's process)."""
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    v = vehicle(tmp_path, [port])
    d = daemon(tmp_path, daemon_config(tmp_path, port), "--duration", "14", "--stats", str(stats))
    socks = []
    sent = got = 0
    try:
        _wait_active(d, v)
        socks = _sockets(n_addresses) if n_addresses else []
        for _round in range(3 if socks else 0):  # 6,000 one-byte datagrams from 2,000 distinct ports in ~1.5 s
            for s in socks:
                try:
                    s.sendto(b"\x00", ("127.0.0.1", port))
                    sent += 1
                except BlockingIOError:
                    time.sleep(0.001)
            time.sleep(0.5)
        time.sleep(2.0)  # the daemon keeps sending (setpoints 10 Hz, heartbeat 1 Hz): to whom?
        for s in socks:
            while True:
                try:
                    s.recvfrom(65535)
                    got += 1
                except BlockingIOError:
                    break
        assert d.p.wait(40) == 0, d.text()[-4000:]
    finally:
        for s in socks:
            s.close()
        d.stop()
        v.stop()
    return json.loads(stats.read_text()), rejected_in_all(d), sent, got, d


def test_flood_from_many_addresses_keeps_the_loop_and_gets_nothing(tmp_path):
    # the same daemon and vehicle without a flood first: a shared 2-core machine can hold the loop below 100 Hz
    # with no flood at all, so the flooded rate is judged against it (old code: 64 Hz against ~99)
    (tmp_path / "calm").mkdir()
    calm = _flood_run(tmp_path / "calm", 0)[0]
    st, rej, sent, got, d = _flood_run(tmp_path, 2000)
    print(f"flood: loop {st['loop_hz']:.1f} Hz (without the flood {calm['loop_hz']:.1f} Hz) over {st['run_s']:.1f} s, "
          f"overruns {st['overruns']}, max tick {st['max_tick_ms']:.1f} ms; sent {sent}, rejected {rej}; "
          f"datagrams to the flooders {got}")
    assert got == 0, f"the daemon sent {got} datagrams to flooding addresses"
    # every flooding datagram is accounted for: read and dropped by the lock, or dropped by the kernel when the
    # socket buffer was full (the split depends on scheduling: 956 / 5,046 and 2,134 / 3,867 were seen)
    assert rej.get("mavlink.other_address", 0) >= 100, rej
    assert rej.get("mavlink.other_address", 0) + rej.get("mavlink.kernel_drop", 0) >= sent, (sent, rej)
    assert st["loop_hz"] >= 0.95 * min(calm["loop_hz"], 100.0), (st, calm["loop_hz"])
    assert not _failsafe_lines(d), _failsafe_lines(d)


def test_garbage_from_another_address_causes_no_heartbeat_failsafe(tmp_path):
    port = free_udp_port()
    v = vehicle(tmp_path, [port])
    d = daemon(tmp_path, daemon_config(tmp_path, port))
    rng = random.Random(10)
    g = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _wait_active(d, v)
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < 6.0:  # 1,000 datagrams a second for 6 s (heartbeat timeout: 3 s)
            for _ in range(10):
                body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))
                # half of them open a MAVLink 2 frame of the longest length: a shared parser waits for it
                g.sendto((b"\xfd\xff" + body) if n % 2 == 0 else body, ("127.0.0.1", port))
                n += 1
            time.sleep(max(0.0, t0 + n / 1000.0 - time.monotonic()))
        time.sleep(1.0)
        assert d.p.poll() is None, d.text()[-4000:]
        lines = _failsafe_lines(d)
        rc = d.stop()
    finally:
        g.close()
        d.stop()
        v.stop()
    rej = rejected_in_all(d)
    print(f"garbage: {n} datagrams in {time.monotonic() - t0:.1f} s; rejected {rej}")
    assert not lines, "\n".join(lines)
    assert rc == 0, d.text()[-3000:]
    assert rej.get("mavlink.other_address", 0) >= n // 2, rej


def test_spoofed_systems_cannot_toggle_the_switch_or_latch_a_takeover(tmp_path):
    """Operator switch RC8 (on: the vehicle's radio reads 1900). Spoofer A: another address, posing as the
    autopilot (sysid 1 / compid 1): HEARTBEAT in HOLD and RC_CHANNELS with RC8 off. Spoofer B: the GCS sysid
    (255) on the vehicle's second endpoint; the vehicle forwards its RC_CHANNELS (no target) to the daemon."""
    port, gport = free_udp_port(), free_udp_port()
    v = vehicle(tmp_path, [port, gport], "--rc", "8=1900")
    d = daemon(tmp_path, daemon_config(tmp_path, port, operator_channel=8))
    a = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    b = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", source_system=255, source_component=1)
    try:
        _wait_active(d, v)
        assert b.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None  # b knows the vehicle
        rc_off = [1500, 1500, 1500, 1500, 1500, 1500, 1500, 1000] + [0] * 10
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0:
            a.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                 mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 4, 4)
            a.mav.rc_channels_send(0, 18, *rc_off, 255)
            b.mav.rc_channels_send(0, 18, *rc_off, 255)
            while b.recv_match(blocking=False) is not None:
                pass
            time.sleep(0.05)
        time.sleep(0.5)
        lines = _failsafe_lines(d)
        still = d.wait_for(lambda line: "state=active" in line and "t=" in line, 3.0)
        d.stop()
    finally:
        a.close()
        b.close()
        d.stop()
        v.stop()
    rej = rejected_in_all(d)
    print(f"spoof: rejected {rej}")
    assert not lines, "\n".join(lines)
    assert still is not None
    assert rej.get("mavlink.other_address", 0) >= 40, rej  # spoofer A
    assert rej.get("mavlink.other_sysid", 0) >= 40, rej  # spoofer B, forwarded by the vehicle


def test_link_filters_every_message_by_sysid_before_storing_it():
    """In-process: the autopilot's own address, frames from sysid 7 and from compid 2 are counted, not stored."""
    port = free_udp_port()
    link = MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{port}", heartbeat_hz=0.001)).open()
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        tx.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 10, 4)
        for sysid, compid in ((7, 1), (1, 2)):
            tx.mav.srcSystem, tx.mav.srcComponent = sysid, compid
            tx.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4)  # HOLD
            tx.mav.rc_channels_send(0, 18, *([1000] * 18), 255)
            tx.mav.servo_output_raw_send(0, 0, *([1900] * 8))
            tx.mav.mission_current_send(5)
            tx.mav.command_ack_send(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED)
        time.sleep(0.1)
        assert link.poll(0.3, until=lambda m: m.get_type() == "COMMAND_ACK") is None  # no waiter sees them
        assert link.heartbeat is not None and link.heartbeat.mode == "AUTO" and link.heartbeat.sysid == 1
        assert set(link.last) == {"HEARTBEAT"}, sorted(link.last)
        assert link.rejected["mavlink.other_sysid"] == 10, link.rejected
    finally:
        tx.close()
        link.close()


def test_poll_budget_leaves_the_rest_in_the_socket():
    port = free_udp_port()
    link = MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{port}", heartbeat_hz=0.001,
                                     poll_max_datagrams=50, poll_budget_ms=10_000.0)).open()
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 10, 4)
        time.sleep(0.05)
        assert link.drain() == 1 and link.peer_address[1] == tx.port.getsockname()[1]
        for i in range(120):
            tx.mav.global_position_int_send(i, 599000000, 107000000, 0, 0, 0, 0, 0, 0)
        for _ in range(30):
            other.sendto(b"\xfd\x09junk", ("127.0.0.1", port))
        time.sleep(0.1)
        assert link.drain() == 50 and link.rejected["mavlink.budget"] == 1
        assert link.drain() == 50 and link.rejected["mavlink.budget"] == 2
        n = link.drain()  # 20 positions + 30 dropped datagrams: exactly the budget, nothing left waiting
        assert n == 20 and link.rejected["mavlink.other_address"] == 30 and link.rejected["mavlink.budget"] == 2
        assert link.drain() == 0 and link.last["GLOBAL_POSITION_INT"][1].time_boot_ms == 119
    finally:
        other.close()
        tx.close()
        link.close()


def test_second_process_on_the_port_is_refused_with_one_line(tmp_path):
    port = free_udp_port()
    link = MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{port}")).open()
    try:
        # a pymavlink program (SO_REUSEADDR) cannot take the daemon's datagrams
        with pytest.raises(OSError) as exc:
            mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        assert exc.value.errno == errno.EADDRINUSE
        # a second daemon with the same config: refused before it opens anything (the environment check of
        # companion run): one line naming the key and the port, exit 2, no traceback
        d = daemon(tmp_path, daemon_config(tmp_path, port))
        rc = d.p.wait(60)
        d.stop()
    finally:
        link.close()
    err = [line for _t, s, line in d.snapshot() if s == "err"]
    assert rc == 2, d.text()
    (line,) = [ln for ln in err if ln.strip()]
    assert "mavlink.connection" in line and f"127.0.0.1:{port}" in line and "in use" in line, line
    assert "Traceback" not in d.text()


def test_vehicle_takes_commands_only_from_its_own_and_the_gcs_sysid(tmp_path):
    p200, p255 = free_udp_port(), free_udp_port()
    v = vehicle(tmp_path, [p200, p255])
    c200 = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p200}", source_system=200, source_component=190)
    c255 = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p255}", source_system=255, source_component=190)
    try:
        for c in (c200, c255):
            assert c.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None, v.text()

        def arm_ack(c, arm):
            c.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1 if arm else 0, 0, 0, 0, 0, 0, 0)
            return c.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5)

        assert arm_ack(c200, True) is None  # dropped, as ArduPilot with sysid enforcement
        c200.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
        time.sleep(1.0)
        st = v.states()[-1]
        assert st["armed"] is False and st["mode"] != "GUIDED", st
        ack = arm_ack(c255, True)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        time.sleep(1.0)
        assert v.states()[-1]["armed"] is True
        v.stop()
    finally:
        c200.close()
        c255.close()
        v.stop()
    stopped = next(line for _t, _s, line in v.snapshot() if "sitl vehicle: stopped" in line)
    assert "other_sysid" in stopped, stopped


def test_listening_on_all_interfaces_warns_unless_signed(tmp_path, caplog):
    key = tmp_path / "key"
    key.write_bytes(bytes(32))
    key.chmod(0o600)
    for signing, warned in ((None, True), (str(key), False)):
        caplog.clear()
        with caplog.at_level("WARNING", logger="companion.mavlink"):
            link = MavlinkLink(MavlinkConfig(connection=f"udpin:0.0.0.0:{free_udp_port('0.0.0.0')}",
                                             signing_key_file=signing)).open()
            link.close()
        assert any("all interfaces" in r.getMessage() for r in caplog.records) is warned, caplog.text
    with pytest.raises(MavlinkError, match="expected udpin:HOST:PORT"):
        MavlinkLink(MavlinkConfig(connection="udpin:127.0.0.1:99999")).open()
    with pytest.raises(MavlinkError, match="cannot listen on no-such-host.invalid"):
        MavlinkLink(MavlinkConfig(connection="udpin:no-such-host.invalid:14551")).open()


def test_relock_onto_a_new_address_only_after_the_silence():
    port = free_udp_port()
    link = MavlinkLink(MavlinkConfig(connection=f"udpin:127.0.0.1:{port}", heartbeat_hz=0.001,
                                     relock_silence_s=0.5)).open()
    a = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    b = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)

    def hb(c):
        c.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 10, 4)

    def got(c):  # datagrams waiting for c
        n = 0
        while select.select([c.port], [], [], 0)[0]:
            c.port.recv(65535)
            n += 1
        return n

    try:
        hb(a)
        time.sleep(0.05)
        link.drain()
        a_port = link.peer_address[1]
        hb(b)  # the autopilot is alive: b is another sender, whatever it says
        time.sleep(0.05)
        link.drain()
        assert link.peer_address[1] == a_port and link.rejected["mavlink.other_address"] == 1
        link.send_heartbeat()
        time.sleep(0.05)
        assert got(a) == 1 and got(b) == 0
        time.sleep(0.6)  # a silent for longer than relock_silence_s
        hb(b)
        time.sleep(0.05)
        link.drain()
        assert link.peer_address[1] == b.port.getsockname()[1] != a_port
        link.send_heartbeat()
        time.sleep(0.05)
        assert got(a) == 0 and got(b) == 1
    finally:
        a.close()
        b.close()
        link.close()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
