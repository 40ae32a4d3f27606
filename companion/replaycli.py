"""`companion replay LOG… [--check] [--set key=value …] [--json FILE]`: a recorded run through the pipeline again.

Exit codes: 0 replayed (with ``--check``: every decision equal byte for byte), 1 ``--check`` found a
difference (the first tick and field are named), 2 a bad argument or a log that cannot be replayed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from companion.replay import ReplayError, replay


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="companion replay",
        description="replay a flight-recorder log (.tlog written by companion run) through the same pipeline "
                    "and compare the decisions with the recorded ones")
    ap.add_argument("logs", nargs="+", metavar="LOG", help="the run's .tlog file(s), in order (rotated parts)")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 unless every decision equals the recorded one byte for byte")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="what-if: change a method parameter (tvo.kappa_s=30), or boat.KEY / daemon.KEY; repeatable")
    ap.add_argument("--no-rerun", action="store_true",
                    help="with --set: compare the decisions only (no closed-loop re-run for CPA and verdicts)")
    ap.add_argument("--json", metavar="FILE", help="write the comparison as JSON to FILE ('-': stdout)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for p in args.logs:
        if not Path(p).is_file():
            print(f"companion replay: {p}: no such file", file=sys.stderr)
            return 2
    try:
        res = replay(args.logs, args.set)
    except ReplayError as exc:
        print(f"companion replay: {exc}", file=sys.stderr)
        return 2
    if res.damage:
        print(f"companion replay: log damaged, replayed up to the damage: {res.damage}", file=sys.stderr)
    if res.incomplete_ticks:
        print(f"companion replay: the recorder kept only part of the AIS lines in {res.incomplete_ticks} ticks "
              "(a flood): the replay cannot be exact there", file=sys.stderr)
    what = f" with {', '.join(f'{k}={v}' for k, v in res.changed.items())}" if res.changed else ""
    print(f"replayed {res.ticks} ticks{what}: {res.decisions_replayed} decisions "
          f"({res.decisions_recorded} recorded), {res.equal} equal, {res.differing} differ")
    if res.first_diff is not None:
        d = res.first_diff
        print(f"first difference at t = {d.tick_t_us / 1e6:.6f} s ({d.tick_t_us} us): {d.field} recorded "
              f"{d.recorded!r}, replayed {d.replayed!r}")
    else:
        print("bit-exact: every decision equals the recorded one byte for byte")
    out = res.to_dict()
    if res.changed and not args.no_rerun:
        from companion.whatif import format_what_if, what_if

        print("what-if: running the encounter in closed loop before and after ...", flush=True)
        try:
            wi = what_if(Path(args.logs[0]), res.header, res.method_cfg,
                         res.boat_cfg if any(k.startswith("boat.") for k in res.changed) else None)
        except Exception as exc:  # noqa: BLE001 - the decision comparison above stands; say why this part failed
            print(f"companion replay: what-if re-run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        else:
            print(format_what_if(wi))
            out["what_if"] = wi
    if args.json:
        text = json.dumps(out, indent=1, default=float)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
    return 1 if args.check and not res.bit_exact else 0
