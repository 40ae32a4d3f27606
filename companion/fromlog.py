"""A scenario from a log's window (`companion sim --from-log LOG [--t0 S --t1 S]`).

The own ship starts where and as the log has it at ``t0`` (position, heading, speed) and follows the rest
of the recorded route (the flight recorder's start record; for a foreign log, straight to where the boat
was at ``t1``) at the recorded guidance speed (or its mean speed); every target of the window becomes a
``kind = "track"`` vessel that moves exactly along its recorded (interpolated) track. Method and boat are
the log's own (written beside the scenario), else ``default`` / ``otter``. So a sea-trial encounter can be
run again against the plant with any method or parameters.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from companion.reportcli import ReportError, build_runlog


def _fmt(v: float) -> str:
    return repr(round(float(v), 3))


def _pts(a: np.ndarray) -> str:
    return "[" + ", ".join(f"[{_fmt(x)}, {_fmt(y)}]" for x, y in a) + "]"


def scenario_from_log(log_path: Path, out: Path, t0: float | None = None, t1: float | None = None,
                      dt_s: float = 1.0) -> Path:
    """Write the scenario TOML of the log's window [t0, t1] (s from the log's start) to ``out``."""
    log, method, content = build_runlog([log_path], None, None, None, dt_s)
    t = log.t
    t0 = float(t[0]) if t0 is None else float(t0)
    t1 = float(t[-1]) if t1 is None else float(t1)
    if not (t[0] <= t0 < t1 <= t[-1] + 1e-9):
        raise ReportError(f"--t0 {t0:g} / --t1 {t1:g}: the window must lie in the log's 0 .. {t[-1]:.1f} s")
    i0, i1 = int(np.searchsorted(t, t0)), int(np.searchsorted(t, t1, side="right") - 1)
    own = log.own
    p0, v0 = own.p[i0], own.v[i0]
    speed = float(np.hypot(*v0)) if np.all(np.isfinite(v0)) else 0.0
    heading = math.degrees(float(own.psi[i0]))
    u_d = log.u_d[i0:i1 + 1]
    u_d = float(np.nanmean(u_d)) if np.any(np.isfinite(u_d)) else float(np.nanmean(np.hypot(own.v[i0:i1 + 1, 0],
                                                                                              own.v[i0:i1 + 1, 1])))
    route = _route_ahead(log.route if content.start else None, p0, own.p[i1])
    out.parent.mkdir(parents=True, exist_ok=True)
    hdr = (content.header or {}).get("config", {})
    method_ref, boat_ref = "default", "otter"
    if hdr.get("method"):
        (out.parent / f"{out.stem}_method.toml").write_text(hdr["method"])
        method_ref = str(out.parent / f"{out.stem}_method.toml")
    if hdr.get("boat"):
        (out.parent / f"{out.stem}_boat.toml").write_text(hdr["boat"])
        boat_ref = str(out.parent / f"{out.stem}_boat.toml")
    lines = [
        f'# from {log_path.name}, window {t0:.1f} .. {t1:.1f} s (companion sim --from-log)',
        f'name = "{out.stem}"', f'description = "re-run of {log_path.name} {t0:.0f}-{t1:.0f} s"',
        f"method = {method_ref!r}".replace("'", '"'), f"boat = {boat_ref!r}".replace("'", '"'),
        f"duration_s = {_fmt(max(t1 - t0, 1.0))}", "dt_s = 0.01", f"log_dt_s = {_fmt(min(0.5, t1 - t0))}", "seed = 0",
        "", "[own]", "id = 1", f"start = [{_fmt(p0[0])}, {_fmt(p0[1])}]", f"heading_deg = {_fmt(heading)}",
        f"speed_mps = {_fmt(speed)}", f"route = {_pts(route)}",
    ]
    if math.isfinite(u_d) and u_d > 0:
        lines.append(f"u_d_mps = {_fmt(u_d)}")
    n = 0
    for tr in log.targets:
        w = slice(i0, i1 + 1)
        ok = np.all(np.isfinite(tr.p[w]), axis=1)
        if ok.sum() < 2:
            continue
        tt = t[w][ok] - t0
        pp = tr.p[w][ok]
        n += 1
        lines += ["", "[[traffic]]", f"id = {int(tr.vessel_id)}", f'name = "{tr.name}"',
                  f"radius_m = {_fmt(tr.radius)}", f"start = [{_fmt(pp[0, 0])}, {_fmt(pp[0, 1])}]",
                  f"behaviour = {{ kind = \"track\", times_s = [{', '.join(_fmt(x) for x in tt)}], points = {_pts(pp)} }}"]
    if n == 0:
        raise ReportError(f"{log_path}: no target was tracked in the window {t0:g} .. {t1:g} s")
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # what we write must parse
    out.write_text(text)
    return out


def _route_ahead(route: np.ndarray | None, p0: np.ndarray, p_end: np.ndarray) -> np.ndarray:
    """The recorded route's waypoints still ahead of ``p0`` (from the leg nearest to it); else ``p_end``."""
    if route is None or len(route) < 2:
        return np.asarray(p_end, dtype=float).reshape(1, 2)
    best, k_best = math.inf, 1
    for k in range(1, len(route)):
        a, b = route[k - 1], route[k]
        d = b - a
        s = float(np.clip(np.dot(p0 - a, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0))
        dist = float(np.hypot(*(a + s * d - p0)))
        if dist < best:
            best, k_best = dist, k
    return np.asarray(route[k_best:], dtype=float)
