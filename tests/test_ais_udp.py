"""AIS over a real UDP socket on loopback, fed by a separate process; the serial source's optional import."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import pytest

from companion.links.ais import (
    AISConfig,
    AISDecoder,
    AISLink,
    AISLinkError,
    AISSerialSource,
    AISUdpSource,
    open_ais_link,
)
from sitl.ais_encode import position_report_sentences, static_report_sentences

pytestmark = pytest.mark.interop

ORIGIN = (59.90, 10.70, 0.0)

SENDER = r"""
import json, socket, sys
port, datagrams = int(sys.argv[1]), json.loads(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for d in datagrams:
    s.sendto(d.encode("latin-1"), ("127.0.0.1", port))
s.close()
"""


def send_from_other_process(port: int, datagrams: list[str]) -> None:
    subprocess.run([sys.executable, "-c", SENDER, str(port), json.dumps(datagrams)], check=True, timeout=20)


def poll_until(link, n: int, timeout_s: float = 5.0) -> list:
    out: list = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += link.poll(time.monotonic_ns() // 1000)
        time.sleep(0.005)
    return out


def test_udp_datagrams_from_another_process_become_reports():
    static = static_report_sentences(257000001, "FERRY", 30, 10, 4, 4)  # two fragments
    pos1 = position_report_sentences(257000001, 59.91, 10.71, 6.0, math.radians(90), math.radians(90), 0)
    pos2 = position_report_sentences(257000002, 59.89, 10.69, 2.0, math.radians(0), math.nan, 7, msg_type=18)
    datagrams = [
        "\r\n".join(static) + "\r\n",  # several sentences in one datagram, CRLF separated
        pos1[0],  # no line ending at all
        "garbage\r\n" + pos2[0] + "\n",
        "\xff\xfe\x00binary",
    ]
    with AISLink(AISUdpSource("127.0.0.1", 0), AISDecoder(origin=ORIGIN)) as link:
        port = link.source.port
        assert port > 0 and link.poll(0) == []
        send_from_other_process(port, datagrams)
        reports = poll_until(link, 2)
        time.sleep(0.05)
        reports += link.poll(time.monotonic_ns() // 1000)
    assert link.source.closed
    by_id = {r.target_id: r for r in reports}
    assert sorted(by_id) == [257000001, 257000002]
    ferry = by_id[257000001]
    assert ferry.radius == pytest.approx(0.5 * math.hypot(40, 8)) and ferry.nav_status == 0
    assert ferry.ve == pytest.approx(6.0, abs=0.03) and ferry.vn == pytest.approx(0.0, abs=1e-9)
    assert by_id[257000002].nav_status == 15 and math.isnan(by_id[257000002].heading)
    assert link.stats["garbage"] == 2
    assert link.source.stats["datagrams"] == 4


def test_udp_source_lifecycle_and_errors():
    src = AISUdpSource(port=0)
    assert not src.closed and "AISUdpSource" in repr(src)
    with pytest.raises(AISLinkError, match="cannot bind"):
        AISUdpSource("127.0.0.1", src.port)  # the port is taken: a clear error, not a shared port
    src.close()
    src.close()  # idempotent
    with pytest.raises(AISLinkError, match="closed"):
        src.poll(0)


def test_open_ais_link_from_config():
    cfg = AISConfig.from_table({"udp_port": 0, "own_mmsi": 257999999})
    with open_ais_link(cfg, ORIGIN) as link:
        assert isinstance(link.source, AISUdpSource) and link.decoder.own_mmsi == 257999999
    with pytest.raises(AISLinkError, match="serial_device"):
        open_ais_link(AISConfig.from_table({"source": "serial"}))


def test_serial_without_pyserial_is_a_clear_error(monkeypatch):
    # pyserial is a dependency; hide it to check the message a broken install gets.
    monkeypatch.setitem(sys.modules, "serial", None)
    with pytest.raises(AISLinkError, match="pyserial"):
        AISSerialSource("/dev/ttyUSB0")


def test_serial_loopback_partial_lines():
    line = position_report_sentences(257000003, 59.9, 10.7, 1.0, 0.0, 0.0)[0]
    with AISSerialSource("loop://", 38400) as src:
        src._port.write(line[:10].encode())
        assert src.poll(0) == []
        src._port.write((line[10:] + "\r\n").encode())
        assert src.poll(1) == [line]
