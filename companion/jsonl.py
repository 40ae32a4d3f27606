"""JSON lines on disk: a writer that flushes about once a second of wall time, and a tolerant reader.

Used by the daemon's decision log (``companion run --decisions``) and the SITL vehicle's truth record
(``sitl vehicle --record``): a process killed mid-run leaves whole lines, and a torn last line is skipped on
reading.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


class JsonlWriter:
    """One JSON object per line; buffered, flushed at most about once a second of wall time."""

    def __init__(self, path: str | Path):
        self.f = open(path, "w", buffering=1 << 16)  # noqa: SIM115 - closed by close()
        self._flush_wall = time.monotonic()

    def write(self, row: dict) -> None:
        self.f.write(json.dumps(row) + "\n")
        now = time.monotonic()
        if now - self._flush_wall >= 1.0:
            self._flush_wall = now
            self.f.flush()

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        if not self.f.closed:
            self.f.close()


def read_jsonl(path: str | Path) -> list[dict]:
    """Every whole JSON line of ``path`` (a torn or empty line is skipped)."""
    out = []
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text().splitlines():
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out
