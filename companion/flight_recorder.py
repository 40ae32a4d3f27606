"""The daemon's flight recorder and its replay (`companion replay LOG [--check] [--set key=value …]`).

Recording (`DaemonRecording`, attached by ``companion run`` unless ``--no-log``): the daemon's MAVLink link
hands every message it dispatches (``on_message``) and pymavlink every message it packs (send callback) to
the `companion.recording.Recorder`; the AIS line source's lines are recorded as NMEA; the daemon's
"inputs" tap marks the end of each control tick's input gathering (``CA_TICK``) and its "decision" tap
writes the decision record. After start-up, a start record holds what start-up found (route in local NED,
mission seqs, origin, the autopilot's ids, the output's resolved parameters), so replay needs no autopilot.

Replay (`replay`): rebuilds the daemon from the log's header (daemon, method and boat configuration text,
optionally changed by ``--set``) and start record, then for every ``CA_TICK`` dispatches the messages
received since the previous tick into the link at their recorded receive times, gives the AIS decoder the
lines received, and runs `Daemon.tick` at the tick's recorded time. Sent messages (ours) are not inputs:
they are told apart by their source (our sysid/compid, or the GCS sysid the rc_override output sends
with, and our compid). Each replayed decision is encoded as the recorder encodes it (float32) and
compared with the recorded one: with no change to code or configuration the two are equal byte for byte.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.guidance import Route
from companion.core.pipeline import Pipeline
from companion.recording import (
    DECISION_FIELDS,
    PAYLOAD_NMEA,
    PAYLOAD_NMEA_CONT,
    PAYLOAD_START,
    TARGET_FIELDS,
    Recorder,
    RecorderConfig,
    git_commit,
    read_tlog,
    software_version,
    tunnel_text,
)

STATE_FIELD = DECISION_FIELDS.index("state")


class ReplayError(Exception):
    """The log cannot be replayed (no header, no start record, a configuration that no longer loads)."""


# --------------------------------------------------------------------------- recording


def run_header(cfg, time_scale: float) -> dict[str, Any]:
    """The log header of a daemon run: versions and the full configuration text (daemon, method, boat)."""
    from companion.config import resolve  # noqa: PLC0415

    def text(p) -> str | None:
        try:
            return Path(p).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return None

    return {
        "software": "usv-companion", "version": software_version(), "git": git_commit(),
        "kind": "companion run", "time_scale": float(time_scale),
        "config": {"daemon": text(cfg.path) if cfg.path is not None else None,
                   "method": text(resolve(cfg.method)), "boat": text(resolve(cfg.boat, "boats")),
                   "method_name": str(cfg.method), "boat_name": str(cfg.boat)},
    }


class DaemonRecording:
    """Taps one `companion.daemon.Daemon`: call ``attach_link`` when its link is made, ``attach_ais`` when its
    AIS link is open, ``started`` after start-up; it is itself the daemon tap for ticks and decisions."""

    def __init__(self, recorder: Recorder, daemon):
        self.rec = recorder
        self.daemon = daemon
        from companion.daemon_status import STATE_CODES  # noqa: PLC0415

        self._codes = STATE_CODES

    def attach_link(self, link) -> None:
        now = self.daemon.now_us
        prev = link.on_message

        def on_message(msg, t_us, _prev=prev):
            self.rec.received(t_us, msg)
            if _prev is not None:
                _prev(msg, t_us)

        link.on_message = on_message
        if link.conn is not None:
            link.conn.mav.set_send_callback(lambda msg: self.rec.sent(now(), msg))

    def attach_ais(self, ais_link) -> None:
        source = ais_link.source
        poll = source.poll

        def recorded_poll(t_rx_us: int, _poll=poll):
            lines = _poll(t_rx_us)
            for ln in lines:
                self.rec.nmea(t_rx_us, ln)
            return lines

        source.poll = recorded_poll

    def started(self, t_us: int) -> None:
        d = self.daemon
        out = d.output
        self.rec.start(t_us, {
            "route": d.pipeline.guidance.route.waypoints.tolist(), "loop": bool(d.pipeline.guidance.route.loop),
            "leg": int(d.pipeline.guidance.leg), "mission_seqs": list(d.mission_seqs),
            "origin": list(d.link.origin) if d.link.origin is not None else None,
            "target_system": int(d.link.target_system), "target_component": int(d.link.target_component),
            "output": {k: getattr(out, k) for k in ("gcs_sysid", "wp_speed") if hasattr(out, k)},
        })

    def __call__(self, kind: str, t_us: int, record: Any) -> None:
        if kind == "inputs":
            self.rec.tick(t_us)
        elif kind == "decision":
            self.rec.decision(t_us, record, self._codes[self.daemon.fsm.state])


def open_recording(daemon, log_dir: str | Path, **cfg) -> DaemonRecording:
    """A recorder for ``daemon`` writing into ``log_dir`` (its header from the daemon's configuration)."""
    rec = Recorder(RecorderConfig(log_dir=Path(log_dir), **cfg), run_header(daemon.cfg, daemon.time_scale),
                   sysid=daemon.cfg.mavlink.sysid, compid=daemon.cfg.mavlink.compid)
    recording = DaemonRecording(rec, daemon)
    daemon.taps.append(recording)
    return recording


# --------------------------------------------------------------------------- replay


@dataclass
class DecisionDiff:
    tick_t_us: int
    field: str
    recorded: float
    replayed: float


@dataclass
class ReplayResult:
    ticks: int = 0
    decisions_recorded: int = 0
    decisions_replayed: int = 0
    equal: int = 0
    first_diff: DecisionDiff | None = None
    differing: int = 0
    damage: str | None = None
    changed: dict[str, Any] = field(default_factory=dict)
    recorded: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (t_us, float32 record)
    replayed: list[tuple[int, np.ndarray]] = field(default_factory=list)

    @property
    def bit_exact(self) -> bool:
        return self.first_diff is None and self.decisions_recorded == self.decisions_replayed

    def to_dict(self) -> dict[str, Any]:
        fd = None if self.first_diff is None else dataclasses.asdict(self.first_diff)
        return {"ticks": self.ticks, "decisions_recorded": self.decisions_recorded,
                "decisions_replayed": self.decisions_replayed, "equal": self.equal, "differing": self.differing,
                "bit_exact": self.bit_exact, "first_diff": fd, "damage": self.damage, "changed": self.changed}


def decision_vector(diag, state_code: int) -> np.ndarray:
    """A decision as the recorder stores it: CA_DEC's fields then each target's, as float32."""
    from companion.core.colregs import Encounter  # noqa: PLC0415

    head = [diag.v_d[0], diag.v_d[1], diag.v_r[0], diag.v_r[1], diag.u_c, diag.psi_c, state_code,
            float(diag.boxed_in), float(diag.goal_reached), diag.candidates, diag.tau_surge, diag.tau_yaw,
            float(diag.saturated)]
    rows: list[float] = []
    for i in range(len(diag.target_ids)):
        mmsi = int(diag.target_ids[i])
        enc = diag.encounter[i] if i < len(diag.encounter) else "none"
        code = int(Encounter[enc.upper()]) if enc.upper() in Encounter.__members__ else -1
        rows.extend([mmsi // 100_000, mmsi % 100_000, diag.mu_comp[i], diag.tcpa[i], diag.dcpa[i],
                     float(bool(diag.active[i])) if i < len(diag.active) else 0.0, code])
    return np.array(head + rows, dtype=np.float32)


def field_name(index: int) -> str:
    if index < len(DECISION_FIELDS):
        return DECISION_FIELDS[index]
    k = index - len(DECISION_FIELDS)
    return f"target[{k // len(TARGET_FIELDS)}].{TARGET_FIELDS[k % len(TARGET_FIELDS)]}"


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def apply_sets(texts: dict[str, str], sets: Iterable[str]) -> tuple[dict[str, dict], dict[str, Any]]:
    """The header's TOML texts as dicts with ``key=value`` changes applied. A key is a dotted path into the
    method configuration (``tvo.kappa_s=30``), or prefixed ``boat.`` / ``daemon.`` for those files."""
    docs = {k: tomllib.loads(v) for k, v in texts.items()}
    changed: dict[str, Any] = {}
    for s in sets:
        key, sep, value = s.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ReplayError(f"--set {s!r}: expected key=value")
        doc_name, path = "method", key
        for prefix in ("boat.", "daemon."):
            if key.startswith(prefix):
                doc_name, path = prefix[:-1], key[len(prefix):]
        parts = path.split(".")
        node = docs[doc_name]
        for p in parts[:-1]:
            nxt = node.get(p)
            if not isinstance(nxt, dict):
                raise ReplayError(f"--set {key}: no table {p!r} in the {doc_name} configuration")
            node = nxt
        if parts[-1] not in node:
            raise ReplayError(f"--set {key}: no key {parts[-1]!r} in the {doc_name} configuration")
        node[parts[-1]] = _parse_value(value.strip())
        changed[key] = node[parts[-1]]
    return docs, changed


class _NullFile:
    def write(self, buf) -> None:  # replay sends nothing anywhere
        pass


class _ReplayConnection:
    """Stands in for the pymavlink connection in replay: nothing arrives, what is sent goes nowhere."""

    def __init__(self, sysid: int, compid: int):
        from pymavlink import mavutil  # noqa: PLC0415

        self.mav = mavutil.mavlink.MAVLink(_NullFile(), srcSystem=sysid, srcComponent=compid)

    def recv_match(self, *a, **kw):
        return None

    def select(self, timeout):
        return False

    def close(self) -> None:
        pass


class _ReplayLines:
    """The AIS line source in replay: the lines recorded in the tick being replayed."""

    def __init__(self):
        self.pending: list[str] = []

    def poll(self, t_rx_us: int) -> list[str]:
        out, self.pending = self.pending, []
        return out

    def close(self) -> None:
        pass


def _write_configs(docs: dict[str, dict], header_cfg: dict, tmp: Path):
    """Write the (changed) configuration documents as files the loaders read; the daemon config object."""
    from companion.config import ConfigError  # noqa: PLC0415
    from companion.daemon_config import daemon_config_from_dict  # noqa: PLC0415

    method_p, boat_p = tmp / "method.toml", tmp / "boat.toml"
    method_p.write_text(_toml(docs["method"]))
    boat_p.write_text(_toml(docs["boat"]))
    data = dict(docs["daemon"], method=str(method_p), boat=str(boat_p))
    try:
        return daemon_config_from_dict(data, None)
    except ConfigError as exc:
        raise ReplayError(f"the log's daemon configuration: {exc}") from None


def _toml(doc: dict, prefix: str = "") -> str:
    """A minimal TOML writer for configuration dicts (tables, scalars, arrays of scalars/arrays)."""
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + _toml(v, name + ".")
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def replay(paths: list[str | Path], sets: Iterable[str] = ()) -> ReplayResult:
    """Replay a recorded run (its files in order) through the daemon; compare decisions (see the module)."""
    from companion.daemon import Daemon  # noqa: PLC0415
    from companion.links.ais import AISDecoder, AISLink  # noqa: PLC0415
    from companion.links.mavlink_out import make_output  # noqa: PLC0415

    reads = [read_tlog(p) for p in paths]
    first = reads[0]
    if first.header is None:
        raise ReplayError(f"{paths[0]}: no companion header (not a log written by companion run?)")
    texts = first.header.get("config", {})
    if not all(texts.get(k) for k in ("daemon", "method", "boat")):
        raise ReplayError(f"{paths[0]}: the header lacks the daemon/method/boat configuration text")
    docs, changed = apply_sets({k: texts[k] for k in ("daemon", "method", "boat")}, sets)
    t0 = first.t0_epoch_us
    res = ReplayResult(changed=changed, damage=next((r.damage for r in reads if r.damage), None))
    with tempfile.TemporaryDirectory(prefix="companion-replay-") as tmp:
        cfg = _write_configs(docs, texts, Path(tmp))
        clock = {"t_us": 0}
        daemon = Daemon(cfg, clock_ns=lambda: clock["t_us"] * 1000, time_scale=1.0, out=lambda s: None)
        rx = {"t_us": 0}
        from companion.daemon_io import make_link  # noqa: PLC0415

        link = make_link(cfg, lambda: rx["t_us"])
        link.conn = _ReplayConnection(cfg.mavlink.sysid, cfg.mavlink.compid)
        daemon.link = link
        lines = _ReplayLines()
        from companion.daemon_status import STATE_CODES  # noqa: PLC0415

        replayed: list[tuple[int, np.ndarray]] = []
        daemon.taps.append(lambda kind, t, rec: replayed.append((t, decision_vector(rec, STATE_CODES[daemon.fsm.state])))
                           if kind == "decision" else None)
        own_ids: set[tuple[int, int]] = {(cfg.mavlink.sysid, cfg.mavlink.compid)}
        pending_msgs: list[tuple[int, Any]] = []
        nmea_parts: list[bytes] = []
        recorded: list[tuple[int, np.ndarray]] = []
        cur: tuple[int, int, list[float]] | None = None  # (t, n targets, values) of the decision being read
        started = False
        for r in reads:
            for ts, msg in r.entries:
                t = ts - t0
                typ = msg.get_type()
                if typ == "TUNNEL":
                    if msg.payload_type == PAYLOAD_START and not started:
                        _start(daemon, r.start, cfg, make_output, AISLink, AISDecoder, lines)
                        gcs = (r.start.get("output") or {}).get("gcs_sysid")
                        if gcs is not None:
                            own_ids.add((int(gcs), cfg.mavlink.compid))
                        started = True
                    elif msg.payload_type == PAYLOAD_NMEA:
                        nmea_parts.append(tunnel_text(msg))
                    elif msg.payload_type == PAYLOAD_NMEA_CONT and nmea_parts:
                        nmea_parts[-1] += tunnel_text(msg)
                    continue
                if typ == "DEBUG_FLOAT_ARRAY" and msg.name in ("CA_DEC", "CA_TGT"):
                    if msg.name == "CA_DEC":
                        if cur is not None:
                            recorded.append(_record(cur))
                        cur = (t, int(msg.array_id), list(msg.data[:len(DECISION_FIELDS)]))
                    elif cur is not None:
                        cur[2].extend(msg.data[:TARGETS_PER_CHUNK_VALUES])
                    continue
                if typ == "DEBUG_VECT" and msg.name == "CA_TICK":
                    if not started:
                        pending_msgs.clear()
                        nmea_parts.clear()
                        continue
                    for t_rx, m in pending_msgs:
                        rx["t_us"] = t_rx
                        link._dispatch(m)
                    pending_msgs.clear()
                    lines.pending = [p.decode("ascii", errors="replace") for p in nmea_parts]
                    nmea_parts.clear()
                    clock["t_us"] = t
                    rx["t_us"] = t
                    daemon.tick()
                    res.ticks += 1
                    continue
                if (msg.get_srcSystem(), msg.get_srcComponent()) in own_ids:
                    continue  # sent by us: an output, not an input
                pending_msgs.append((t, msg))
        if cur is not None:
            recorded.append(_record(cur))
    res.recorded, res.replayed = recorded, replayed
    res.decisions_recorded, res.decisions_replayed = len(recorded), len(replayed)
    for (tr, vr), (tp, vp) in zip(recorded, replayed, strict=False):
        same = tr == tp and vr.shape == vp.shape and vr.tobytes() == vp.tobytes()
        if same:
            res.equal += 1
            continue
        res.differing += 1
        if res.first_diff is None:
            if tr != tp:
                res.first_diff = DecisionDiff(tr, "t_us", float(tr), float(tp))
            elif vr.shape != vp.shape:
                nf, nt = len(DECISION_FIELDS), len(TARGET_FIELDS)
                res.first_diff = DecisionDiff(tr, "n_targets", float((vr.size - nf) // nt), float((vp.size - nf) // nt))
            else:
                i = int(np.flatnonzero(vr != vp)[0]) if np.any(vr != vp) else 0
                res.first_diff = DecisionDiff(tr, field_name(i), float(vr[i]), float(vp[i]))
    if res.first_diff is None and len(recorded) != len(replayed):
        k = min(len(recorded), len(replayed))
        t = recorded[k][0] if k < len(recorded) else replayed[k][0]
        res.first_diff = DecisionDiff(t, "count", float(len(recorded)), float(len(replayed)))
    return res


TARGETS_PER_CHUNK_VALUES = (58 // len(TARGET_FIELDS)) * len(TARGET_FIELDS)


def _record(cur: tuple[int, int, list[float]]) -> tuple[int, np.ndarray]:
    """A recorded decision (t, n targets, CA_DEC values + CA_TGT chunks) as its float32 vector."""
    t, n, values = cur
    return t, np.array(values[:len(DECISION_FIELDS) + n * len(TARGET_FIELDS)], dtype=np.float32)


def _start(daemon, start: dict | None, cfg, make_output, AISLink, AISDecoder, lines) -> None:
    """Rebuild the daemon's start-up state from the start record."""
    if start is None:
        raise ReplayError("the log has no start record")
    link = daemon.link
    link.origin = tuple(start["origin"]) if start.get("origin") is not None else None
    link.ais.origin = link.origin
    link.target_system = int(start["target_system"])
    link.target_component = int(start["target_component"])
    route = Route(np.array(start["route"], dtype=float), loop=bool(start["loop"]))
    daemon.mission_seqs = list(start["mission_seqs"])
    daemon.pipeline = Pipeline(daemon.method, daemon.boat, route, cfg.pipeline_mode)
    daemon.pipeline.guidance.reset(int(start.get("leg", 0)))
    out = make_output(link, cfg.output)
    for k, v in (start.get("output") or {}).items():
        setattr(out, k, v)
    daemon.output = out
    if cfg.ais_sources.nmea:
        daemon.ais_link = AISLink(lines, AISDecoder.from_config(cfg.ais, link.origin))
