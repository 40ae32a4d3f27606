"""Load (or compile) the avoidance kernels before the first real tick (the daemon and the MAVLink runner call it).

numba compiles ``companion/core/kernels.py`` on the first call of each kernel in the first process after a change
(~10-25 s on a 2-core machine), and later processes load the cached machine code (~0.6 s). ``warm_up`` makes those
first calls on a tiny scene, through ``Pipeline.decide`` with the transition check, the hysteresis and the COLREGS
filter active, so that the argument types are the ones real ticks use.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["warm_up"]


def warm_up() -> float:
    """Run every avoidance stage once on a tiny scene in each mode; returns the seconds spent."""
    from companion.config import load_boat, load_method
    from companion.core.guidance import Route
    from companion.core.pipeline import MODES, Pipeline
    from companion.core.types import OwnState, TargetSet

    t0 = time.perf_counter()
    cfg, boat = load_method("paper"), load_boat("paper_usv")
    tg = TargetSet.of([1, 2, 3], [[6.0, 0.5], [0.0, 5.0], [300.0, 0.0]], [[-0.4, 0.0], [0.0, -0.3], [0.0, 0.0]],
                      [2.0, 2.0, 2.0])
    for mode in MODES:
        pl = Pipeline(cfg, boat, Route([[0.0, 0.0], [100.0, 0.0]]), mode=mode)
        for k in range(3):
            own = OwnState(t_us=k * 1_000_000, x=0.0, y=0.0, psi=0.0, vn=0.4, ve=0.0)
            pl.decide(own, tg)
            pl.decide(own, TargetSet.of([], np.zeros((0, 2)), np.zeros((0, 2)), []))
    return time.perf_counter() - t0
