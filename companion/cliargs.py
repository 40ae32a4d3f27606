"""Command-line plumbing shared by every `companion` and `sitl` command: one-line errors, checked types.

Contract: a bad argument, config or environment (file missing, port busy, device absent) ends the command
with ONE line on stderr, ``PROG: error: WHAT: PROBLEM``, and exit code 2 — never a traceback.

- `ArgParser`: an ``argparse.ArgumentParser`` whose ``error()`` prints that one line (with a pointer to
  ``--help``) instead of the usage block; sub-parsers inherit it.
- Type functions for ``add_argument(type=...)``: `finite_float`, `positive_float`, `nonneg_float`,
  `positive_int`, `nonneg_int`, `latitude_deg`, `longitude_deg`, `udp_port`, `host_port`, `rc_assignment`.
  They raise ``argparse.ArgumentTypeError`` with the problem, which argparse prefixes with the argument.
- `fail(prog, message)`: print the one line and return 2 (for checks that need more than one argument).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import NoReturn

EXIT_USAGE = 2


class ArgParser(argparse.ArgumentParser):
    """argparse with a one-line error: ``PROG: error: MESSAGE (see PROG --help)``, exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see '{self.prog} --help')", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_USAGE)


def fail(prog: str, message: str) -> int:
    """Print ``PROG: error: MESSAGE`` as one line on stderr; returns the exit code 2."""
    one = " ".join(str(message).split())  # a multi-line message (e.g. TOML decode errors) becomes one line
    print(f"{prog}: error: {one}", file=sys.stderr, flush=True)
    return EXIT_USAGE


def os_error_text(exc: OSError) -> str:
    """One line for an OSError: the file name / device (when known) and the reason."""
    what = getattr(exc, "filename", None) or ""
    why = exc.strerror or str(exc) or type(exc).__name__
    return f"{what}: {why}" if what else why


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def finite_float(text: str) -> float:
    """A finite float (no nan / inf)."""
    return _float(text)


def positive_float(text: str) -> float:
    """A finite float > 0."""
    v = _float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def nonneg_float(text: str) -> float:
    """A finite float >= 0."""
    v = _float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1."""
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    """An integer >= 0."""
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def latitude_deg(text: str) -> float:
    """A latitude in degrees, [-90, 90]."""
    v = _float(text)
    if not -90.0 <= v <= 90.0:
        raise argparse.ArgumentTypeError(f"a latitude must be in [-90, 90] degrees, got {text!r}")
    return v


def longitude_deg(text: str) -> float:
    """A longitude in degrees, [-180, 180]."""
    v = _float(text)
    if not -180.0 <= v <= 180.0:
        raise argparse.ArgumentTypeError(f"a longitude must be in [-180, 180] degrees, got {text!r}")
    return v


def udp_port(text: str) -> int:
    """A port number 1-65535."""
    v = _int(text)
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"a port must be 1-65535, got {text!r}")
    return v


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT`` / ``PORT`` for 127.0.0.1) -> (host, port); the host must parse/resolve."""
    from companion.links.endpoints import EndpointError, check_host

    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "", text
    try:
        p = udp_port(port)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
    host = host or "127.0.0.1"
    try:
        check_host(host)
    except EndpointError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
    return host, p


def rc_assignment(text: str) -> tuple[int, int]:
    """``CH=PWM`` -> (channel 1-18, pulse width 800-2200 µs)."""
    ch, sep, pwm = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected CH=PWM (e.g. 8=1900), got {text!r}")
    try:
        c, p = int(ch), int(pwm)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected CH=PWM with integers (e.g. 8=1900), got {text!r}") from None
    if not 1 <= c <= 18:
        raise argparse.ArgumentTypeError(f"{text!r}: channel must be 1-18")
    if not 800 <= p <= 2200:
        raise argparse.ArgumentTypeError(f"{text!r}: PWM must be 800-2200 µs")
    return c, p


def endpoint_arg(text: str) -> str:
    """A MAVLink connection string (`companion.links.endpoints.parse_endpoint`) whose host resolves."""
    from companion.links.endpoints import EndpointError, check_host, parse_endpoint

    try:
        ep = parse_endpoint(text)
        if ep.kind != "serial":
            check_host(ep.host)
    except EndpointError as exc:
        msg = str(exc)
        raise argparse.ArgumentTypeError(msg if repr(text) in msg else f"{text!r}: {msg}") from None
    return ep.url
