"""The true trajectories `sitl vehicle --record FILE` writes, and the reader `sitl.mavlink_run` uses.

JSON lines. The first: ``{"header": {...the world's record_header()...}, "t0_ap": S}`` with ``t0_ap`` the
vehicle (autopilot) time at which the world started. Then one line per ``log_dt_s`` of world time:
``{"t": s, "own": [x, y, vn, ve, psi, u], "tgt": [[x, y, vn, ve, psi, psi_d, u_d], ...], "cmd": [l, r],
"mode": "MANUAL"}`` (local NED of the scenario, SI, radians). Flushed about once a second of wall time, so
a killed vehicle leaves whole lines (a torn last line is skipped on reading).
"""

from __future__ import annotations

from pathlib import Path

from companion.jsonl import JsonlWriter, read_jsonl

__all__ = ["TruthRecorder", "read_jsonl", "read_truth"]


class TruthRecorder(JsonlWriter):
    """The vehicle's truth record: a header line (``start``), then one row per ``log_dt_s`` (``write``)."""

    def __init__(self, path: str | Path):
        super().__init__(path)
        self.log_dt_s = 0.5

    def start(self, header: dict, t0_ap: float) -> None:
        self.log_dt_s = float(header.get("log_dt_s", self.log_dt_s))
        self.write({"header": header, "t0_ap": t0_ap})
        self.flush()


def read_truth(path: str | Path) -> tuple[dict, float, list[dict]]:
    """(header, t0_ap, rows) of a truth record; ValueError when it has no header (the world never started)."""
    lines = read_jsonl(path)
    if not lines or "header" not in lines[0]:
        raise ValueError(f"{path}: no truth record header (did the vehicle's world start?)")
    return lines[0]["header"], float(lines[0]["t0_ap"]), [r for r in lines[1:] if "t" in r]
