"""The avoidance path gives the answers recorded before it became one implementation (tests/golden/, issue 11).

Bit for bit: every array of ``tests/golden/*.npz`` (recorded by tools/record_golden.py from commit 1d54ff6, when
the numpy modules, the numba kernels and a frozen reference were three copies of the maths; re-recorded on 0882dfd
for the closed-form tracker and the transition check's tie tolerance, docs/perf-jit.md §5) is recomputed by
``tests/golden_avoidance.py`` and compared with ``np.array_equal`` (NaN equal to NaN). What the arrays are:
see that module's docstring.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests import golden_avoidance as g

GOLDEN = Path(__file__).resolve().parent / "golden"


def _compare(name, arrays):
    with np.load(GOLDEN / f"{name}.npz") as z:
        want = dict(z)
    assert sorted(arrays) == sorted(want)
    bad = []
    for key in sorted(want):
        a, b = arrays[key], want[key]
        same = a.shape == b.shape and (np.array_equal(a, b) if b.dtype.kind in "biuU" else
                                       np.array_equal(a, b, equal_nan=True))
        if not same:
            bad.append(key)
    assert not bad, f"{len(bad)} of {len(want)} arrays differ from the golden ones, first: {bad[:8]}"


def test_units_match_golden():
    _compare("avoidance_units", g.unit_arrays())


@pytest.mark.slow
def test_pipeline_runs_match_golden():
    _compare("avoidance_runs", g.run_arrays())
