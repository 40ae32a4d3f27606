"""The compiled kernels (companion/core/kernels.py) give the numpy code's answers, stage by stage.

On every third of the 420 seeded scenes of test_avoid_equivalence: risk, obstacles and selection from the kernels against
the same functions with the kernels switched off (the numpy, equation-by-equation code), and the fused
``avoid`` against the three stages called one by one (what the pipeline does). Same tie rule as there.
"""

import math

import numpy as np
import pytest

from companion.core import jit, selection, tvo
from companion.core.risk import assess, d1_d2
from tests.test_avoid_equivalence import CFGS, SCENES, TOL, _scene

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="numba kernels disabled")


def _numpy(monkeypatch, fn, *args, **kw):
    with monkeypatch.context() as m:
        m.setattr(jit, "ENABLED", False)
        return fn(*args, **kw)


def _same_selection(a, b, v_d, obs, ctx):
    """True when v_r agrees; False for an allowed tie (both free and equally near v_d)."""
    assert b.boxed_in == a.boxed_in, ctx
    assert b.candidates == a.candidates, ctx
    if np.max(np.abs(b.v_r - a.v_r)) <= TOL:
        np.testing.assert_array_equal(b.active, a.active, err_msg=str(ctx))
        assert b.ttc == pytest.approx(a.ttc, rel=1e-9, abs=1e-9), ctx
        return True
    if a.boxed_in:
        assert round(a.ttc, 6) == round(b.ttc, 6) or a.ttc == b.ttc == math.inf, ctx
    else:
        assert not obs.inside(a.v_r[None]).any() and not obs.inside(b.v_r[None]).any(), ctx
    assert abs(np.hypot(*(a.v_r - v_d)) - np.hypot(*(b.v_r - v_d))) <= TOL, ctx
    return False


@pytest.mark.parametrize("case", [SCENES[i : i + 210 : 3] for i in range(0, len(SCENES), 210)],
                         ids=lambda c: f"scenes{c[0][0]}-{c[-1][0]}")
def test_kernels_match_the_numpy_code(case, monkeypatch):
    ties = 0
    for i, cfg_name, n, dense, mode, _filt, seed in case:
        rng = np.random.default_rng(seed)
        tg, own_v, psi, v_d, u_max = _scene(rng, cfg_name, n, dense)
        cfg = CFGS[cfg_name]
        ctx = (i, cfg_name, n, dense, mode, seed)
        p_rel, v_rel = tg.p - 0.0, own_v - tg.v
        d1, d2 = d1_d2(1.0, tg.radius, cfg.risk)
        rk, rn = assess(p_rel, v_rel, d1, d2, cfg.risk), _numpy(monkeypatch, assess, p_rel, v_rel, d1, d2, cfg.risk)
        for name in ("chi", "dcpa", "tcpa", "mu_dcpa", "mu_tcpa", "t1", "t2", "mu_comp", "v_rel_norm"):
            np.testing.assert_allclose(getattr(rk, name), getattr(rn, name), rtol=1e-12, atol=1e-12,
                                       err_msg=f"{name} {ctx}")
        args = (p_rel, tg.v, 1.0 + tg.radius + cfg.tvo.margin_m, rn.mu_comp, rn.chi, rn.v_rel_norm, cfg.tvo, u_max)
        expand = mode == "tvo"
        ok = tvo.expanded_obstacles(*args, expand=expand)
        on = _numpy(monkeypatch, tvo.expanded_obstacles, *args, expand=expand)
        for name in ("vertices", "normals", "offsets", "tvo", "vb", "vb_mag", "delta_phi", "p_rel", "v_o", "radius_sum"):
            x, y = getattr(ok, name), getattr(on, name)
            scale = max(1.0, float(np.abs(y[np.isfinite(y)]).max(initial=0.0)))
            np.testing.assert_allclose(x, y, rtol=0.0, atol=TOL * scale, err_msg=f"{name} {ctx}")
        reach = selection.Reachable(u_max=u_max, heading=psi, sector_half_width=cfg.tvo.sector)
        sk = selection.select_velocity(v_d, on, reach)
        sn = _numpy(monkeypatch, selection.select_velocity, v_d, on, reach)
        ties += not _same_selection(sn, sk, v_d, on, ctx)
        # the fused tick is the three stages in one call: bit for bit
        res = tvo.avoid(np.zeros(2), own_v, psi, 1.0, tg, v_d, cfg, u_max, mode)
        np.testing.assert_array_equal(res.obstacles.vertices, ok.vertices, err_msg=str(ctx))
        staged = selection.select_velocity(v_d, ok, reach)
        np.testing.assert_array_equal(res.v_r, staged.v_r, err_msg=str(ctx))
        np.testing.assert_array_equal(res.selection.active, staged.active, err_msg=str(ctx))
        assert (res.selection.boxed_in, res.selection.candidates, res.selection.ttc) == (
            staged.boxed_in, staged.candidates, staged.ttc), ctx
    assert ties <= 2, f"{ties} ties in {len(case)} scenes"


def test_filtered_free_test_matches_the_numpy_code(monkeypatch):
    """With a candidate filter selection runs the numpy driver; its free test is compiled: same answers."""
    cfg = CFGS["default"]
    for _i, cfg_name, n, dense, mode, _filt, seed in SCENES[5::11]:
        rng = np.random.default_rng(seed)
        tg, own_v, psi, v_d, u_max = _scene(rng, cfg_name, n, dense)
        cfg = CFGS[cfg_name]
        filt = lambda c: c[:, 1] >= -0.2  # noqa: E731
        a = tvo.avoid(np.zeros(2), own_v, psi, 1.0, tg, v_d, cfg, u_max, mode, filt)
        b = _numpy(monkeypatch, tvo.avoid, np.zeros(2), own_v, psi, 1.0, tg, v_d, cfg, u_max, mode, filt)
        assert a.selection.boxed_in == b.selection.boxed_in and a.selection.candidates == b.selection.candidates
        assert np.max(np.abs(a.v_r - b.v_r)) <= TOL or abs(np.hypot(*(a.v_r - v_d)) - np.hypot(*(b.v_r - v_d))) <= TOL


def test_bad_input_still_raises_the_numpy_message():
    cfg = CFGS["default"]
    tg = _scene(np.random.default_rng(1), "default", 3, True)[0]
    tg.p[1, 0] = np.nan
    with pytest.raises(ValueError, match="targets.p"):
        tvo.avoid(np.zeros(2), np.zeros(2), 0.0, 1.0, tg, np.ones(2), cfg, 3.0)
    tg.p[1, 0] = 1.0
    with pytest.raises(ValueError, match="u_max"):
        tvo.avoid(np.zeros(2), np.zeros(2), 0.0, 1.0, tg, np.ones(2), cfg, -1.0)


def test_warm_up_runs():
    assert jit.warm_up() >= 0.0
