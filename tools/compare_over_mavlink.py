#!/usr/bin/env python3
"""Lockstep vs over-MAVLink, per encounter, every scenario with an [expect] block (docs/results.md).

    python tools/compare_over_mavlink.py [--scenario NAME ...] [--speedup K] [--attempts N]
                                         [--json FILE [--append]] [--markdown FILE]

Per scenario: one lockstep run (sitl.runner.run_lockstep) and one over-MAVLink run (sitl vehicle + companion
run as two processes, sitl.mavlink_run.run_until_valid: the speed-up calibrated now, halved and run again
after an invalid run, at most 3 runs), both tvo with the scenario's seed, fig12_star cut to 360 s as in the
scenario tests. One row per encounter, matched by target and order: CPA (centre distance) and separation
(CPA − r_R − r_o), side at CPA, collision/violation, then the over-MAVLink run's speed-up, daemon loop rate,
telemetry delay p99 (sim time), validity, and whether each run met the scenario's [expect].
Progress and per-scenario wall times go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TEST_DURATION_S = {"fig12_star": 360.0}  # as tests/test_scenarios_paper.py and tests/test_scenarios_over_mavlink.py


def compare(name: str, speedup: float | None = None, method: str = "tvo", attempts: int = 3) -> dict:
    from companion.analysis.metrics import evaluate
    from sitl.expect import unmet
    from sitl.mavlink_run import run_until_valid
    from sitl.runner import run_lockstep
    from sitl.scenario import load_scenario

    sc = load_scenario(name)
    dur = TEST_DURATION_S.get(name)
    w = time.perf_counter()
    lock = evaluate(run_lockstep(sc, method, duration_s=dur), sc.method_config())
    w_lock = time.perf_counter() - w
    w = time.perf_counter()
    log = run_until_valid(sc, method, speedup=speedup, duration_s=dur, attempts=attempts)
    w_mav = time.perf_counter() - w
    mav = evaluate(log, sc.method_config())
    v = log.extra["validity"]

    def enc(e):
        return {"target": e.target_name or str(e.target_id), "id": e.target_id, "type": e.type, "cpa_m": e.cpa_m,
                "sep_m": e.separation_m, "side": e.side, "collision": e.collision,
                "violation": e.violation_reason or ""}

    return {"scenario": name, "lockstep": [enc(e) for e in lock.encounters],
            "mavlink": [enc(e) for e in mav.encounters], "lockstep_unmet": unmet(lock, sc.expect),
            "mavlink_unmet": unmet(mav, sc.expect), "valid": v["valid"], "speedup": v["speedup"],
            "attempts": log.extra["attempts"], "figures": v["figures"],
            "failed": [c["name"] for c in v["checks"] if not c["ok"]], "wall_lockstep_s": w_lock,
            "wall_mavlink_s": w_mav, "sim_s": mav.sim_time_s}


def _pair(res: dict):
    """Encounters of both runs matched by target id and order of opening."""
    used: dict[int, int] = {}
    mav = res["mavlink"]
    rows = []
    for e in res["lockstep"]:
        k = used.get(e["id"], 0)
        same = [m for m in mav if m["id"] == e["id"]]
        used[e["id"]] = k + 1
        rows.append((e, same[k] if k < len(same) else None))
    seen: dict[int, int] = {}
    for e in res["lockstep"]:
        seen[e["id"]] = seen.get(e["id"], 0) + 1
    for m in mav:  # encounters only the over-MAVLink run had
        n = seen.get(m["id"], 0)
        if n > 0:
            seen[m["id"]] = n - 1
        else:
            rows.append((None, m))
    return rows


def markdown(results: list[dict]) -> str:
    def cell(e, key, fmt="{:.2f}"):
        if e is None:
            return "-"
        v = e[key]
        return fmt.format(v) if isinstance(v, float) else str(v)

    def verdict(e):
        if e is None:
            return "(none)"
        return "COLLISION" if e["collision"] else ("violation" if e["violation"] else "ok")

    lines = ["| scenario | target | class | lockstep CPA / sep m | over MAVLink CPA / sep m | side L / M | "
             "verdict L / M | speed-up | loop Hz | telemetry delay p99 ms | valid | [expect] L / M |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        f = r["figures"]
        run = (f"{r['speedup']:g}", f"{f['loop_hz']:.1f}", f"{f['telemetry_delay_p99_ms']:.1f}",
               "yes" if r["valid"] else "NO: " + ", ".join(r["failed"]))
        exp = f"{'met' if not r['lockstep_unmet'] else 'NOT met'} / {'met' if not r['mavlink_unmet'] else 'NOT met'}"
        for i, (lk, mv) in enumerate(_pair(r)):
            e = lk or mv
            first = i == 0
            lines.append(
                f"| {r['scenario'] if first else ''} | {e['target']} | {e['type']} | {cell(lk, 'cpa_m')} / "
                f"{cell(lk, 'sep_m')} | {cell(mv, 'cpa_m')} / {cell(mv, 'sep_m')} | {cell(lk, 'side')} / "
                f"{cell(mv, 'side')} | {verdict(lk)} / {verdict(mv)} | "
                + (" | ".join(run) + f" | {exp} |" if first else " | | | | |"))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", action="append", help="only these (repeatable; default: every one with [expect])")
    p.add_argument("--speedup", type=float, default=None, help="over-MAVLink speed-up (default: calibrated now)")
    p.add_argument("--attempts", type=int, default=3, help="over-MAVLink runs per scenario until a valid one")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.add_argument("--append", action="store_true", help="add to the results already in --json (table of all)")
    p.add_argument("--markdown", metavar="FILE", help="also write the table to FILE")
    args = p.parse_args(argv)
    from sitl.expect import has_expectations
    from sitl.scenario import list_scenarios, load_scenario

    names = args.scenario or [n for n in list_scenarios() if has_expectations(load_scenario(n).expect)]
    results = []
    if args.append and args.json and Path(args.json).exists():
        results = [r for r in json.loads(Path(args.json).read_text()) if r["scenario"] not in names]
    w0 = time.perf_counter()
    for name in names:
        r = compare(name, args.speedup, attempts=args.attempts)
        results.append(r)
        print(f"{name}: speed-up {r['speedup']:g} valid {r['valid']} attempts {r['attempts']}; wall lockstep "
              f"{r['wall_lockstep_s']:.0f} s, over MAVLink {r['wall_mavlink_s']:.0f} s ({r['sim_s']:.0f} sim s); "
              f"[expect] lockstep {r['lockstep_unmet'] or 'met'}, over MAVLink {r['mavlink_unmet'] or 'met'}",
              file=sys.stderr, flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    table = markdown(results)
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")
    print(f"total wall {time.perf_counter() - w0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main())
