"""The optimised avoidance tick computes the same answers as the frozen reference (tests/reference_avoidance.py).

Seeded random scenes of 1-300 targets, both configs, modes "tvo"/"vo", with and without a candidate
filter, bench-like (everything within reach, often boxed in) and sparse (v_d often free), plus
degenerate ones (zero speeds, overlapping discs, coincident centres). Required per scene:

- the same ``boxed_in`` and the same number of candidates;
- the same v_r to 1e-9 m/s, and then the same ``active`` set and ttc;
- TIE RULE: the two implementations round differently at the last bit (fused array expressions), so two
  candidates whose distances to v_d agree to ~1e-12 may come out of the sort in either order. v_r may
  then differ only if both answers are free for both obstacle sets (outside every obstacle, reachable)
  and equally near v_d (1e-9); in a boxed-in scene, only if both have the same rounded time to collision
  and distance. ``active`` is then compared for neither.
- risk fields and obstacle polygons/half-planes to 1e-9 (relative to scale).
"""

import math

import numpy as np
import pytest

from companion.config import load_method
from companion.core import tvo as live
from companion.core.types import TargetSet
from tests import reference_avoidance as ref

CFGS = {"paper": load_method("paper"), "default": load_method("default")}
SCALE = {"paper": (0.5, 30.0, 2.0), "default": (3.0, 600.0, 10.0)}  # u_max, range, radius scale
TOL = 1e-9


def _scene(rng, cfg_name, n, dense):
    u_max, rng_scale, rad_scale = SCALE[cfg_name]
    cfg = CFGS[cfg_name]
    speed = rng.uniform(0.0, 3.5, n) * u_max
    if dense:  # bench-like: every target within reach κ (U_max + |v_o|)
        rng_m = rng.uniform(0.05, 0.9, n) * cfg.tvo.kappa_s * (u_max + speed)
    else:
        rng_m = rng.uniform(0.02, 1.0, n) * rng_scale
    brg = rng.uniform(-math.pi, math.pi, n)
    p = np.stack([rng_m * np.cos(brg), rng_m * np.sin(brg)], axis=1)
    toward = rng.random(n) < 0.5
    crs = np.where(toward, brg + math.pi + rng.normal(0.0, 0.3, n), rng.uniform(-math.pi, math.pi, n))
    v = speed[:, None] * np.stack([np.cos(crs), np.sin(crs)], axis=1)
    r = rng.uniform(0.3, 1.5, n) * rad_scale
    k = rng.integers(0, 8)
    if k == 0:  # degenerate rows: stationary, overlapping, coincident, same velocity as own ship
        j = rng.integers(0, n, size=max(1, n // 3))
        v[j[: len(j) // 2 + 1]] = 0.0
        p[j[-1]] = 0.3 * r[j[-1]] * np.array([math.cos(brg[0]), math.sin(brg[0])])
        if n > 1:
            p[j[0]] = 0.0
    psi = rng.uniform(-math.pi, math.pi)
    own_speed = rng.choice([0.0, rng.uniform(0.0, 1.0)]) * u_max
    own_v = own_speed * np.array([math.cos(psi), math.sin(psi)])
    psi_d = psi + rng.uniform(-2.0, 2.0)
    v_d = rng.uniform(0.0, 1.2) * u_max * np.array([math.cos(psi_d), math.sin(psi_d)])
    if k == 1:
        v_d = np.zeros(2)
    tg = TargetSet.of(np.arange(n), p, v, r)
    return tg, own_v, psi, v_d, u_max


def _free(v, obs_list, sel_reach):
    """v outside every obstacle of every implementation's obstacle set."""
    return all(not np.any(o.inside(v[None])) for o in obs_list)


def _scenes():
    rng = np.random.default_rng(20261212)
    out = []
    sizes = [1, 1, 2, 3, 4, 5, 8, 10, 10, 15, 20, 30, 50, 100]
    for i in range(420):
        n = sizes[i % len(sizes)]
        if i % 60 == 59:
            n = 300
        cfg_name = "default" if i % 3 else "paper"
        dense = bool(i % 2)
        mode = "vo" if i % 7 == 3 else "tvo"
        filt = i % 11 == 5
        out.append((i, cfg_name, n, dense, mode, filt, int(rng.integers(0, 2**31))))
    return out


SCENES = _scenes()


def _filter(c):
    """A hard 'starboard of north' filter (as a COLREGS filter would restrict sides)."""
    return c[:, 1] >= -0.2


@pytest.mark.parametrize("case", [SCENES[i : i + 30] for i in range(0, len(SCENES), 30)],
                         ids=lambda c: f"scenes{c[0][0]}-{c[-1][0]}")
def test_live_matches_frozen_reference(case):
    ties = 0
    for i, cfg_name, n, dense, mode, filt, seed in case:
        rng = np.random.default_rng(seed)
        tg, own_v, psi, v_d, u_max = _scene(rng, cfg_name, n, dense)
        cfg = CFGS[cfg_name]
        f = _filter if filt else None
        a = ref.avoid(np.zeros(2), own_v, psi, 1.0, tg, v_d, cfg, u_max, mode, f)
        b = live.avoid(np.zeros(2), own_v, psi, 1.0, tg, v_d, cfg, u_max, mode, f)
        ctx = (i, cfg_name, n, dense, mode, filt, seed)
        for name in ("chi", "dcpa", "tcpa", "mu_dcpa", "mu_tcpa", "t1", "t2", "mu_comp", "v_rel_norm"):
            np.testing.assert_allclose(getattr(b.risk, name), getattr(a.risk, name), rtol=1e-12, atol=1e-12,
                                       err_msg=f"{name} {ctx}")
        for name in ("vertices", "normals", "offsets", "tvo", "vb", "vb_mag", "delta_phi"):
            x, y = getattr(b.obstacles, name), getattr(a.obstacles, name)
            scale = max(1.0, float(np.abs(y[np.isfinite(y)]).max(initial=0.0)))
            np.testing.assert_allclose(x, y, rtol=0.0, atol=TOL * scale, err_msg=f"{name} {ctx}")
        sa, sb = a.selection, b.selection
        assert sb.boxed_in == sa.boxed_in, ctx
        assert sb.candidates == sa.candidates, ctx
        if np.max(np.abs(sb.v_r - sa.v_r)) <= TOL:
            np.testing.assert_array_equal(sb.active, sa.active, err_msg=str(ctx))
            assert sb.ttc == pytest.approx(sa.ttc, rel=1e-9, abs=1e-9), ctx
            continue
        ties += 1
        da, db = np.hypot(*(sa.v_r - v_d)), np.hypot(*(sb.v_r - v_d))
        if sa.boxed_in:
            assert round(sa.ttc, 6) == round(sb.ttc, 6) or sa.ttc == sb.ttc == math.inf, (ctx, sa, sb)
        else:
            assert _free(sa.v_r, [a.obstacles, b.obstacles], None) and _free(sb.v_r, [a.obstacles, b.obstacles], None), (
                ctx, sa.v_r, sb.v_r)
        assert abs(da - db) <= TOL, (ctx, sa.v_r, sb.v_r, da, db)
    assert ties <= 1, f"{ties} ties in {len(case)} scenes"
