"""sitl/traffic.py: behaviours, active vessels with an injected controller, AIS-like reports."""

import math

import numpy as np
import pytest

from companion.core.types import US, TargetSet
from sitl.traffic import (
    ActiveSpec,
    AisSpec,
    ConstantSpec,
    RuleBreakerSpec,
    SinusoidalSpec,
    Traffic,
    VesselSpec,
    WaypointsSpec,
    class_a_interval_s,
)

DT = 0.1
DT_US = 100_000


def _run(tr: Traffic, seconds: float, own_p=(1e4, 1e4), own_v=(0.0, 0.0), record=False, own_path=None):
    hist, reps = [], []
    for k in range(round(seconds / DT)):
        t = k * DT_US
        p = own_path(t / US) if own_path else own_p
        reps += tr.reports(t)
        tr.step(t, DT, p, own_v)
        if record:
            hist.append(tr.states())
    return hist, reps


def test_constant_velocity_straight_line():
    spec = VesselSpec(id=2, radius_m=2.0, start=(0.0, 50.0), heading_deg=-90.0, speed_mps=0.3,
                      behaviour=ConstantSpec())
    tr = Traffic([spec], 0, own_id=1)
    _run(tr, 100.0)
    s = tr.states()
    assert s.p[0] == pytest.approx([0.0, 20.0], abs=1e-9)
    assert s.v[0] == pytest.approx([0.0, -0.3], abs=1e-12)
    assert s.psi[0] == pytest.approx(-math.pi / 2)


def test_waypoint_loop_closes():
    square = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    spec = VesselSpec(id=2, radius_m=2.0, start=(0.0, 0.0),
                      behaviour=WaypointsSpec(waypoints=square, speed_mps=1.0, loop=True))
    tr = Traffic([spec], 0)
    hist, _ = _run(tr, 40.0, record=True)  # perimeter 40 m at 1 m/s: back at the start
    assert tr.states().p[0] == pytest.approx([0.0, 0.0], abs=1e-6)
    pts = np.array([h.p[0] for h in hist])
    assert pts[:, 0].max() == pytest.approx(10.0, abs=1e-6) and pts[:, 1].max() == pytest.approx(10.0, abs=1e-6)
    assert np.allclose(np.hypot(*np.diff(pts, axis=0).T), 0.1)  # constant speed, corners included
    # heading follows the legs: north, east, south, west
    assert hist[20].psi[0] == pytest.approx(0.0) and hist[120].psi[0] == pytest.approx(math.pi / 2)
    # not looped: stops at the last waypoint
    stop = VesselSpec(id=3, radius_m=2.0, start=(0.0, 0.0),
                      behaviour=WaypointsSpec(waypoints=square, speed_mps=1.0, loop=False))
    tr = Traffic([stop], 0)
    _run(tr, 60.0)
    assert tr.states().p[0] == pytest.approx([0.0, 10.0], abs=1e-6) and tr.states().u_d[0] == 0.0


def test_sinusoidal_speed_mean_and_range():
    star = [(40.0 * math.cos(math.radians(72 * k)), 40.0 * math.sin(math.radians(72 * k))) for k in (0, 2, 4, 1, 3)]
    spec = VesselSpec(id=2, radius_m=3.5, start=star[0],
                      behaviour=SinusoidalSpec(waypoints=tuple(star), mean_mps=0.5, amplitude_mps=0.2,
                                               period_s=60.0, phase_deg=90.0))
    tr = Traffic([spec], 0)
    hist, _ = _run(tr, 600.0, record=True)  # ten periods
    speeds = np.array([np.hypot(*h.v[0]) for h in hist])
    assert speeds.mean() == pytest.approx(0.5, abs=0.005)
    assert speeds.max() == pytest.approx(0.7, abs=0.005) and speeds.min() == pytest.approx(0.3, abs=0.005)
    # stays on the star: every point within 1e-6 of one of its five edges
    p = np.array([h.p[0] for h in hist])
    a = np.array(star)
    b = np.roll(a, -1, axis=0)
    d = np.full(len(p), np.inf)
    for s0, s1 in zip(a, b, strict=True):
        seg = s1 - s0
        lam = np.clip(((p - s0) @ seg) / (seg @ seg), 0, 1)
        d = np.minimum(d, np.hypot(*(p - s0 - lam[:, None] * seg).T))
    assert d.max() < 1e-6


def test_rule_breaker_never_gives_way_and_wrong_way_turns_to_port():
    never = VesselSpec(id=2, radius_m=2.0, start=(25.0, -20.0), heading_deg=90.0, speed_mps=0.4,
                       behaviour=RuleBreakerSpec(mode="never_give_way"))
    tr = Traffic([never], 0)
    _run(tr, 100.0, own_p=(25.0, 0.0))  # own ship right in its way: it does not care
    assert tr.states().p[0] == pytest.approx([25.0, 20.0], abs=1e-9)

    wrong = VesselSpec(id=3, radius_m=2.0, start=(50.0, 0.0), heading_deg=180.0, speed_mps=0.5,
                       behaviour=RuleBreakerSpec(mode="wrong_way", trigger_range_m=20.0, turn_deg=45.0,
                                                 turn_rate_dps=5.0))
    tr = Traffic([wrong], 0)

    def own(t):  # own ship heading north at 0.5 m/s from the origin: head-on
        return (0.5 * t, 0.0)

    hist, _ = _run(tr, 60.0, own_path=own, record=True)
    v = tr.vessels[0]
    assert v.triggered_at_s == pytest.approx(30.0, abs=0.15)  # closing 1 m/s from 50 m to 20 m
    psi = np.array([h.psi[0] for h in hist])
    assert psi[0] == pytest.approx(math.pi)
    # port of south is east: heading 180 -> 135 deg ... i.e. anticlockwise, by 45 deg, at 5 deg/s
    assert psi[-1] == pytest.approx(math.radians(135.0), abs=1e-6)
    assert hist[-1].p[0][1] > 1.0  # moved off to the east (its port side)
    k9 = round(39.0 / DT)
    assert psi[k9] == pytest.approx(math.radians(180.0 - 45.0), abs=math.radians(1.0))


def test_active_vessel_follows_stub_decide():
    calls = []

    def decide(vessel, t_us, others: TargetSet):
        calls.append((t_us, others))
        return 0.5, math.radians(90.0)  # always east at 0.5 m/s

    spec = VesselSpec(id=2, radius_m=2.0, start=(0.0, 0.0), heading_deg=0.0, speed_mps=0.0,
                      behaviour=ActiveSpec(route=((100.0, 0.0),), u_d_mps=0.5, boat="paper_usv",
                                           speed_tau_s=1.0, heading_tau_s=1.0))
    other = VesselSpec(id=3, radius_m=3.0, start=(0.0, 50.0), heading_deg=0.0, speed_mps=0.1,
                       behaviour=ConstantSpec())
    tr = Traffic([spec, other], 0, own_id=1, own_radius=2.0, decide=decide)
    hist, _ = _run(tr, 60.0, own_p=(-30.0, 0.0), own_v=(0.5, 0.0), record=True)
    s = tr.states()
    assert s.active.tolist() == [True, False]
    assert s.psi[0] == pytest.approx(math.pi / 2, abs=1e-6)
    assert np.hypot(*s.v[0]) == pytest.approx(0.5, abs=1e-3)
    # rate limits from the boat profile (paper_usv: 0.35 rad/s, 0.3 m/s^2)
    dpsi = np.diff([h.psi[0] for h in hist]) / DT
    assert np.abs(dpsi).max() <= 0.35 + 1e-9
    du = np.diff([np.hypot(*h.v[0]) for h in hist]) / DT
    assert du.max() <= 0.3 + 1e-9
    # others: own ship first, then the other vessel, truth
    t0, others = calls[0]
    assert t0 == 0 and others.ids.tolist() == [1, 3]
    assert others.p[0].tolist() == [-30.0, 0.0] and others.radius.tolist() == [2.0, 3.0]
    # its own guidance (psi_d) still points at its route waypoint while decide steers it east
    assert s.psi_d[0] == pytest.approx(math.atan2(0.0 - s.p[0][1], 100.0 - s.p[0][0]), abs=1e-3)


def test_active_without_decide_follows_route_and_stops():
    spec = VesselSpec(id=2, radius_m=2.0, start=(0.0, 0.0), heading_deg=90.0, speed_mps=0.5,
                      behaviour=ActiveSpec(route=((0.0, 30.0), (30.0, 30.0)), u_d_mps=0.5, boat="paper_usv"))
    tr = Traffic([spec], 0)
    _run(tr, 200.0)
    p = tr.states().p[0]
    assert np.hypot(*(p - np.array([30.0, 30.0]))) < 3.0
    assert tr.states().u_d[0] == 0.0


def test_ais_intervals_latency_and_noise():
    ais = AisSpec(interval_s=2.0, jitter_s=0.0, pos_sigma_m=1.0, vel_sigma_mps=0.1, latency_s=0.5)
    spec = VesselSpec(id=2, radius_m=4.5, start=(0.0, 0.0), heading_deg=0.0, speed_mps=1.0,
                      behaviour=ConstantSpec(), nav_status=7, ais=ais)
    tr = Traffic([spec], 5)
    reports, delivered_at = [], []
    for k in range(round(2000 / DT)):
        t = k * DT_US
        for r in tr.reports(t):
            reports.append(r)
            delivered_at.append(t)
        tr.step(t, DT, (1e4, 0), (0, 0))
    ts = np.array([r.t_us for r in reports])
    assert np.all(np.diff(ts) == 2 * US)  # fixed interval
    assert np.all(np.array(delivered_at) - ts == 500_000)  # latency
    ex = np.array([r.x - r.t_us / US for r in reports])  # truth x = t (1 m/s north)
    ev = np.array([r.vn - 1.0 for r in reports])
    assert ex.std() == pytest.approx(1.0, rel=0.1) and abs(ex.mean()) < 0.15
    assert ev.std() == pytest.approx(0.1, rel=0.1)
    r = reports[0]
    assert (r.target_id, r.radius, r.nav_status, r.source) == (2, 4.5, 7, "sitl")


def test_ais_jitter_and_class_a_default():
    assert class_a_interval_s(5.0) == 10.0 and class_a_interval_s(10.0) == 6.0 and class_a_interval_s(15.0) == 2.0
    spec = VesselSpec(id=2, radius_m=30.0, start=(0.0, 0.0), heading_deg=0.0, speed_mps=10.0,
                      behaviour=ConstantSpec(), ais=AisSpec(jitter_s=1.0))
    tr = Traffic([spec], 1)
    _, reps = _run(tr, 600.0)
    gaps = np.diff([r.t_us for r in reps]) / US
    assert gaps.mean() == pytest.approx(6.0, abs=0.3)
    assert gaps.min() >= 5.0 - 1e-9 and gaps.max() <= 7.0 + 1e-9 and gaps.std() > 0.3
    # determinism per seed
    tr2 = Traffic([spec], 1)
    _, reps2 = _run(tr2, 600.0)
    assert reps == reps2


def test_report_due_now_with_zero_latency_is_seen_now():
    spec = VesselSpec(id=2, radius_m=2.0, start=(5.0, 6.0), heading_deg=0.0, speed_mps=1.0,
                      behaviour=ConstantSpec(), ais=AisSpec(interval_s=1.0))
    tr = Traffic([spec], 0)
    reps = tr.reports(0)
    assert len(reps) == 1 and (reps[0].x, reps[0].y, reps[0].t_us) == (5.0, 6.0, 0)


def test_ids_must_be_unique():
    a = VesselSpec(id=2, radius_m=2.0, start=(0.0, 0.0), heading_deg=0.0, speed_mps=1.0, behaviour=ConstantSpec())
    with pytest.raises(ValueError):
        Traffic([a, a], 0)
    with pytest.raises(ValueError):
        Traffic([a], 0, own_id=2)
