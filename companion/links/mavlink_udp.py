"""`LockedUdpIn`: a listening MAVLink UDP socket (``udpin:HOST:PORT``) that talks to one peer only, the autopilot.

pymavlink's ``mavudp`` (``udpin:``) keeps every source address that ever sent a datagram as a destination
(each gets every message sent, RC overrides included), feeds all datagrams into one parser (garbage from
anyone corrupts the autopilot's frames) and binds with SO_REUSEADDR (a second process can bind the same
port and take the datagrams). This class replaces it for listening UDP and keeps pymavlink for framing
and signing (a `mavutil.mavfile`, so ``conn.mav.*_send`` and ``setup_signing`` work as usual):

- **Lock.** Until a peer is locked, each source address is parsed in its own stream (its own pymavlink
  ``MAVLink`` parser; at most ``max_candidates`` streams, the least recently heard one is dropped). The
  first frame that ``accept_lock(msg)`` accepts (the link's rule: a valid autopilot HEARTBEAT of the
  configured sysid/compid, signed when signing is on) locks that address: from then on it is the only
  destination and the only address whose datagrams are parsed, in a stream of its own (``rx``).
- **Others.** While the locked peer is heard from, datagrams from any other address are dropped unparsed
  and counted (``on_reject("other_address")``); they never become destinations. Once the peer has been
  silent (no valid frame) for ``relock_silence_us`` (the link's clock), other addresses are parsed again in
  their own streams, and the next accepted frame re-locks onto its address.
- **Budget.** ``budget`` (a `ReceiveBudget`, set by the link for each poll) bounds the datagrams, bytes
  and time one poll may spend; what is left waits in the socket for the next poll. What the kernel drops
  meanwhile (receive buffer full) is counted on Linux (SO_RXQ_OVFL): ``on_reject("kernel_drop", n)``.
- **Bind.** No SO_REUSEADDR: a second socket on the port fails, and so does this one when the port is
  taken — as a `BindError` ("port 14551 on 127.0.0.1 is already in use").

Signing: every parser shares the sender's ``mav.signing`` (one key, one set of stream timestamps, so a
replay is caught from any address); ``on_parser(parser)`` is called for each new parser (the link
installs its signature-check guard there).
"""

from __future__ import annotations

import errno
import os
import socket
import sys
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

UDP_MAX = 65535
# Linux: each datagram carries the socket's count of datagrams the kernel dropped (receive buffer full)
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40 if sys.platform.startswith("linux") else None)


class BindError(OSError):
    """The listening socket could not be bound (port in use, bad address); the message is one line."""


@dataclass
class ReceiveBudget:
    """What one poll may spend on the socket: datagrams, bytes, and wall time (``deadline``, time.monotonic).
    The time limit applies after the first ``min_datagrams`` (a process descheduled mid-poll still makes
    progress on the autopilot's traffic)."""

    max_datagrams: int
    max_bytes: int
    deadline: float
    min_datagrams: int = 16
    datagrams: int = 0
    nbytes: int = 0
    exhausted: bool = False

    def allows_more(self) -> bool:
        if self.exhausted:
            return False
        if self.datagrams >= self.max_datagrams or self.nbytes >= self.max_bytes or (
                self.datagrams >= self.min_datagrams and time.monotonic() >= self.deadline):
            self.exhausted = True
        return not self.exhausted

    def spend(self, n: int) -> None:
        self.datagrams += 1
        self.nbytes += n


def bind_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``host:port`` without SO_REUSEADDR (`BindError` with one line)."""
    infos = None
    for family in (socket.AF_INET, socket.AF_UNSPEC):  # IPv4 first, as pymavlink's udpin
        try:
            infos = socket.getaddrinfo(host, port, family=family, type=socket.SOCK_DGRAM)
            break
        except (OSError, UnicodeError) as exc:
            err = exc
    if not infos:
        raise BindError(f"cannot listen on {host}:{port}: {getattr(err, 'strerror', None) or err}") from None
    family, _type, _proto, _canon, addr = infos[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise BindError(f"port {port} on {host} is already in use (another daemon or MAVLink program "
                            "listens there)") from None
        raise BindError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.setblocking(False)
    return sock


class LockedUdpIn(mavutil.mavfile):
    """``udpin:`` that locks onto one peer (see the module docstring)."""

    def __init__(self, host: str, port: int, *, source_system: int, source_component: int,
                 clock: Callable[[], int], accept_lock: Callable[[Any], bool],
                 relock_silence_us: int, on_reject: Callable[[str, Any], None],
                 on_lock: Callable[[tuple, tuple | None], None] | None = None,
                 on_parser: Callable[[Any], None] | None = None, max_candidates: int = 32):
        self.sock = bind_udp(host, port)
        self.host, self.port_number = host, port
        mavutil.mavfile.__init__(self, self.sock.fileno(), f"{host}:{port}", source_system=source_system,
                                 source_component=source_component, input=True)
        self.port = self.sock  # what pymavlink's mavudp calls its socket
        self.clock = clock
        self.accept_lock = accept_lock
        self.relock_silence_us = int(relock_silence_us)
        self.on_reject = on_reject
        self.on_lock = on_lock
        self.on_parser = on_parser
        self.max_candidates = int(max_candidates)
        self.peer: tuple | None = None  # the locked address
        self.peer_heard_us: int | None = None  # last valid frame from it (link clock)
        self.rx: Any = None  # the locked peer's parser
        self.budget: ReceiveBudget | None = None
        self.datagrams = 0  # datagrams read, all addresses
        self._candidates: OrderedDict[tuple, Any] = OrderedDict()
        self._pending: deque = deque()
        self.kernel_drops = 0  # datagrams the kernel dropped before we read them (SO_RXQ_OVFL; Linux)
        self._cmsg_len = 0
        if SO_RXQ_OVFL is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
                self._cmsg_len = socket.CMSG_SPACE(4)
            except OSError:
                pass

    # ------------------------------------------------------------------ mavfile interface
    def close(self) -> None:
        self.sock.close()

    def write(self, buf) -> None:
        """Send to the locked peer only (nothing before a lock)."""
        if self.peer is None:
            return
        try:
            self.sock.sendto(buf, self.peer)
        except OSError:
            pass

    def recv(self, n=None) -> bytes:  # pragma: no cover - recv_msg reads the socket itself
        raise RuntimeError("LockedUdpIn reads datagrams in recv_msg")

    def recv_msg(self) -> Any:
        """The next frame from the locked peer (BAD_DATA included), None when nothing is waiting or the
        budget is spent."""
        while True:
            if self._pending:
                return self._pending.popleft()
            if self.budget is not None and not self.budget.allows_more():
                return None
            try:
                if self._cmsg_len:
                    data, anc, _flags, addr = self.sock.recvmsg(UDP_MAX, self._cmsg_len)
                    if anc:
                        self._kernel_drops(anc)
                else:
                    data, addr = self.sock.recvfrom(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return None
                raise
            self.datagrams += 1
            if self.budget is not None:
                self.budget.spend(len(data))
            self._datagram(data, addr)

    def _kernel_drops(self, anc) -> None:
        for level, kind, data in anc:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(data) >= 4:
                total = int.from_bytes(data[:4], sys.byteorder)
                if total > self.kernel_drops:
                    self.on_reject("kernel_drop", total - self.kernel_drops)
                    self.kernel_drops = total

    # ------------------------------------------------------------------ the lock
    @property
    def stale(self) -> bool:
        """No lock, or the locked peer silent for the re-lock time."""
        return self.peer is None or self.peer_heard_us is None or \
            self.clock() - self.peer_heard_us >= self.relock_silence_us

    def _parser(self) -> Any:
        p = mavutil.mavlink.MAVLink(None, srcSystem=self.source_system, srcComponent=self.source_component)
        p.robust_parsing = True
        p.signing = self.mav.signing  # one key and one set of stream timestamps for every address
        if self.on_parser is not None:
            self.on_parser(p)
        return p

    def _datagram(self, data: bytes, addr: tuple) -> None:
        if addr == self.peer:
            for m in self.rx.parse_buffer(data) or ():
                if m.get_type() != "BAD_DATA":
                    self.peer_heard_us = self.clock()
                    self.post_message(m)
                self._pending.append(m)
            return
        if not self.stale:
            self.on_reject("other_address", addr)
            return
        p = self._candidates.pop(addr, None)
        if p is None:
            p = self._parser()
            while len(self._candidates) >= self.max_candidates:
                self._candidates.popitem(last=False)
        self._candidates[addr] = p
        msgs = p.parse_buffer(data) or ()
        for i, m in enumerate(msgs):
            if m.get_type() == "BAD_DATA":
                self.on_reject("bad_data", m)  # the link sorts out signing reasons
                continue
            if self.accept_lock(m):
                self._lock(addr, p)
                for rest in [m, *msgs[i + 1:]]:
                    if rest.get_type() != "BAD_DATA":
                        self.post_message(rest)
                    self._pending.append(rest)
                return
            self.on_reject("unlocked", addr)

    def _lock(self, addr: tuple, parser: Any) -> None:
        old = self.peer
        self.peer, self.rx = addr, parser
        self.peer_heard_us = self.clock()
        self._candidates.pop(addr, None)
        self._candidates.clear()
        if self.on_lock is not None:
            self.on_lock(addr, old)
