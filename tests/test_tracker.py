"""Target tracker: irregular reports, rejections by reason, staleness, idempotent predict, radius inflation."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from companion.config import load_method
from companion.core import tracker as trk
from companion.core.tracker import Tracker
from companion.core.types import US, TargetReport

CFG = load_method("paper").tracker  # default radius 2 m, max age 60 s, max speed 30, range 20 km, inflate 0
SEA = load_method("default").tracker  # inflate 1 sigma


def rep(tid=1, t_s=0.0, x=100.0, y=-50.0, vn=1.0, ve=0.5, **kw):
    return TargetReport(target_id=tid, t_us=int(round(t_s * US)), x=x, y=y, vn=vn, ve=ve, **kw)


def test_constant_velocity_target_irregular_reports_predicted_at_ticks():
    rng = np.random.default_rng(42)
    p0, v = np.array([300.0, -200.0]), np.array([-3.0, 4.0])  # 5 m/s
    tr = Tracker(SEA)  # sea scale noise: 5 m position, 0.3 m/s velocity
    t_rep, t = [], 0.0
    while t < 900.0:
        t_rep.append(t)
        t += rng.uniform(2.0, 30.0)
    errs, verrs, naive = [], [], []
    k, last = 0, None
    for tick in np.arange(0.0, 900.0, 1.0):
        while k < len(t_rep) and t_rep[k] <= tick:
            tk = t_rep[k]
            p = p0 + v * tk + rng.normal(0, SEA.pos_sigma_m, 2)
            vel = v + rng.normal(0, SEA.vel_sigma_mps, 2)
            assert tr.report(rep(7, tk, p[0], p[1], vel[0], vel[1]))
            last = (tk, p, vel)
            k += 1
        ts = tr.predict(int(round(tick * US)))
        if tick > 120.0:  # after a few reports the velocity has converged
            errs.append(np.hypot(*(ts.p[0] - (p0 + v * tick))))
            verrs.append(np.hypot(*(ts.v[0] - v)))
            naive.append(np.hypot(*(last[1] + last[2] * (tick - last[0]) - (p0 + v * tick))))
    rms = {k: float(np.sqrt(np.mean(np.square(e)))) for k, e in (("p", errs), ("v", verrs), ("naive", naive))}
    # 5 m / 0.3 m/s report noise, up to 30 s of extrapolation, 0.05 m/s^2 process noise (velocity is
    # forgotten within ~30 s): errors of a few metres and tenths of a m/s, better than extrapolating the
    # last raw report
    assert rms["p"] < 10.0 and max(errs) < 35.0
    assert rms["v"] < 0.45 and max(verrs) < 1.2
    assert rms["p"] < rms["naive"]
    assert tr.rejected == {} and tr.tracks[7].n_reports == len(t_rep)


def test_rejections_counted_by_reason():
    tr = Tracker(CFG, own_id=99)
    assert tr.report(rep(1, 10.0))
    bad = [
        (rep(99, 11.0), "own"),
        (rep(2, 11.0, x=np.nan), "nan"),
        (rep(2, 11.0, vn=np.inf), "nan"),
        (rep(2, 11.0, vn=25.0, ve=20.0), "speed"),  # 32 m/s > 30
        (rep(2, 11.0, x=20000.0, y=300.0), "range"),
        (rep(1, 9.0), "out_of_order"),
        (rep(1, 10.0), "out_of_order"),  # exact repeat (e.g. AIS_VESSEL re-sent)
    ]
    for r, _ in bad:
        assert not tr.report(r)
    tr.predict(200 * US)  # the tracker has now seen t = 200 s
    assert not tr.report(rep(3, 139.0))  # 61 s older than the newest time, max age 60 s
    assert tr.report(rep(3, 141.0))
    assert tr.rejected == {"own": 1, "nan": 2, "speed": 1, "range": 1, "out_of_order": 2, "stale": 1}
    assert sorted(tr.tracks) == [1, 3] and tr.accepted == 2


def test_drop_stale_and_coasting():
    tr = Tracker(CFG)
    tr.report(rep(1, 0.0))
    tr.report(rep(2, 40.0))
    assert tr.coasting(int(50 * US)) == [1]  # coast 30 s
    assert tr.drop_stale(int(60 * US)) == []  # exactly max age: kept
    assert tr.drop_stale(int(61 * US)) == [1]
    assert sorted(tr.tracks) == [2] and len(tr.predict(int(61 * US))) == 1
    assert tr.drop_stale(int(101 * US) + 1) == [2] and len(tr.predict(int(102 * US))) == 0


def test_predict_is_idempotent_and_leaves_filters_alone():
    tr = Tracker(SEA)
    tr.report(rep(1, 0.0))
    tr.report(rep(1, 10.0, x=110.0, y=-45.0))
    tr.report(rep(2, 5.0, x=-30.0, y=20.0, vn=0.0, ve=-2.0))
    x0 = {i: t.kf.x.copy() for i, t in tr.tracks.items()}
    a = tr.predict(int(25 * US))
    tr.predict(int(400 * US))
    b = tr.predict(int(25 * US))
    for f in ("ids", "p", "v", "radius", "nav_status"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    for i, t in tr.tracks.items():
        assert np.array_equal(t.kf.x, x0[i]) and t.t_us in (5 * US, 10 * US)
    assert a.ids.tolist() == [1, 2]
    assert a.p[1] == pytest.approx([-30.0, 20.0 - 2.0 * 20.0])  # first report only: pure extrapolation


def test_vectorised_predict_matches_filterpy():
    tr = Tracker(SEA)
    tr.report(rep(1, 0.0))
    tr.report(rep(1, 12.0, x=113.0, y=-43.0, vn=1.1, ve=0.6))
    kf = copy.deepcopy(tr.tracks[1].kf)
    dt = 17.5
    kf.predict(F=trk._F(dt), Q=trk._Q(dt, SEA.accel_sigma_mps2**2))
    ts = tr.predict(int((12.0 + dt) * US))
    assert ts.p[0] == pytest.approx(kf.x[:2].ravel())
    assert ts.v[0] == pytest.approx(kf.x[2:].ravel())
    sigma = np.sqrt(np.linalg.eigvalsh(kf.P[:2, :2]).max())
    assert ts.radius[0] == pytest.approx(SEA.default_radius_m + SEA.inflate_sigmas * sigma)


def test_radius_default_reported_and_kept():
    tr = Tracker(CFG)  # no inflation
    tr.report(rep(1, 0.0))
    assert tr.predict(0).radius.tolist() == [CFG.default_radius_m]
    tr.report(rep(1, 5.0, x=105.0, y=-47.5, radius=7.5))
    assert tr.predict(5 * US).radius.tolist() == [7.5]
    tr.report(rep(1, 10.0, x=110.0, y=-45.0))  # no dimensions this time: keep 7.5
    assert tr.predict(10 * US).radius.tolist() == [7.5]
    tr.report(rep(2, 10.0, radius=12.0))
    assert tr.predict(10 * US).radius.tolist() == [7.5, 12.0]


def test_inflation_grows_with_time_since_report():
    tr = Tracker(dataclasses.replace(CFG, inflate_sigmas=2.0))
    tr.report(rep(1, 0.0))
    tr.report(rep(1, 10.0, x=110.0, y=-45.0))
    r = [tr.predict(int(t * US)).radius[0] for t in (10.0, 11.0, 20.0, 60.0)]
    assert r[0] > CFG.default_radius_m  # posterior uncertainty already inflates a little
    assert r[0] < r[1] < r[2] < r[3]


def test_nav_status_and_heading_kept():
    tr = Tracker(CFG)
    tr.report(rep(1, 0.0, nav_status=7, heading=0.3))
    ts = tr.predict(US)
    assert ts.nav_status.tolist() == [7] and tr.tracks[1].heading == 0.3
    tr.report(rep(1, 5.0, nav_status=0))
    assert tr.predict(5 * US).nav_status.tolist() == [0]


def test_empty_predict():
    ts = Tracker(CFG).predict(0)
    assert len(ts) == 0 and ts.p.shape == (0, 2)
