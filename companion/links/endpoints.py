"""MAVLink connection strings and listening ports: one parser, one set of checks.

`parse_endpoint` is the single reading of a pymavlink connection string used by the daemon config
(``mavlink.connection``), ``companion run --check``, ``sitl vehicle --out`` and, for what it opens,
the link. Accepted forms (the subset of ``pymavlink.mavutil.mavlink_connection`` we support):

- ``udpin:HOST:PORT``  listen on UDP HOST:PORT (``udp:`` is the same: pymavlink's legacy listen form)
- ``udpout:HOST:PORT`` send to UDP HOST:PORT
- ``tcp:HOST:PORT``    connect to a TCP server
- ``tcpin:HOST:PORT``  listen for one TCP client
- a serial device path (``/dev/ttyAMA0``, ``/dev/serial/by-id/...``, ``COM3``); the baud rate is a
  separate setting (``mavlink.baud``), not part of the string

HOST is an IPv4 address or a host name (checked for form here; `check_host` resolves it); PORT is
1-65535. `parse_endpoint` does no I/O. `check_endpoint` and `check_listen_port` do the I/O checks of
``--check``: the host resolves, a listening port can be bound now (bound WITHOUT SO_REUSEADDR and
released at once, so a port another process holds is reported busy), a serial device exists.
Every problem is an `EndpointError` (a `ConfigError`) with a one-line message.
"""

from __future__ import annotations

import ipaddress
import os
import re
import socket
from dataclasses import dataclass

from companion.config import ConfigError

__all__ = ["Endpoint", "EndpointError", "check_endpoint", "check_host", "check_host_syntax", "check_listen_port",
           "parse_endpoint"]

FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device path"
_PREFIXES = {"udpin": ("udp", True), "udp": ("udp", True), "udpout": ("udp", False),
             "tcp": ("tcp", False), "tcpin": ("tcp", True)}
_HOSTNAME = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*\.?$")
_WINDOWS_COM = re.compile(r"^COM[0-9]+$", re.IGNORECASE)


class EndpointError(ConfigError):
    """A connection string, host, port or device that cannot work; the message is one line."""


@dataclass(frozen=True)
class Endpoint:
    """One parsed connection string. ``kind``: udpin | udpout | tcp | tcpin | serial."""

    text: str  # as given
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""  # serial only

    @property
    def protocol(self) -> str:
        """udp | tcp | serial"""
        return "serial" if self.kind == "serial" else _PREFIXES[self.kind][0]

    @property
    def listens(self) -> bool:
        """True when we bind HOST:PORT (udpin, tcpin)."""
        return self.kind != "serial" and _PREFIXES[self.kind][1]

    @property
    def url(self) -> str:
        """The string to give pymavlink (``udp:`` normalised to ``udpin:``)."""
        return self.device if self.kind == "serial" else f"{self.kind}:{self.host}:{self.port}"


def check_host_syntax(host: str) -> str:
    """``host`` is an IPv4 address or a well-formed host name (no I/O); returns it."""
    if not host:
        raise EndpointError("empty host")
    try:
        ipaddress.IPv4Address(host)
        return host
    except ValueError:
        pass
    if re.fullmatch(r"[0-9.]+", host) or not _HOSTNAME.match(host):
        raise EndpointError(f"host {host!r} is not an IPv4 address or a host name")
    return host


def _port(text: str, where: str) -> int:
    if not re.fullmatch(r"[0-9]{1,5}", text):
        raise EndpointError(f"{where}: port {text!r} is not a number 1-65535")
    p = int(text)
    if not 1 <= p <= 65535:
        raise EndpointError(f"{where}: port {p} is not in 1-65535")
    return p


def parse_endpoint(text: str) -> Endpoint:
    """Parse a connection string (forms in the module docstring); `EndpointError` names the problem."""
    if not isinstance(text, str) or not text.strip():
        raise EndpointError(f"empty connection string (use {FORMS})")
    if text != text.strip() or any(c.isspace() for c in text):
        raise EndpointError(f"{text!r}: white space in a connection string")
    prefix, sep, rest = text.partition(":")
    if sep and prefix in _PREFIXES:
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not host:
            raise EndpointError(f"{text!r}: expected {prefix}:HOST:PORT")
        try:
            check_host_syntax(host)
        except EndpointError as exc:
            raise EndpointError(f"{text!r}: {exc}") from None
        kind = "udpin" if prefix == "udp" else prefix
        return Endpoint(text, kind, host, _port(port, repr(text)))
    if ":" not in text and (text.startswith("/") or _WINDOWS_COM.match(text)):
        if "," in text:
            raise EndpointError(f"{text!r}: give the serial device alone (the baud rate is mavlink.baud)")
        return Endpoint(text, "serial", device=text)
    if "," in text and text.startswith("/"):
        raise EndpointError(f"{text!r}: give the serial device alone (the baud rate is mavlink.baud)")
    raise EndpointError(f"{text!r}: unsupported connection string (use {FORMS})")


def check_host(host: str) -> str:
    """The host parses and resolves to an IPv4 address (I/O: the resolver); returns the address."""
    check_host_syntax(host)
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET)
    except (socket.gaierror, UnicodeError) as exc:
        raise EndpointError(f"host {host!r} does not resolve ({exc})") from None
    return infos[0][4][0]


def check_listen_port(protocol: str, host: str, port: int, what: str = "") -> None:
    """Bind ``protocol`` (udp | tcp) ``host:port`` now and release it: `EndpointError` if busy/not ours.

    UDP is bound without SO_REUSEADDR (so a port any other socket holds fails, as our own links bind it).
    TCP sets SO_REUSEADDR (as servers do, to ignore TIME_WAIT) and listens: a live listener still fails.
    Port 0 (any free port) always passes."""
    label = f"{what}: " if what else ""
    addr = check_host(host)
    kind = socket.SOCK_DGRAM if protocol == "udp" else socket.SOCK_STREAM
    s = socket.socket(socket.AF_INET, kind)
    try:
        if protocol == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((addr, int(port)))
        if protocol == "tcp":
            s.listen(1)
    except OSError as exc:
        why = "in use by another process" if exc.errno in (98, 48, 10048) else exc.strerror or str(exc)
        raise EndpointError(f"{label}cannot bind {protocol.upper()} {host}:{port}: {why}") from None
    finally:
        s.close()


def check_endpoint(ep: Endpoint, what: str = "") -> None:
    """I/O checks of one endpoint: the host resolves, a listening port binds, a serial device exists."""
    label = f"{what}: " if what else ""
    if ep.kind == "serial":
        if not os.path.exists(ep.device):
            raise EndpointError(f"{label}serial device {ep.device} does not exist")
        return
    try:
        check_host(ep.host)
    except EndpointError as exc:
        raise EndpointError(f"{label}{exc}") from None
    if ep.listens:
        check_listen_port(ep.protocol, ep.host, ep.port, what)
