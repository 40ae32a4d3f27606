#!/usr/bin/env python3
"""Record the avoidance path's golden outputs (tests/golden/*.npz) from the code as it is now.

    PYTHONPATH=$PWD python tools/record_golden.py [--units] [--runs]

Writes ``tests/golden/avoidance_units.npz`` (risk, obstacles, selections of seeded random scenes) and
``tests/golden/avoidance_runs.npz`` (every ``Pipeline.decide`` of short lockstep runs of paper scenarios), both
built by ``tests/golden_avoidance.py``; ``tests/test_golden_avoidance.py`` asserts them bit for bit. Re-record
only on a deliberate change of the method's answers, and say in the commit why the answers changed.
The files were first recorded before issue 11 (one avoidance implementation), on commit 1d54ff6, and re-recorded
on 0882dfd (the tracker's closed-form update; the transition check's rounding-tie tolerance): docs/perf-jit.md §5.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    sys.path.insert(0, str(ROOT))
    from tests import golden_avoidance as g

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--units", action="store_true", help="only the random scenes")
    ap.add_argument("--runs", action="store_true", help="only the scenario runs")
    args = ap.parse_args(argv)
    both = not (args.units or args.runs)
    out_dir = ROOT / "tests" / "golden"
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, fn, on in (("avoidance_units", g.unit_arrays, args.units or both),
                         ("avoidance_runs", g.run_arrays, args.runs or both)):
        if not on:
            continue
        t0 = time.perf_counter()
        arrays = fn()
        import numpy as np

        np.savez_compressed(out_dir / f"{name}.npz", **arrays)
        print(f"{name}: {len(arrays)} arrays in {time.perf_counter() - t0:.1f} s -> {out_dir / (name + '.npz')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
