"""`companion fuzz [--cases N] [--json] [--seed S] [--target KIND]`: fuzz the daemon's inputs in-process.

Targets (one module each): ``mavlink`` (companion/fuzz_mavlink.py: datagrams to a real `MavlinkLink` over
127.0.0.1, then the daemon's input gathering, tracker, pipeline and PWM), ``nmea`` (companion/fuzz_ais.py:
datagrams to the real AIS UDP link, decoder and tracker, and the pipeline), ``config`` and ``scenario``
(companion/fuzz_config.py: mutated shipped TOML through the real loaders).

Driver: hypothesis. Each hypothesis example draws a batch seed (for a local ``random.Random``: hypothesis's own
random is a draw per call, far too slow for 100,000 cases) and lists of wild integers and
floats (hypothesis's edge values: NaN, ±Inf, 0, extremes) and runs a batch of ``BATCH`` cases from them, so
that hypothesis's per-example cost is paid once per batch; ``--seed`` makes a run repeatable. A case is a
*crash* when the code under test raised anything other than its documented rejection, or a check failed
(thruster command finite and in [-1, 1], PWM in range, targets finite, a ConfigError is one line naming the
file). The first crashing input of each target is saved (``fuzz-crash-KIND.bin`` in ``--crash-dir``) with its
traceback (``.txt``); the command exits 1 when any target crashed, 0 otherwise.

hypothesis is an optional dependency (``pip install 'usv-companion[fuzz]'``, also in ``[test]``); without it
the command says so in one line and exits 2.
"""

from __future__ import annotations

import json
import logging
import math
import random
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from companion.cliargs import ArgParser, fail, nonneg_int, positive_int

KINDS = ("mavlink", "nmea", "config", "scenario")
SHARE = {"mavlink": 0.45, "nmea": 0.35, "config": 0.12, "scenario": 0.08}  # of --cases
BATCH = 25
DEFAULT_CASES = 100_000


@dataclass
class KindResult:
    kind: str
    cases: int = 0
    rejected: int = 0
    crashes: int = 0
    seconds: float = 0.0
    first_crash: str | None = None  # saved input file
    first_error: str | None = None  # its exception, one line
    errors: dict[str, int] = field(default_factory=dict)  # exception type: count
    findings: dict[str, int] = field(default_factory=dict)  # counted properties that are not crashes


def _target(kind: str):
    if kind == "mavlink":
        from companion.fuzz_mavlink import MavlinkTarget

        return MavlinkTarget()
    if kind == "nmea":
        from companion.fuzz_ais import NmeaTarget

        return NmeaTarget()
    from companion.fuzz_config import ConfigTarget, ScenarioTarget

    return ConfigTarget() if kind == "config" else ScenarioTarget()


def fuzz_kind(kind: str, cases: int, seed: int, crash_dir: Path, progress=None) -> KindResult:
    """Run ``cases`` cases of one target; returns its counts (crashes are caught, counted and saved)."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed
    from hypothesis import strategies as st

    from companion.fuzz_mavlink import Wild

    res = KindResult(kind)
    target = _target(kind)
    t0 = time.perf_counter()
    last = [t0]

    def one(data: bytes) -> None:
        try:
            ok = target.run(data)
        except Exception as exc:  # noqa: BLE001 - that is what we are looking for
            res.crashes += 1
            name = type(exc).__name__
            res.errors[name] = res.errors.get(name, 0) + 1
            if res.first_crash is None:
                crash_dir.mkdir(parents=True, exist_ok=True)
                path = crash_dir / f"fuzz-crash-{kind}.bin"
                path.write_bytes(data)
                path.with_suffix(".txt").write_text(traceback.format_exc())
                res.first_crash, res.first_error = str(path), f"{name}: {exc}"[:300]
            for k, v in getattr(target, "findings", {}).items():
                res.findings[k] = res.findings.get(k, 0) + v
            try:
                target.close()
            finally:
                _reset(target)
            return
        if not ok:
            res.rejected += 1

    def _reset(old) -> None:
        nonlocal target
        target = _target(kind)

    ints = st.lists(st.integers(min_value=-(2**64), max_value=2**64), max_size=8)
    floats = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=8)

    @settings(max_examples=max(1, math.ceil(cases / BATCH)), database=None, deadline=None, phases=(Phase.generate,),
              suppress_health_check=list(HealthCheck), derandomize=False)
    @given(st.integers(min_value=0, max_value=2**64 - 1), ints, floats)
    def body(batch_seed, wild_ints, wild_floats):
        if res.cases >= cases:
            return
        target.baseline()
        wild = Wild(random.Random(batch_seed), wild_ints, wild_floats)
        for _ in range(min(BATCH, cases - res.cases)):
            try:
                data = target.make(wild)
            except Exception as exc:  # noqa: BLE001 - a generator bug is not a finding of the code under test
                raise RuntimeError(f"fuzz generator ({kind}) failed: {exc}") from exc
            res.cases += 1
            one(data)
        now = time.perf_counter()
        if progress is not None and now - last[0] >= 5.0:
            last[0] = now
            progress(res, now - t0, cases)

    try:
        rounds = 0
        while res.cases < cases and rounds < 50:  # hypothesis may stop early; go on with the next seed
            hseed(seed + rounds)(body)()
            rounds += 1
    finally:
        for k, v in getattr(target, "findings", {}).items():
            res.findings[k] = res.findings.get(k, 0) + v
        target.close()
    res.seconds = round(time.perf_counter() - t0, 2)
    return res


def _progress(res: KindResult, elapsed: float, total: int) -> None:
    rate = res.cases / elapsed if elapsed > 0 else 0.0
    print(f"fuzz: {res.kind} {res.cases}/{total} cases, rejected {res.rejected}, crashes {res.crashes} "
          f"({rate:.0f} cases/s)", file=sys.stderr, flush=True)


def split_cases(total: int, kinds: tuple[str, ...]) -> dict[str, int]:
    """``total`` cases over ``kinds`` by SHARE (each at least 1)."""
    share = sum(SHARE[k] for k in kinds)
    n = {k: max(1, int(total * SHARE[k] / share)) for k in kinds}
    n[kinds[0]] += max(0, total - sum(n.values()))
    return n


def build_parser() -> ArgParser:
    p = ArgParser(prog="companion fuzz", description="Fuzz the daemon's inputs in-process: MAVLink receive path, "
                  "AIS NMEA path, config and scenario loaders. Exit 1 if anything crashed.")
    p.add_argument("--cases", type=positive_int, default=DEFAULT_CASES,
                   help=f"total cases over the targets (default {DEFAULT_CASES})")
    p.add_argument("--seed", type=nonneg_int, default=0, help="hypothesis seed (default 0: repeatable)")
    p.add_argument("--target", choices=KINDS, action="append",
                   help="only this target (repeatable; default all: " + ", ".join(KINDS) + ")")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--crash-dir", default=".", help="where the first crashing input of a target is saved (.)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        return fail("companion fuzz", "needs hypothesis: pip install 'usv-companion[fuzz]' (or pip install hypothesis)")
    logging.disable(logging.WARNING)  # the code under test logs every rejection; the counts are the output
    kinds = tuple(dict.fromkeys(args.target)) if args.target else KINDS
    crash_dir = Path(args.crash_dir)
    t0 = time.perf_counter()
    results = [fuzz_kind(k, n, args.seed, crash_dir, None if args.quiet else _progress)
               for k, n in split_cases(args.cases, kinds).items()]
    total = {"cases": sum(r.cases for r in results), "rejected": sum(r.rejected for r in results),
             "crashes": sum(r.crashes for r in results), "seconds": round(time.perf_counter() - t0, 2)}
    if args.json:
        print(json.dumps({"seed": args.seed, "kinds": [asdict(r) for r in results], "total": total}))
    else:
        print(f"{'input':10s} {'cases':>8s} {'rejected':>9s} {'crashes':>8s} {'seconds':>8s}")
        for r in results:
            print(f"{r.kind:10s} {r.cases:8d} {r.rejected:9d} {r.crashes:8d} {r.seconds:8.1f}")
        print(f"{'total':10s} {total['cases']:8d} {total['rejected']:9d} {total['crashes']:8d} {total['seconds']:8.1f}")
        for r in results:
            for k, v in sorted(r.findings.items()):
                print(f"{r.kind}: {k}: {v}")
            if r.first_crash:
                print(f"{r.kind}: first crash {r.first_error} -- input saved to {r.first_crash} "
                      f"(traceback {Path(r.first_crash).with_suffix('.txt')})")
    return 1 if total["crashes"] else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
