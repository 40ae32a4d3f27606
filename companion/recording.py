"""The flight recorder: one MAVLink telemetry log (``.tlog``) per run, readable by pymavlink's tools.

Format: pymavlink's tlog — each entry an 8-byte big-endian timestamp in µs followed by one MAVLink packet
as it was on the wire (MAVLink 2, signature included when signed). ``mavlogdump.py`` and MAVExplorer read
it. The timestamp is the recording process's clock (daemon time for `companion run`, integer µs) anchored
at the run's start epoch: ``t_us = timestamp − header["t0_epoch_us"]`` exactly. (pymavlink reads the two
low bits of a tlog timestamp as a link number; that is harmless here.)

What a log holds, in order of arrival:
- the header: TUNNEL messages with ``payload_type = PAYLOAD_HEADER`` carrying a JSON document in chunks of
  up to 128 bytes, the last chunk shorter than 128 (an empty one when the JSON is a multiple of 128): the
  software version, the git commit when known, the start time, the time scale and the full configuration
  (daemon, method and boat TOML text) — a log replays without the files it came from. Written again at the
  start of every rotated file.
- every MAVLink message received, as received (AIS_VESSEL included);
- every MAVLink message sent (setpoints, heartbeats, commands), through pymavlink's send callback;
- every NMEA sentence received, as a TUNNEL with ``payload_type = PAYLOAD_NMEA`` (the sentence's bytes;
  longer lines continue in ``PAYLOAD_NMEA_CONT`` chunks). TUNNEL is MAVLink's standard envelope for
  opaque payloads; payload types ≥ 32768 are the range the spec leaves to local use. SERIAL_CONTROL (70
  bytes) would split most sentences in two and means "a serial port of the autopilot"; STATUSTEXT would
  show them to a ground station as messages.
- one decision record per avoidance tick: DEBUG_FLOAT_ARRAY ``name = "CA_DEC"`` (``array_id`` = number of
  targets; ``time_usec`` = the tick's time in µs; data: `DECISION_FIELDS`), followed by DEBUG_FLOAT_ARRAY
  ``"CA_TGT"`` chunks of `TARGETS_PER_CHUNK` targets (``array_id`` = index of the chunk's first target;
  `TARGET_FIELDS` per target). Values are float32, the recorded precision.

Durability: the file is flushed at least every ``flush_s`` (0.5 s by default) of wall time, so a process
killed with SIGKILL leaves a log readable up to its last half second; `read_tlog` reads a damaged or cut log
up to the damage and says where it stopped. Rotation by size (``rotate_bytes``); the log directory's use is
bounded (``max_dir_bytes``: the oldest of this recorder's logs are removed first).
"""

from __future__ import annotations

import json
import logging
import os
import struct
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

log = logging.getLogger("companion.recording")
mav = mavutil.mavlink

PAYLOAD_HEADER = 0xA150  # 41296: the run's header JSON (local-use TUNNEL payload types are >= 32768)
PAYLOAD_NMEA = 0xA151  # one NMEA sentence as received
PAYLOAD_NMEA_CONT = 0xA152  # continuation of a sentence longer than 128 bytes
PAYLOAD_START = 0xA153  # what the run started with (route, origin, autopilot ids), JSON like the header
PAYLOAD_NMEA_DROPPED = 0xA156  # lines of this tick not recorded (bounded recording work): count as ASCII
PAYLOAD_OWN = 0xA154  # a simulated run's own state, exact (`OWN_STRUCT`)
PAYLOAD_REPORT = 0xA155  # a simulated run's target report, exact (`REPORT_STRUCT`)
OWN_STRUCT = struct.Struct("<qddddddqq")  # t_us, x, y, vn, ve, psi, r, pos_t_us, att_t_us (-1: None)
REPORT_STRUCT = struct.Struct("<qqdddddddq8s")  # id, t_us, x, y, vn, ve, radius, heading, (spare), nav, source
TUNNEL_BYTES = 128
PREFIX = "companion"

DECISION_FIELDS = ("v_d_n", "v_d_e", "v_r_n", "v_r_e", "u_c", "psi_c", "state", "boxed_in", "goal_reached",
                   "candidates", "tau_surge", "tau_yaw", "saturated", "u_dot_p", "psi_ddot_p", "u_dot", "psi_ddot")
TARGET_FIELDS = ("mmsi_hi", "mmsi_lo", "mu_comp", "tcpa", "dcpa", "active", "encounter")
TARGETS_PER_CHUNK = 58 // len(TARGET_FIELDS)  # DEBUG_FLOAT_ARRAY carries 58 floats
MMSI_SPLIT = 100_000  # an MMSI (9 digits) as two float32-exact parts


def software_version() -> str:
    try:
        from importlib.metadata import version

        return version("usv-companion")
    except Exception:  # noqa: BLE001 - not installed: running from a checkout
        return "unknown"


def git_commit(path: Path | None = None) -> str | None:
    """The checkout's commit (with ``+dirty`` when it has changes), or None outside a git checkout."""
    where = Path(path or Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=2.0, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=2.0).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "") if rev else None


@dataclass
class RecorderConfig:
    """Where and how much: ``log_dir`` (created), a file per run, rotated at ``rotate_bytes``, the directory's
    total kept under ``max_dir_bytes`` (oldest first; 0 = unbounded), flushed every ``flush_s`` of wall time."""

    log_dir: Path = Path("logs")
    rotate_bytes: int = 256 * 2**20
    max_dir_bytes: int = 4 * 2**30
    flush_s: float = 0.5
    prefix: str = PREFIX


@dataclass
class RecorderCounts:
    messages_in: int = 0
    messages_out: int = 0
    nmea: int = 0
    nmea_dropped: int = 0
    decisions: int = 0
    bytes: int = 0
    files: int = 0
    removed: int = 0
    errors: int = 0
    last_error: str = ""


class Recorder:
    """Writes one run's tlog. ``header`` (a JSON-able dict) is written at the start of every file.

    ``clock_us`` gives the timestamps' time base (the daemon clock); ``t0_epoch_us`` anchors it to the
    epoch. A write error (disk full, directory gone) is counted and logged once per minute; the run goes on
    without its log rather than stopping the boat."""

    def __init__(self, cfg: RecorderConfig, header: dict[str, Any], *, t0_epoch_us: int | None = None,
                 sysid: int = 1, compid: int = 191, wall=time.monotonic):
        self.cfg = cfg
        self.t0_epoch_us = int(time.time() * 1e6) if t0_epoch_us is None else int(t0_epoch_us)
        self.header = dict(header, t0_epoch_us=self.t0_epoch_us, format="companion-tlog-1")
        self.counts = RecorderCounts()
        self._wall = wall
        self._enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._enc.robust_parsing = True
        self._fh = None
        self.path: Path | None = None
        self._size = 0
        self._next_flush = 0.0
        self._last_error_log = -1e9
        self._seq = 0
        self.start_record: dict[str, Any] | None = None
        self.cfg.log_dir = Path(self.cfg.log_dir)
        self.cfg.log_dir.mkdir(parents=True, exist_ok=True)
        self._open_new()

    # ------------------------------------------------------------------ files
    def _new_path(self) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self.t0_epoch_us / 1e6))
        while True:
            self._seq += 1
            p = self.cfg.log_dir / f"{self.cfg.prefix}-{stamp}-{self._seq:03d}.tlog"
            if not p.exists():
                return p

    def _open_new(self) -> None:
        if self._fh is not None:
            self._fh.close()
        self.path = self._new_path()
        self._fh = open(self.path, "wb")  # noqa: SIM115 - kept open for the run
        self._size = 0
        self.counts.files += 1
        self._enforce_budget()
        self._write_header()
        self.flush()

    def _enforce_budget(self) -> None:
        """Remove this recorder's oldest logs (never the open one) until the directory is under budget."""
        budget = self.cfg.max_dir_bytes
        if budget <= 0:
            return
        logs = sorted(self.cfg.log_dir.glob(f"{self.cfg.prefix}-*.tlog"), key=lambda p: (p.stat().st_mtime, p.name))
        total = sum(p.stat().st_size for p in logs)
        for p in logs:
            if total <= budget:
                break
            if p == self.path:
                continue
            size = p.stat().st_size
            try:
                p.unlink()
            except OSError as exc:
                self._error(f"cannot remove {p}: {exc}")
                continue
            total -= size
            self.counts.removed += 1
            log.info("log budget %d bytes: removed %s", budget, p.name)

    def _write_header(self) -> None:
        self._json(self.t0_epoch_us, PAYLOAD_HEADER, self.header)
        if self.start_record is not None:  # a rotated file replays on its own
            self._json(self.t0_epoch_us, PAYLOAD_START, self.start_record)

    def _json(self, ts_epoch_us: int, payload_type: int, doc: dict) -> None:
        data = json.dumps(doc, sort_keys=True).encode()
        chunks = [data[i:i + TUNNEL_BYTES] for i in range(0, len(data), TUNNEL_BYTES)]
        if not chunks or len(chunks[-1]) == TUNNEL_BYTES:
            chunks.append(b"")
        for c in chunks:
            self._entry(ts_epoch_us, self._tunnel(payload_type, c))

    def _tunnel(self, payload_type: int, data: bytes) -> bytes:
        payload = bytes(data) + bytes(TUNNEL_BYTES - len(data))
        return self._enc.tunnel_encode(0, 0, payload_type, len(data), list(payload)).pack(self._enc)

    def _error(self, text: str) -> None:
        self.counts.errors += 1
        self.counts.last_error = text
        now = self._wall()
        if now - self._last_error_log >= 60.0:
            self._last_error_log = now
            log.error("recording: %s (%d errors)", text, self.counts.errors)

    def _entry(self, ts_epoch_us: int, buf: bytes) -> None:
        if self._fh is None:
            return
        try:
            self._fh.write(struct.pack(">Q", ts_epoch_us) + bytes(buf))
        except (OSError, ValueError) as exc:
            self._error(f"write to {self.path}: {exc}")
            return
        n = 8 + len(buf)
        self._size += n
        self.counts.bytes += n
        if self._size >= self.cfg.rotate_bytes:
            try:
                self._open_new()
            except OSError as exc:
                self._error(f"rotate: {exc}")
        elif self._wall() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        self._next_flush = self._wall() + self.cfg.flush_s
        if self._fh is not None:
            try:
                self._fh.flush()
            except (OSError, ValueError) as exc:
                self._error(f"flush {self.path}: {exc}")

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None

    # ------------------------------------------------------------------ records
    def _ts(self, t_us: int) -> int:
        return self.t0_epoch_us + int(t_us)

    def received(self, t_us: int, msg: Any) -> None:
        """A MAVLink message as it arrived (pymavlink message; its wire bytes are kept)."""
        buf = msg.get_msgbuf()
        if not buf or msg.get_type() == "BAD_DATA":
            return
        self.counts.messages_in += 1
        self._entry(self._ts(t_us), buf)

    def sent(self, t_us: int, msg: Any) -> None:
        """A MAVLink message we sent (from pymavlink's send callback, after packing)."""
        buf = msg.get_msgbuf()
        if not buf:
            return
        self.counts.messages_out += 1
        self._entry(self._ts(t_us), buf)

    def start(self, t_us: int, record: dict[str, Any]) -> None:
        """What the run started with (JSON): replay rebuilds the daemon's start-up state from it."""
        self.start_record = dict(record)
        self._json(self._ts(t_us), PAYLOAD_START, self.start_record)

    def tick(self, t_us: int) -> None:
        """A control tick's time: the messages and lines recorded since the previous tick are its inputs
        (DEBUG_VECT ``"CA_TICK"``, ``time_usec`` = the tick's time)."""
        msg = self._enc.debug_vect_encode(b"CA_TICK", int(t_us), 0.0, 0.0, 0.0)
        self._entry(self._ts(t_us), msg.pack(self._enc))

    def own(self, t_us: int, own: Any) -> None:
        """A simulated run's `OwnState`, bit for bit (float64)."""
        none = -1
        data = OWN_STRUCT.pack(int(own.t_us), own.x, own.y, own.vn, own.ve, own.psi, own.r,
                               none if own.pos_t_us is None else int(own.pos_t_us),
                               none if own.att_t_us is None else int(own.att_t_us))
        self._entry(self._ts(t_us), self._tunnel(PAYLOAD_OWN, data))

    def report(self, t_us: int, rep: Any) -> None:
        """A simulated run's `TargetReport`, bit for bit (float64)."""
        data = REPORT_STRUCT.pack(int(rep.target_id), int(rep.t_us), rep.x, rep.y, rep.vn, rep.ve, rep.radius,
                                  rep.heading, 0.0, int(rep.nav_status), rep.source.encode()[:8])
        self._entry(self._ts(t_us), self._tunnel(PAYLOAD_REPORT, data))

    def nmea_lines(self, t_us: int, lines, limit: int) -> None:
        """The NMEA lines of one tick, at most ``limit`` of them: recording is bounded work like the input it
        records (a flood of lines must not stall the loop through its recorder). The rest are counted
        (``counts.nmea_dropped``) and a PAYLOAD_NMEA_DROPPED record says how many, so a replay knows the log is
        incomplete there."""
        for ln in lines[:limit]:
            self.nmea(t_us, ln)
        extra = len(lines) - limit
        if extra > 0:
            self.counts.nmea_dropped += extra
            self._entry(self._ts(t_us), self._tunnel(PAYLOAD_NMEA_DROPPED, str(extra).encode()))

    def nmea(self, t_us: int, sentence: str | bytes) -> None:
        """One received NMEA line as TUNNEL chunks."""
        data = sentence.encode("ascii", errors="replace") if isinstance(sentence, str) else bytes(sentence)
        self.counts.nmea += 1
        ts = self._ts(t_us)
        for i in range(0, max(len(data), 1), TUNNEL_BYTES):
            self._entry(ts, self._tunnel(PAYLOAD_NMEA if i == 0 else PAYLOAD_NMEA_CONT, data[i:i + TUNNEL_BYTES]))

    def decision(self, t_us: int, diag: Any, state_code: int) -> None:
        """One avoidance decision (`companion.core.types.Diagnostics`) with the failsafe state's code."""
        self.counts.decisions += 1
        head, rows = decision_values(diag, state_code)
        ts = self._ts(t_us)
        self._entry(ts, self._debug_array(t_us, "CA_DEC", len(diag.target_ids), head))
        per = TARGETS_PER_CHUNK * len(TARGET_FIELDS)
        for k in range(0, len(rows), per):
            self._entry(ts, self._debug_array(t_us, "CA_TGT", k // len(TARGET_FIELDS), rows[k:k + per]))

    def _debug_array(self, t_us: int, name: str, array_id: int, values) -> bytes:
        data = [float(v) for v in values] + [0.0] * (58 - len(values))
        return self._enc.debug_float_array_encode(int(t_us), name.encode(), int(array_id) & 0xFFFF,
                                                  data).pack(self._enc)


def decision_values(diag: Any, state_code: int) -> tuple[list[float], list[float]]:
    """A decision as the log stores it: `DECISION_FIELDS` and, per target, `TARGET_FIELDS` (float values; the
    log keeps them as float32). Replay encodes its decisions with this too."""
    from companion.core.colregs import Encounter  # noqa: PLC0415 - the recorder is an edge module

    head = [diag.v_d[0], diag.v_d[1], diag.v_r[0], diag.v_r[1], diag.u_c, diag.psi_c, state_code,
            float(diag.boxed_in), float(diag.goal_reached), diag.candidates, diag.tau_surge, diag.tau_yaw,
            float(diag.saturated), diag.u_dot_p, diag.psi_ddot_p, diag.u_dot, diag.psi_ddot]
    rows: list[float] = []
    for i in range(len(diag.target_ids)):
        mmsi = int(diag.target_ids[i])
        enc = diag.encounter[i] if i < len(diag.encounter) else "none"
        code = int(Encounter[enc.upper()]) if enc.upper() in Encounter.__members__ else -1
        rows.extend([mmsi // MMSI_SPLIT, mmsi % MMSI_SPLIT, diag.mu_comp[i], diag.tcpa[i], diag.dcpa[i],
                     float(bool(diag.active[i])) if i < len(diag.active) else 0.0, code])
    return head, rows


# --------------------------------------------------------------------------- reading


class LogDamaged(Exception):
    """Raised by `read_tlog(strict=True)` where a log stops being readable."""


@dataclass
class TlogReadResult:
    """What `read_tlog` found: the entries read and, when the log is damaged or cut, where and why it stopped."""

    path: Path
    entries: list[tuple[int, Any]] = field(default_factory=list)  # (timestamp µs, pymavlink message)
    header: dict[str, Any] | None = None
    start: dict[str, Any] | None = None  # the last start record (PAYLOAD_START)
    damage: str | None = None  # None: read to the end cleanly
    bytes_read: int = 0
    size: int = 0

    @property
    def t0_epoch_us(self) -> int | None:
        return None if self.header is None else int(self.header["t0_epoch_us"])


def _frame_length(buf: bytes, i: int) -> int | None:
    """The length of the MAVLink frame starting at ``buf[i]`` (None when it is no frame start)."""
    if i + 3 > len(buf):
        return None
    magic = buf[i]
    if magic == 0xFD:  # MAVLink 2: header 10, payload, crc 2, signature 13 when incompat flag 1
        return 10 + buf[i + 1] + 2 + (13 if buf[i + 2] & 0x01 else 0)
    if magic == 0xFE:  # MAVLink 1
        return 6 + buf[i + 1] + 2
    return None


def read_tlog(path: str | Path) -> TlogReadResult:
    """Every entry of a tlog with its integer µs timestamp; stops at the first damage (a cut entry, a byte
    that starts no frame, a frame whose checksum fails) and says where, rather than guessing past it."""
    path = Path(path)
    data = path.read_bytes()
    res = TlogReadResult(path, size=len(data))
    dec = mav.MAVLink(None)
    dec.robust_parsing = False
    i = 0
    header = bytearray()
    start = bytearray()
    header_done = False
    while i < len(data):
        if i + 8 > len(data):
            res.damage = f"cut inside a timestamp at byte {i} of {len(data)}"
            break
        (ts,) = struct.unpack_from(">Q", data, i)
        n = _frame_length(data, i + 8)
        if n is None:
            res.damage = f"no MAVLink frame at byte {i + 8} of {len(data)} (byte 0x{data[i + 8]:02x})" \
                if i + 8 < len(data) else f"cut after a timestamp at byte {i + 8} of {len(data)}"
            break
        if i + 8 + n > len(data):
            res.damage = f"cut inside a {n}-byte packet at byte {i + 8} of {len(data)}"
            break
        frame = data[i + 8:i + 8 + n]
        try:
            msg = dec.decode(bytearray(frame))
        except Exception as exc:  # noqa: BLE001 - pymavlink raises MAVError and others on a bad frame
            res.damage = f"bad packet at byte {i + 8} of {len(data)}: {exc}"
            break
        i += 8 + n
        res.bytes_read = i
        if not header_done and msg.get_type() == "TUNNEL" and msg.payload_type == PAYLOAD_HEADER:
            header += bytes(msg.payload[:msg.payload_length])
            if msg.payload_length < TUNNEL_BYTES:
                header_done = True
                try:
                    res.header = json.loads(header.decode())
                except ValueError as exc:
                    res.damage = f"header is not valid JSON: {exc}"
                    break
            continue
        if msg.get_type() == "TUNNEL" and msg.payload_type == PAYLOAD_START:
            start += bytes(msg.payload[:msg.payload_length])
            if msg.payload_length < TUNNEL_BYTES:
                try:
                    res.start = json.loads(start.decode())
                except ValueError as exc:
                    res.damage = f"start record is not valid JSON: {exc}"
                    break
                start = bytearray()
                res.entries.append((ts, msg))  # in the stream: replay starts here
            continue
        res.entries.append((ts, msg))
    res.bytes_read = i if res.damage is None else res.bytes_read
    return res


def iter_run(paths: list[str | Path]) -> Iterator[tuple[int, Any]]:
    """The entries of a run's rotated files in order (each file's header skipped)."""
    for p in paths:
        yield from read_tlog(p).entries


def tunnel_text(msg: Any) -> bytes:
    """The payload bytes of a TUNNEL message."""
    return bytes(msg.payload[:msg.payload_length])


def decode_decision(msg: Any) -> dict[str, float]:
    """A CA_DEC record as a dict of `DECISION_FIELDS` (float32 values as float)."""
    return {k: float(v) for k, v in zip(DECISION_FIELDS, msg.data, strict=False)}


def decode_targets(msgs: list[Any], n: int) -> list[dict[str, float]]:
    """The ``n`` targets of a decision from its CA_TGT chunks (in order)."""
    flat: list[float] = []
    for m in msgs:
        flat.extend(m.data[:TARGETS_PER_CHUNK * len(TARGET_FIELDS)])
    out = []
    for i in range(n):
        row = flat[i * len(TARGET_FIELDS):(i + 1) * len(TARGET_FIELDS)]
        d = dict(zip(TARGET_FIELDS, (float(v) for v in row), strict=True))
        d["mmsi"] = int(d.pop("mmsi_hi")) * MMSI_SPLIT + int(d.pop("mmsi_lo"))
        out.append(d)
    return out


def unpack_own(msg: Any):
    """The `OwnState` of a PAYLOAD_OWN record."""
    from companion.core.types import OwnState  # noqa: PLC0415

    t, x, y, vn, ve, psi, r, pos_t, att_t = OWN_STRUCT.unpack(tunnel_text(msg)[:OWN_STRUCT.size])
    return OwnState(t_us=t, x=x, y=y, vn=vn, ve=ve, psi=psi, r=r, pos_t_us=None if pos_t < 0 else pos_t,
                    att_t_us=None if att_t < 0 else att_t)


def unpack_report(msg: Any):
    """The `TargetReport` of a PAYLOAD_REPORT record."""
    from companion.core.types import TargetReport  # noqa: PLC0415

    tid, t, x, y, vn, ve, radius, heading, _, nav, source = REPORT_STRUCT.unpack(tunnel_text(msg)[:REPORT_STRUCT.size])
    return TargetReport(target_id=tid, t_us=t, x=x, y=y, vn=vn, ve=ve, radius=radius, heading=heading,
                        nav_status=nav, source=source.rstrip(b"\0").decode())
