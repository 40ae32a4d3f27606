"""`sitl vehicle --scenario`: the scenario's world behind the MAVLink server, stepped in-process.

The server is stepped by hand (no pacing) with a udpout endpoint to a pymavlink listener and an AIS UDP
socket, so these run in about a second: active traffic runs the core pipeline, own telemetry comes through
the sensor model at its rates with its noise, AIS_VESSEL and !AIVDM go out, the own route is the mission,
``wait_driven`` holds the world until armed and driven, and ``record`` writes the truth.
"""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl.runner import _ActiveBrain  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402
from sitl.truth_log import read_truth  # noqa: E402
from sitl.vehicle import ScenarioWorld, VehicleServer, free_udp_port  # noqa: E402

mav = mavutil.mavlink
ORIGIN = (59.9, 10.7, 0.0)


@pytest.fixture
def served():
    made = []

    def make(name, **kw):
        port, aport = free_udp_port(), free_udp_port()
        rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        ais = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ais.bind(("127.0.0.1", aport))
        ais.setblocking(False)
        sc = load_scenario(name)
        srv = VehicleServer(ScenarioWorld(sc, ORIGIN), [f"udpout:127.0.0.1:{port}"], dt=sc.dt_s,
                            ais_udp=[("127.0.0.1", aport)], out=lambda s: None, **kw)
        srv.open()
        made.append((srv, rx, ais))
        return sc, srv, rx, ais

    yield make
    for srv, rx, ais in made:
        srv.close()
        rx.close()
        ais.close()


def drain(rx) -> list:
    out = []
    while (m := rx.recv_match(blocking=False)) is not None:
        out.append(m)
    return out


def run(srv, seconds: float, rx, fn=None) -> list:
    msgs = []
    for _ in range(round(seconds / srv.dt)):
        if fn is not None:
            fn()
        srv.step()
        msgs += drain(rx)
    return msgs


def test_sensor_model_sets_telemetry_rate_and_noise(served):
    sc, srv, rx, _ais = served("sea_head_on_ship")  # GNSS 5 Hz sigma 0.5 m, ATTITUDE 25 Hz
    for mid in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE):
        srv.intervals[mid] = 0.01  # the client asks for 100 Hz: the sensor's rate decides
    truth, gpi = [], []
    for _ in range(round(4.0 / srv.dt)):
        srv.step()
        for m in drain(rx):
            if m.get_type() == "GLOBAL_POSITION_INT":
                gpi.append(m)
                truth.append(srv.world.truth())
    att = []
    msgs = run(srv, 2.0, rx)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert 18 <= len(gpi) <= 21  # 5 Hz over 4 s
    assert 45 <= len(att) <= 52  # 25 Hz over 2 s
    from companion.core.geometry import geodetic_to_ned

    err = np.array([np.subtract(geodetic_to_ned(m.lat / 1e7, m.lon / 1e7, ORIGIN), (s.x, s.y)) for m, s in
                    zip(gpi, truth, strict=True)])
    # noise (0.5 m) plus 0.2 s latency at 2 m/s north: not the truth, but close to it
    assert np.all(np.abs(err) < 3.0) and np.std(err[:, 1]) > 0.1
    assert np.mean(err[:, 0]) == pytest.approx(-0.4, abs=0.3)


def test_route_is_the_mission_and_traffic_goes_out_as_ais(served):
    sc, srv, rx, ais = served("sea_head_on_ship")
    nav = srv.ap.nav_items()
    assert [it.ned for it in nav] == [tuple(map(float, w)) for w in sc.route_waypoints()]
    msgs = run(srv, 8.0, rx)  # class A at 19 kn: every ~6 s, the first within the jitter
    vessels = [m for m in msgs if m.get_type() == "AIS_VESSEL"]
    assert vessels and {m.MMSI for m in vessels} == {257000001}
    assert vessels[0].COG == pytest.approx(18000, abs=300)
    data = b""
    while True:
        try:
            data += ais.recv(4096)
        except BlockingIOError:
            break
    text = data.decode()
    assert "!AIVDM" in text and "!AIVDO" not in text


def test_active_traffic_runs_the_core_pipeline(served):
    sc, srv, rx, _ais = served("fig13_active_four")
    vessels = srv.world.sim.traffic.vessels
    assert all(isinstance(v.decide, _ActiveBrain) for v in vessels)
    run(srv, 3.0, rx)
    assert all(v.decide.decision is not None for v in vessels)  # they decided (their own Pipeline)


def test_wait_driven_holds_the_world_then_records_the_truth(served, tmp_path):
    path = tmp_path / "truth.jsonl"
    sc, srv, rx, _ais = served("sea_head_on_ship", wait_driven=True, record=str(path))
    p0 = srv.world.boat.p.copy()
    msgs = run(srv, 2.0, rx)
    assert np.array_equal(srv.world.boat.p, p0) and srv.world_time == 0.0
    assert any(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs)  # telemetry flows while it waits
    srv.ap.arm(True)
    run(srv, 1.0, rx)
    assert not srv.started  # armed but not driven
    chans = [1700, 65535, 1700] + [65535] * 5 + [0] * 10
    t_drive = srv.t
    run(srv, 3.0, rx, fn=lambda: srv.ap.rc_override(255, chans, srv.t))
    assert srv.started and srv.world_t0 == pytest.approx(t_drive, abs=srv.dt)
    assert srv.world_time == pytest.approx(3.0, abs=srv.dt)
    srv.close()
    header, t0_ap, rows = read_truth(path)
    assert header["scenario"] == sc.name and header["targets"][0]["id"] == 257000001
    assert t0_ap == pytest.approx(t_drive, abs=srv.dt)
    assert [r["t"] for r in rows] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    assert rows[0]["own"][:2] == [0.0, 0.0] and rows[0]["tgt"][0][:2] == [1500.0, 0.0]
    assert rows[-1]["tgt"][0][0] == pytest.approx(1500.0 - 10.0 * 3.0, abs=0.2)  # ship at 10 m/s from t0
    assert rows[-1]["own"][0] > 2.0 and rows[-1]["cmd"] == [pytest.approx(0.5), pytest.approx(0.5)]  # driven


def test_broadcast_messages_are_routed_between_clients():
    """A ground station on one endpoint sees the companion's STATUSTEXT sent on another, as ArduPilot routes."""
    from companion.config import load_boat
    from sitl.vehicle import BoatWorld

    p1, p2 = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p1}", source_system=255)
    comp = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p2}", source_system=1, source_component=191)
    srv = VehicleServer(BoatWorld(load_boat("otter"), ORIGIN), [f"udpout:127.0.0.1:{p1}", f"udpout:127.0.0.1:{p2}"],
                        out=lambda s: None)
    srv.open()
    try:
        run(srv, 1.2, comp)  # heartbeats reach both: the companion's socket learns the vehicle's address
        drain(gcs)
        comp.mav.statustext_send(6, b"companion active: hello")
        comp.mav.param_request_read_send(1, 1, b"WP_SPEED", -1)  # targeted at the vehicle: not forwarded
        got = []
        for _ in range(20):
            srv.step()
            got += drain(gcs)
        texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
        assert "companion active: hello" in texts
        assert not any(m.get_type() == "PARAM_REQUEST_READ" for m in got)
    finally:
        srv.close()
        gcs.close()
        comp.close()
