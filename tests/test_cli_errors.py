"""Every bad argument, configuration or environment is ONE line on stderr, exit code 2, no traceback.

Each case runs the real console command (`python -m companion.cli` / `python -m sitl.cli`) in a subprocess
with the inherited PYTHONPATH; ports are free ports on 127.0.0.1, held by this test where a case needs one
busy. Also: `companion.links.endpoints.parse_endpoint`, the one connection-string parser.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from companion.config import CONFIG_DIR
from companion.links.endpoints import EndpointError, check_listen_port, parse_endpoint
from sitl.vehicle import free_udp_port

ROVER = (CONFIG_DIR / "rover.toml").read_text()


def _config(tmp: Path, name: str = "run.toml", *, connection: str | None = None, ais_port: int | None = None,
            ais_host: str = "127.0.0.1") -> Path:
    """rover.toml with our own connection string / AIS port (free ports unless given)."""
    text, n = re.subn(r'(?m)^connection = "[^"]*"', f'connection = "{connection or f"udpin:127.0.0.1:{free_udp_port()}"}"',
                      ROVER)
    assert n == 1, "rover.toml's [mavlink] connection line moved"
    text = re.sub(r'(?m)^udp_host = .*$', f'udp_host = "{ais_host}"', text)
    text = re.sub(r'(?m)^udp_port = .*$', f"udp_port = {ais_port if ais_port is not None else free_udp_port()}",
                  text)
    p = tmp / name
    p.write_text(text)
    return p


def _run(*argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ), stdin=subprocess.DEVNULL)


def _assert_one_line(res: subprocess.CompletedProcess, *words: str) -> str:
    err = res.stderr
    assert "Traceback" not in err, err[-3000:]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert res.returncode == 2, (res.returncode, err[-3000:])
    assert len(lines) == 1, err[-3000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture
def files(tmp_path):
    d = tmp_path / "a_directory.toml"
    d.mkdir()
    bad_utf8 = tmp_path / "latin1.toml"
    bad_utf8.write_bytes(b'name = "K\xf8benhavn"\n')
    bad_scenario = tmp_path / "bad_scenario.toml"
    bad_scenario.write_text("name = 3\n")
    return {"dir": str(d), "utf8": str(bad_utf8), "scenario": str(bad_scenario), "tmp": tmp_path}


CR = ("-m", "companion.cli", "run", "--config")
SIM = ("-m", "companion.cli", "sim")
VEH = ("-m", "sitl.cli", "vehicle", "--duration", "0.1")

# (id, argv builder, words the one line must contain)
CASES = [
    ("run-config-dir", lambda f: (*CR, f["dir"], "--check"), ("a_directory.toml", "directory")),
    ("run-config-not-utf8", lambda f: (*CR, f["utf8"], "--check"), ("latin1.toml", "UTF-8")),
    ("run-check-bad-connection", lambda f: (*CR, str(_config(f["tmp"], connection="bogus:1")), "--check"),
     ("mavlink.connection", "bogus:1")),
    ("run-check-bad-port", lambda f: (*CR, str(_config(f["tmp"], connection="udpin:127.0.0.1:99999")), "--check"),
     ("mavlink.connection", "99999")),
    ("run-check-bad-host", lambda f: (*CR, str(_config(f["tmp"], connection="udpout:no-such-host.invalid:14550")),
                                      "--check"), ("mavlink.connection", "no-such-host.invalid")),
    ("run-check-bad-ais-host", lambda f: (*CR, str(_config(f["tmp"], ais_host="not a host")), "--check"),
     ("ais.udp_host",)),
    ("run-missing-serial", lambda f: (*CR, str(_config(f["tmp"], connection="/dev/ttyNO-SUCH-DEVICE")),
                                      "--duration", "1"), ("/dev/ttyNO-SUCH-DEVICE", "does not exist")),
    ("run-time-scale-nan", lambda f: (*CR, str(_config(f["tmp"])), "--time-scale", "nan", "--duration", "1"),
     ("--time-scale", "nan")),
    ("run-time-scale-zero", lambda f: (*CR, str(_config(f["tmp"])), "--time-scale", "0", "--duration", "1"),
     ("--time-scale",)),
    ("run-duration-negative", lambda f: (*CR, str(_config(f["tmp"])), "--duration", "-1"), ("--duration",)),
    ("run-stats-into-directory", lambda f: (*CR, str(_config(f["tmp"])), "--duration", "1", "--stats", f["dir"]),
     ("a_directory.toml",)),
    ("sim-scenario-dir", lambda f: (*SIM, f["dir"]), ("a_directory.toml", "directory")),
    ("sim-scenario-not-utf8", lambda f: (*SIM, f["utf8"]), ("latin1.toml", "UTF-8")),
    ("sim-speedup-zero", lambda f: (*SIM, "fig08_head_on", "--over-mavlink", "--speedup", "0"), ("--speedup",)),
    ("sim-speedup-nan", lambda f: (*SIM, "fig08_head_on", "--over-mavlink", "--speedup", "nan"), ("--speedup",)),
    ("sim-duration-nan", lambda f: (*SIM, "fig08_head_on", "--duration", "nan"), ("--duration",)),
    ("sim-duration-negative", lambda f: (*SIM, "fig08_head_on", "--duration", "-5"), ("--duration",)),
    ("table2-duration-nan", lambda f: ("-m", "companion.cli", "table2", "--duration", "nan"), ("--duration",)),
    ("bench-sizes-negative", lambda f: ("-m", "companion.cli", "bench", "--sizes", "-1"), ("--sizes",)),
    ("companion-unknown-command", lambda f: ("-m", "companion.cli", "bogus"), ("bogus",)),
    ("vehicle-bad-scenario", lambda f: (*VEH, "--scenario", f["scenario"]), ("bad_scenario.toml", "name")),
    ("vehicle-scenario-dir", lambda f: (*VEH, "--scenario", f["dir"]), ("a_directory.toml",)),
    ("vehicle-missing-scenario", lambda f: (*VEH, "--scenario", "no_such_scenario"), ("no_such_scenario",)),
    ("vehicle-rc-not-a-number", lambda f: (*VEH, "--rc", "8=abc"), ("--rc", "8=abc")),
    ("vehicle-rc-bad-channel", lambda f: (*VEH, "--rc", "99=1500"), ("--rc", "99=1500")),
    ("vehicle-out-bogus", lambda f: (*VEH, "--out", "bogus:1"), ("--out", "bogus:1")),
    ("vehicle-out-bad-port", lambda f: (*VEH, "--out", "udpin:127.0.0.1:99999"), ("--out", "99999")),
    ("vehicle-speedup-zero", lambda f: (*VEH, "--speedup", "0"), ("--speedup",)),
    ("vehicle-speedup-nan", lambda f: (*VEH, "--speedup", "nan"), ("--speedup", "nan")),
    ("vehicle-dt-nan", lambda f: (*VEH, "--dt", "nan"), ("--dt",)),
    ("vehicle-lat-nan", lambda f: (*VEH, "--lat", "nan"), ("--lat",)),
    ("vehicle-heading-inf", lambda f: (*VEH, "--heading", "inf"), ("--heading",)),
    ("vehicle-vessel-short", lambda f: (*VEH, "--vessel", "1:2"), ("--vessel",)),
    ("vehicle-vessel-not-a-number", lambda f: (*VEH, "--vessel", "1:2:3:x:5"), ("--vessel",)),
    ("vehicle-ais-udp-bad-port", lambda f: (*VEH, "--ais-udp", "127.0.0.1:abc"), ("--ais-udp",)),
    ("vehicle-boat-dir", lambda f: (*VEH, "--boat", f["dir"]), ("a_directory.toml",)),
    ("vehicle-record-into-directory", lambda f: (*VEH, "--scenario", "fig08_head_on", "--record", f["dir"]),
     ("a_directory.toml",)),
    ("profile-missing-boat", lambda f: ("-m", "sitl.cli", "profile", "no_such_boat"), ("no_such_boat",)),
    ("profile-seconds-nan", lambda f: ("-m", "sitl.cli", "profile", "otter", "--seconds", "nan"), ("--seconds",)),
    ("profile-seconds-zero", lambda f: ("-m", "sitl.cli", "profile", "otter", "--seconds", "0"), ("--seconds",)),
]


@pytest.mark.parametrize("name,argv,words", CASES, ids=[c[0] for c in CASES])
def test_one_line_exit_2(files, name, argv, words):
    _assert_one_line(_run(*argv(files)), *words)


def _busy_udp() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def test_run_busy_ais_port_is_one_line(tmp_path):
    """`companion run` with its AIS UDP port held by another socket: one line naming ais.udp_port."""
    s, port = _busy_udp()
    with s:
        res = _run(*CR, str(_config(tmp_path, ais_port=port)), "--duration", "1")
    _assert_one_line(res, "ais.udp_port", str(port), "in use")


def test_check_busy_mavlink_port_is_one_line(tmp_path):
    """`--check` binds the udpin MAVLink port (no SO_REUSEADDR): a held port is reported, not accepted."""
    s, port = _busy_udp()
    with s:
        res = _run(*CR, str(_config(tmp_path, connection=f"udpin:127.0.0.1:{port}")), "--check")
    _assert_one_line(res, "mavlink.connection", str(port), "in use")


def test_vehicle_busy_out_port_is_one_line():
    s, port = _busy_udp()
    with s:
        res = _run(*VEH, "--out", f"udpin:127.0.0.1:{port}")
    _assert_one_line(res, f"udpin:127.0.0.1:{port}", "in use")


def test_check_accepts_a_good_config(tmp_path):
    """The checks are not so strict that a good configuration fails: free ports, resolvable hosts."""
    res = _run(*CR, str(_config(tmp_path)), "--check")
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout and res.stderr == ""


# --------------------------------------------------------------------------- the connection-string parser


@pytest.mark.parametrize("text,kind,host,port,listens", [
    ("udpin:127.0.0.1:14551", "udpin", "127.0.0.1", 14551, True),
    ("udp:0.0.0.0:14550", "udpin", "0.0.0.0", 14550, True),
    ("udpout:localhost:14550", "udpout", "localhost", 14550, False),
    ("tcp:192.168.1.10:5760", "tcp", "192.168.1.10", 5760, False),
    ("tcpin:0.0.0.0:5760", "tcpin", "0.0.0.0", 5760, True),
])
def test_parse_endpoint_network_forms(text, kind, host, port, listens):
    ep = parse_endpoint(text)
    assert (ep.kind, ep.host, ep.port, ep.listens) == (kind, host, port, listens)
    assert parse_endpoint(ep.url) == parse_endpoint(ep.url)  # the url parses back


def test_parse_endpoint_serial():
    ep = parse_endpoint("/dev/ttyAMA0")
    assert ep.kind == "serial" and ep.device == "/dev/ttyAMA0" and ep.protocol == "serial" and not ep.listens


@pytest.mark.parametrize("text,why", [
    ("bogus:1", "unsupported"), ("udpin:127.0.0.1:0", "1-65535"), ("udpin:127.0.0.1:65536", "1-65535"),
    ("udpin:127.0.0.1:-1", "port"), ("udpin:127.0.0.1", "HOST:PORT"), ("udpout::14550", "HOST:PORT"),
    ("udpin:999.1.1.1:14550", "host"), ("udpin:bad_host!:14550", "host"), ("", "empty"),
    ("udpin:127.0.0.1:14550 ", "white space"), ("/dev/ttyUSB0,57600", "mavlink.baud"), ("ttyUSB0", "unsupported"),
    ("127.0.0.1:14550", "unsupported"),
])
def test_parse_endpoint_rejects(text, why):
    with pytest.raises(EndpointError, match=re.escape(why)):
        parse_endpoint(text)


def test_check_listen_port_frees_the_port():
    """The check binds and releases: the port can be bound again right after (by a link)."""
    port = free_udp_port()
    check_listen_port("udp", "127.0.0.1", port)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        with pytest.raises(EndpointError, match="in use"):
            check_listen_port("udp", "127.0.0.1", port)
