"""The switch between compiled and plain-Python avoidance kernels (companion/core/kernels.py).

``njit`` compiles a kernel with numba (``cache=True``: machine code is cached in ``__pycache__``; the first
process after a change of kernels.py compiles it, ~10-25 s on a 2-core machine). With ``COMPANION_JIT=0`` in the
environment, or numba not installed, ``njit`` returns the function unchanged, so the very same kernels run
as plain Python (for debugging and coverage; slow). ``NUMBA_DISABLE_JIT=1`` has the same effect through numba.
"""

from __future__ import annotations

import importlib.util
import os

__all__ = ["ENABLED", "njit"]

ENABLED = os.environ.get("COMPANION_JIT", "1") != "0" and importlib.util.find_spec("numba") is not None


def njit(fn):
    """``numba.njit(cache=True)(fn)`` when compiling is on, else ``fn`` itself."""
    if not ENABLED:
        return fn
    import numba

    return numba.njit(cache=True)(fn)
