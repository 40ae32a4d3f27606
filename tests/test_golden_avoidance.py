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


def test_uncompiled_kernels_give_the_same_bits(tmp_path):
    """COMPANION_JIT=0 runs the same kernels as plain Python: the golden units of the small scenes, bit for bit."""
    import os
    import subprocess
    import sys

    script = tmp_path / "nojit.py"
    script.write_text(
        "import numpy as np\n"
        "from tests import golden_avoidance as g\n"
        "g.N_SCENES = 24\n"
        "small = [s for s in g.scenes() if s[2] <= 20]\n"
        "g.scenes = lambda: small\n"
        f"np.savez({str(tmp_path / 'out.npz')!r}, **g.unit_arrays())\n")
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "COMPANION_JIT": "0", "PYTHONPATH": str(root)}
    subprocess.run([sys.executable, str(script)], check=True, env=env, cwd=root, timeout=900)
    with np.load(tmp_path / "out.npz") as z:
        got = dict(z)
    with np.load(GOLDEN / "avoidance_units.npz") as z:
        bad = [k for k in got if not np.array_equal(got[k], z[k], equal_nan=True)]
    assert len(got) > 300 and not bad, bad[:8]
