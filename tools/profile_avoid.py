"""Where the avoidance tick's time goes: risk / obstacles / selection split and the cProfile top.

    python tools/profile_avoid.py [N ...]        (default 1 10 100; bench scenes of companion.bench)

COMPANION_JIT=0 profiles the same kernels run as plain Python. Timings are reported, never asserted.
"""

from __future__ import annotations

import cProfile
import io
import pstats
import sys
import time

import numpy as np

from companion.bench import _scene
from companion.config import load_method
from companion.core import risk as riskm
from companion.core import selection as selm
from companion.core import tvo
from companion.core.tvo import avoid
from companion.core.types import TargetSet


def main(sizes) -> None:
    cfg = load_method("default")
    u_max = 3.0
    own_v = np.array([2.0, 0.0])
    for n in sizes:
        rng = np.random.default_rng(0)
        scenes = [TargetSet.of(np.arange(n), *_scene(n, rng, cfg, u_max, 1.5, False)) for _ in range(200)]
        avoid(np.zeros(2), own_v, 0.0, 1.5, scenes[0], own_v, cfg, u_max, "tvo")
        tr, to, ts, tt = [], [], [], []
        for tg in scenes:
            t0 = time.perf_counter_ns()
            p_rel, v_rel = tg.p - 0.0, own_v - tg.v
            d1, d2 = riskm.d1_d2(1.5, tg.radius, cfg.risk)
            r = riskm.assess(p_rel, v_rel, d1, d2, cfg.risk)
            t1 = time.perf_counter_ns()
            obs = tvo.expanded_obstacles(p_rel, tg.v, 1.5 + tg.radius + cfg.tvo.margin_m, r.mu_comp, r.chi,
                                         r.v_rel_norm, cfg.tvo, u_max)
            t2 = time.perf_counter_ns()
            selm.select_velocity(own_v, obs, selm.Reachable(u_max, 0.0, cfg.tvo.sector))
            t3 = time.perf_counter_ns()
            avoid(np.zeros(2), own_v, 0.0, 1.5, tg, own_v, cfg, u_max, "tvo")
            t4 = time.perf_counter_ns()
            tr.append(t1 - t0)
            to.append(t2 - t1)
            ts.append(t3 - t2)
            tt.append(t4 - t3)
        med = lambda x: np.median(x) / 1e3  # noqa: E731
        print(f"N={n}: risk {med(tr):.0f} us, obstacles {med(to):.0f} us, selection {med(ts):.0f} us, "
              f"avoid {med(tt):.0f} us (medians)")
        pr = cProfile.Profile()
        pr.enable()
        for tg in scenes:
            avoid(np.zeros(2), own_v, 0.0, 1.5, tg, own_v, cfg, u_max, "tvo")
        pr.disable()
        s = io.StringIO()
        ps = pstats.Stats(pr, stream=s).sort_stats("tottime")
        ps.print_stats(15)
        print("\n".join(line for line in s.getvalue().splitlines() if line.strip()))
        print(f"  Python-level function calls per tick: {sum(v[1] for v in ps.stats.values()) / len(scenes):.0f}")


if __name__ == "__main__":
    main([int(x) for x in sys.argv[1:]] or [1, 10, 100])
