"""Line sources for NMEA 0183 (AIS): UDP datagrams and serial ports.

A source only moves text: ``poll(t_rx_us) -> list[str | bytes]`` returns the complete sentences that have
arrived since the last call, without blocking, and never interprets them (``companion.links.ais``
decodes). Sources are context managers; ``close()`` is idempotent.

- ``AISUdpSource``: a bound UDP socket; one datagram may carry several sentences separated by CR/LF
  (the usual "NMEA over UDP" of AIS receivers, OpenCPN, gpsd and our SITL, port 10110).
- ``AISSerialSource``: a serial port through pyserial, an *optional* dependency: constructing one
  without pyserial installed raises ``AISLinkError`` saying so. Bytes are buffered across reads until
  a line ends.

The UDP source hands the lines on as bytes (cheapest for datagrams packed with lines), the serial source
as text with bytes that are not ASCII as U+FFFD: either way the decoder counts such a line as garbage
instead of the source guessing what it meant.
"""

from __future__ import annotations

import abc
import logging
import socket
from collections import Counter

log = logging.getLogger(__name__)

MAX_LINE_BYTES = 1024  # NMEA sentences are <= 82 characters; anything longer than this is garbage


class AISLinkError(OSError):
    """A source cannot be opened or used (socket error, missing pyserial, closed source)."""


def split_lines(data: bytes) -> list[str]:
    """Split received bytes into non-empty stripped lines (CR, LF or CRLF separated)."""
    text = data.decode("ascii", errors="replace")
    return [s for s in (part.strip() for part in text.replace("\r", "\n").split("\n")) if s]


def split_lines_bytes(data: bytes) -> list[bytes]:
    """``split_lines`` without decoding: the lines as bytes (the decoder takes bytes and rejects non-ASCII
    ones as garbage), ~3x cheaper for datagrams packed with lines; whitespace-only lines are dropped."""
    return [s for s in data.splitlines() if s and not s.isspace()]


def _count_lines(data: bytes) -> int:
    """Lines in ``data`` (CR, LF or CRLF ended; a last one without an end counts), empty ones included."""
    n = data.count(b"\n") + data.count(b"\r") - data.count(b"\r\n")
    return n + (0 if data.endswith((b"\n", b"\r")) else 1)


class LineSource(abc.ABC):
    """A non-blocking source of NMEA lines."""

    stats: Counter

    @abc.abstractmethod
    def poll(self, t_rx_us: int, max_lines: int | None = None) -> list[str | bytes]:
        """Lines received since the last call (empty when none); never blocks. With ``max_lines``, lines
        beyond it that had to be read are dropped and counted in ``stats['budget']``."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the resource; safe to call twice."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: the kernel's drop count with every datagram


class AISUdpSource(LineSource):
    """Receive NMEA sentences as UDP datagrams on ``host:port`` (port 0 picks a free port: see ``port``).

    The socket is bound in the constructor and closed by ``close()`` / leaving the ``with`` block.
    ``poll`` reads at most ``max_datagrams`` datagrams and stops once ``max_bytes`` bytes are read, so that a
    flood cannot stall the loop: what is left waits in the socket's receive buffer, where the kernel drops
    what does not fit. Those drops are counted (``stats['kernel_dropped']``, from Linux's ``SO_RXQ_OVFL``
    where available). Bounding the *decode* work is `companion.links.ais.AISLink`'s job.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 10110, *, max_datagrams: int = 64,
                 max_bytes: int = 256 * 1024, rcvbuf_bytes: int | None = None) -> None:
        self.stats = Counter()
        self.max_datagrams = int(max_datagrams)
        self.max_bytes = int(max_bytes)
        self._sock: socket.socket | None = None
        self._ovfl = False
        self._kernel_drops = 0
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            raise AISLinkError(f"AIS UDP: cannot create socket: {exc}") from exc
        try:
            # no SO_REUSEADDR: on Linux it would let a second process bind the same UDP port and
            # silently take part of the traffic
            if rcvbuf_bytes:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            sock.bind((host, int(port)))
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise AISLinkError(f"AIS UDP: cannot bind {host}:{port}: {exc}") from exc
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._ovfl = True
        except OSError:  # not Linux: kernel drops stay uncounted
            pass
        self._sock = sock
        self.host, self.port = sock.getsockname()[:2]

    @property
    def closed(self) -> bool:
        return self._sock is None

    def _recv_counting_drops(self) -> bytes:
        """recv, and the kernel's cumulative drop count from the datagram's SO_RXQ_OVFL ancillary data."""
        data, anc, _flags, _addr = self._sock.recvmsg(65535, 64)
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(payload) >= 4:
                total = int.from_bytes(payload[:4], "little")  # cumulative for the socket
                if total > self._kernel_drops:
                    self.stats["kernel_dropped"] += total - self._kernel_drops
                    self._kernel_drops = total
        return data

    def poll(self, t_rx_us: int, max_lines: int | None = None) -> list[bytes]:
        if self._sock is None:
            raise AISLinkError("AIS UDP: poll() on a closed source")
        lines: list[bytes] = []
        nbytes = n_dgrams = dropped = 0
        room = 1 << 62 if max_lines is None else max(0, int(max_lines))
        sock = self._sock
        first = self._ovfl  # the drop count is cumulative: reading it with a poll's first datagram is enough
        for _ in range(self.max_datagrams):
            if nbytes >= self.max_bytes:
                self.stats["byte_cap"] += 1  # not a loss: the rest is read at the next poll
                break
            try:
                if first:
                    first = False
                    data = self._recv_counting_drops()
                else:
                    data = sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP errors surfacing on Linux; keep the link alive
                self.stats["recv_error"] += 1
                log.debug("AIS UDP: recv error %s", exc)
                break
            n_dgrams += 1
            nbytes += len(data)
            left = room - len(lines)
            if b"\n" not in data and b"\r" not in data:  # one sentence without a line end
                if data and not data.isspace():
                    if left > 0:
                        lines.append(data)
                    else:
                        dropped += 1
                continue
            if left <= 0:  # no room: count the lines without making objects of them
                dropped += _count_lines(data)
                continue
            parts = data.split(b"\n", left)  # at most left + 1 pieces: bounded work per datagram
            if len(parts) > left:  # beyond the room: counted (empty lines included), not split further
                rest = parts[-1]
                dropped += _count_lines(rest)
                data = data[: len(data) - len(rest)]
            lines.extend(split_lines_bytes(data))
        if len(lines) > room:  # CR-separated pieces can split further
            dropped += len(lines) - room
            del lines[room:]
        if n_dgrams:
            st = self.stats
            st["datagrams"] += n_dgrams
            st["lines"] += len(lines)
            st["bytes"] += nbytes
            if dropped:
                st["budget"] += dropped
        return lines

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __repr__(self) -> str:
        return f"AISUdpSource({self.host!r}, {self.port}{', closed' if self.closed else ''})"


def _import_serial():
    try:
        import serial  # type: ignore[import-not-found]
    except ImportError as exc:
        raise AISLinkError(
            "AISSerialSource needs pyserial, which is not installed (pip install pyserial); "
            "or feed the AIS receiver over UDP with AISUdpSource"
        ) from exc
    return serial


class AISSerialSource(LineSource):
    """Read NMEA sentences from a serial port (``device`` is a path or any pyserial URL, e.g. ``loop://``).

    pyserial is optional: without it the constructor raises ``AISLinkError``. Partial lines are kept
    until their end arrives; a "line" longer than ``MAX_LINE_BYTES`` is dropped (``stats['overlong']``).
    """

    def __init__(self, device: str, baud: int = 38400, *, max_read: int = 4096) -> None:
        self.stats = Counter()
        self.device, self.baud, self.max_read = device, int(baud), int(max_read)
        self._buf = bytearray()
        self._port = None
        serial = _import_serial()
        try:
            self._port = serial.serial_for_url(device, baudrate=self.baud, timeout=0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise AISLinkError(f"AIS serial: cannot open {device!r} at {baud} baud: {exc}") from exc

    @property
    def closed(self) -> bool:
        return self._port is None

    def poll(self, t_rx_us: int, max_lines: int | None = None) -> list[str]:
        if self._port is None:
            raise AISLinkError("AIS serial: poll() on a closed source")
        try:
            waiting = self._port.in_waiting
            data = self._port.read(min(max(waiting, 1), self.max_read)) if waiting else b""
        except OSError as exc:
            raise AISLinkError(f"AIS serial: read from {self.device!r} failed: {exc}") from exc
        if not data:
            return []
        self._buf.extend(data)
        cut = max(self._buf.rfind(b"\n"), self._buf.rfind(b"\r"))
        lines: list[str] = []
        if cut >= 0:
            complete, self._buf = bytes(self._buf[: cut + 1]), bytearray(self._buf[cut + 1:])
            lines = split_lines(complete)
        if len(self._buf) > MAX_LINE_BYTES:
            self.stats["overlong"] += 1
            self._buf.clear()
        if max_lines is not None and len(lines) > max_lines:
            self.stats["budget"] += len(lines) - max(0, max_lines)
            del lines[max(0, max_lines):]
        self.stats["lines"] += len(lines)
        return lines

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            finally:
                self._port = None

    def __repr__(self) -> str:
        return f"AISSerialSource({self.device!r}, {self.baud}{', closed' if self.closed else ''})"
