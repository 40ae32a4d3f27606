"""Switch and lazy loader of the compiled avoidance kernels (companion/core/kernels.py).

``import companion.core.tvo`` does not import numba (~0.3 s): ``kernels()`` imports it on the first
avoidance call of a process, which then also loads the compiled code from the cache (~0.6 s; the first
process after an install or a change of kernels.py compiles it, ~10-25 s on a 2-core machine). A daemon
calls ``warm_up()`` at start so that no real tick pays for that.

``COMPANION_JIT=0`` in the environment (or numba not installed) runs the numpy code instead.
"""

from __future__ import annotations

import importlib.util
import math
import os
import time

import numpy as np

__all__ = ["ENABLED", "kernels", "f64", "warm_up"]

ENABLED = os.environ.get("COMPANION_JIT", "1") != "0" and importlib.util.find_spec("numba") is not None

# slots of the parameter vectors (one float64 array per config: a kernel call with few arguments is cheaper)
R_FLOOR, R_W_DCPA, R_W_TCPA, R_D1_EXTRA, R_D2_FACTOR, R_D2_MIN = range(6)
(P_KAPPA, P_K1, P_LAMBDA1, P_RHO1, P_INCLUDE, P_LAMBDA2, P_K2, P_B, P_C, P_STEPS, P_MARGIN, P_SECTOR,
 P_CAP_SEGMENTS, P_CAP_FACTOR, P_TINY, P_REL_EDGE, P_EDGE_EPS) = range(17)

_kernels = None


def kernels():
    """The kernels module (imported, with numba, on first use)."""
    global _kernels
    if _kernels is None:
        from . import kernels as k

        _kernels = k
    return _kernels


def f64(a, shape=None):
    """``a`` as a C-contiguous, writeable float64 array (one compiled specialisation per kernel argument)."""
    a = np.asarray(a, dtype=np.float64)
    if shape is not None and a.shape != shape:
        a = np.broadcast_to(a, shape) if a.size != math.prod(shape) else a.reshape(shape)
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, dtype=np.float64, order="C")
    return a


def warm_up() -> float:
    """Call every kernel once on a tiny scene (loads the compiled code, or compiles it); returns seconds spent.

    Through the public API, so that the argument types are the ones real ticks use. No-op when disabled.
    """
    from companion.config import load_method

    from .risk import assess
    from .selection import Reachable, select_velocity
    from .tvo import avoid, expanded_obstacles
    from .types import TargetSet

    t0 = time.perf_counter()
    if ENABLED:
        cfg = load_method("default")
        tg = TargetSet.of([1, 2], [[50.0, 5.0], [0.5, 0.0]], [[-3.0, 0.0], [0.0, 0.0]], [5.0, 5.0])
        assess(tg.p, -tg.v, tg.radius, 2.0 * tg.radius, cfg.risk)
        v = np.array([2.0, 0.0])
        for mode in ("tvo", "vo"):
            res = avoid(np.zeros(2), v, 0.0, 1.0, tg, v, cfg, 3.0, mode)
            obs = expanded_obstacles(res.obstacles.p_rel, tg.v, res.obstacles.radius_sum, res.risk.mu_comp,
                                     res.risk.chi, res.risk.v_rel_norm, cfg.tvo, 3.0, expand=(mode == "tvo"))
            select_velocity(v, obs, Reachable(3.0, 0.0, cfg.tvo.sector))
            select_velocity(v, obs, Reachable(3.0, 0.0, cfg.tvo.sector), lambda c: c[:, 0] > 0)
    return time.perf_counter() - t0
