"""Bounded AIS work per poll (finding 3 of issue 10): 65 kB datagrams packed with short lines, over a real
UDP socket, fed by another process. One poll decodes at most ``max_lines_per_poll`` lines and stops at its
time budget; the rest is carried over in a bounded backlog, and what does not fit is dropped and counted."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from companion.links.ais import AISConfig, AISDecoder, AISLink, AISUdpSource, open_ais_link
from sitl.ais_encode import position_report_sentences

pytestmark = pytest.mark.interop

ORIGIN = (59.90, 10.70, 0.0)

SENDER = r"""
import socket, sys
port, n, line = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3].encode()
blob = (line + b"\n") * (65000 // (len(line) + 1))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
for _ in range(n):
    s.sendto(blob, ("127.0.0.1", port))
s.close()
"""


def send_packed(port: int, n: int, line: str = "!") -> None:
    subprocess.run([sys.executable, "-c", SENDER, str(port), str(n), line], check=True, timeout=30)


def wait_readable(link: AISLink, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while link.source.stats["datagrams"] == 0 and not link.backlog and time.monotonic() < deadline:
        link.poll(0)
        time.sleep(0.01)


def decoded(dec: AISDecoder) -> int:
    return sum(dec.stats.values()) - dec.stats["budget"] + sum(dec.accepted.values())


def test_packed_datagrams_cost_a_bounded_number_of_lines_per_poll():
    """Two 65 kB datagrams of 2-byte lines are 65,000 lines: one poll must not decode them all (main did:
    ~280 ms a datagram). With the default budget a poll decodes <= 500 lines, the backlog stays bounded,
    the overflow is counted as nmea.budget, and a real report sent after the flood still gets through."""
    dec = AISDecoder(origin=ORIGIN)
    with AISLink(AISUdpSource("127.0.0.1", 0), dec) as link:
        send_packed(link.source.port, 2)
        got = []
        first = None
        deadline = time.monotonic() + 5.0
        while first is None and time.monotonic() < deadline:
            got += link.poll(1_000_000)
            if decoded(dec):
                first = decoded(dec)
            time.sleep(0.01)
        assert first is not None and 0 < first <= 500
        assert link.backlog <= 5000
        assert link.rejected["nmea.budget"] > 0 and link.dropped["budget"] == link.rejected["nmea.budget"]
        # the flood drains within a bounded number of polls (<= 5000 lines left, >= 4 lines a poll), then real
        # traffic flows again
        for _ in range(1250):
            if not link.backlog:
                break
            link.poll(2_000_000)
        assert link.backlog == 0
        sock_port = link.source.port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(position_report_sentences(257000009, 59.91, 10.71, 3.0, 0.0, 0.0)[0].encode(),
                     ("127.0.0.1", sock_port))
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            got += link.poll(3_000_000)
            time.sleep(0.01)
        assert [r.target_id for r in got] == [257000009]
        assert link.rejected["nmea.empty"] + link.rejected["nmea.garbage"] > 0


def test_time_budget_stops_a_poll_and_carries_the_rest_over():
    """A slow decode (a clock that advances 50 µs a call) stops at poll_budget_us; nothing is lost."""
    t = [0]

    def clock():
        t[0] += 50
        return t[0]

    cfg = AISConfig(poll_budget_ms=1.0, max_lines_per_poll=500, max_backlog_lines=5000)
    src = AISUdpSource("127.0.0.1", 0)
    link = AISLink.from_config(src, cfg, ORIGIN)
    link.clock_us = clock
    with link:
        send_packed(src.port, 1, "$GPGGA,1")  # ~7,200 lines of another sentence: not_ais each
        wait_readable(link)
        first = link.decoder.stats["not_ais"]
        assert 0 < first < 200 and link.polls_over_budget == 1  # 1 ms of 50 µs clock calls, checked every 4
        n = 1
        while link.backlog and n < 1000:
            link.poll(1)
            n += 1
        total = link.decoder.stats["not_ais"] + link.dropped["budget"]
        assert total == 65000 // 9 and link.dropped["budget"] > 0  # every line decoded or counted dropped


def test_budget_settings_come_from_the_config():
    cfg = AISConfig(udp_port=0, max_lines_per_poll=7, poll_budget_ms=0.5, max_backlog_lines=100,
                    max_bytes_per_poll=1000)
    with open_ais_link(cfg, ORIGIN) as link:
        assert (link.max_lines_per_poll, link.poll_budget_us, link.max_backlog_lines) == (7, 500, 100)
        assert link.source.max_bytes == 1000
        send_packed(link.source.port, 1)
        wait_readable(link)
        assert decoded(link.decoder) <= 7 and link.backlog <= 100


def test_link_counters_by_reason_prefixed_nmea_and_ais():
    """``AISLink.rejected``: nmea.* for lines (checksum, framing, budget), ais.* for messages (rate limit, no
    position), as the daemon's health output reads them."""
    pos = position_report_sentences(257000010, 59.91, 10.71, 3.0, 0.0, 0.0)[0]
    other = position_report_sentences(257000012, 59.91, 10.71, 3.0, 0.0, 0.0)[0]
    bad_ck = other[:-2] + ("00" if not other.endswith("00") else "11")
    no_pos = position_report_sentences(257000011, 0.0, 0.0, 3.0, 0.0, 0.0)[0]
    with open_ais_link(AISConfig(udp_port=0), ORIGIN) as link:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for line in (pos, pos, bad_ck, "garbage", no_pos):
                s.sendto(line.encode(), ("127.0.0.1", link.source.port))
        got, deadline = [], time.monotonic() + 5.0
        while link.source.stats["datagrams"] < 5 and time.monotonic() < deadline:
            got += link.poll(1_000_000)
            time.sleep(0.01)
        got += link.poll(1_000_000)
    assert [r.target_id for r in got] == [257000010, 257000011]  # lat/lon 0/0 is a real position in NMEA
    assert link.rejected == {"ais.rate_limited": 1, "nmea.bad_checksum": 1, "nmea.garbage": 1}
    # (a corrupted line of an MMSI within its rate-limit interval counts as rate_limited: dropped before its
    # checksum is computed, see AISDecoder._fast_check)
