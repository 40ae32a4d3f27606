"""COLREGS classification, encounter book, hard filter and analysis verdicts (docs/design.md §5), worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import load_method
from companion.core import colregs as cr
from companion.core.colregs import Encounter as E
from companion.core.types import (
    NAV_STATUS_CONSTRAINED_BY_DRAUGHT,
    NAV_STATUS_FISHING,
    NAV_STATUS_NOT_UNDER_COMMAND,
    NAV_STATUS_RESTRICTED,
    NAV_STATUS_SAILING,
    NAV_STATUS_UNDEFINED,
)

CFG = load_method("paper").colregs  # theta_h 15 deg, abaft 112.5 deg, t_act 10 s, tol 15 deg / 0.15 m/s
D = math.radians


def cls(beta_deg, beta_prime_deg, nav=NAV_STATUS_UNDEFINED):
    return int(cr.classify(np.radians([beta_deg]), np.radians([beta_prime_deg]), [nav], CFG)[0])


# --------------------------------------------------------------------------- enum


def test_enum_rules_and_give_way():
    assert E.HEAD_ON.rule == "Rule 14" and E.CROSSING_GIVE_WAY.rule == "Rule 15"
    assert E.CROSSING_STAND_ON.rule == "Rule 17" and E.RULE18_GIVE_WAY.rule == "Rule 18"
    assert E.OVERTAKING.rule == E.OVERTAKEN.rule == "Rule 13"
    assert [k for k in E if k.gives_way] == [E.HEAD_ON, E.OVERTAKING, E.CROSSING_GIVE_WAY, E.RULE18_GIVE_WAY]
    assert [k for k in E if k.stands_on] == [E.OVERTAKEN, E.CROSSING_STAND_ON]
    assert E.NONE.label == "none" and E.HEAD_ON.label == "head_on"


# --------------------------------------------------------------------------- bearings


def test_relative_bearings_by_hand():
    # own at origin heading north; target NE at (10, 10) heading south: beta = 45 deg;
    # own is south-west of the target, i.e. ahead-right of a south-going target: beta' = +45 deg.
    beta, bp = cr.relative_bearings([0, 0], 0.0, [[10, 10]], [math.pi])
    assert beta[0] == pytest.approx(D(45)) and bp[0] == pytest.approx(D(45))
    # own heading east, target due north heading east: target on own's port beam (-90),
    # own is on the target's starboard beam (+90)
    beta, bp = cr.relative_bearings([0, 0], D(90), [[50, 0]], [D(90)])
    assert beta[0] == pytest.approx(D(-90)) and bp[0] == pytest.approx(D(90))
    # dead astern is +pi, not -pi
    beta, _ = cr.relative_bearings([0, 0], 0.0, [[-10, 0]], [0.0])
    assert beta[0] == pytest.approx(math.pi) and beta[0] > 0


def test_relative_bearings_nan_heading_uses_course_over_ground():
    tgt_p = [[10, 10], [10, 10]]
    beta, bp = cr.relative_bearings([0, 0], 0.0, tgt_p, [np.nan, np.nan], tgt_v=[[-2.0, 0.0], [0.0, 0.0]])
    assert bp[0] == pytest.approx(D(45))  # course south, as in the hand-worked case
    assert np.isnan(bp[1])  # stopped and no heading: unknown
    # NaN beta' skips the tests that need it: classified by beta alone (give-way, target to starboard)
    assert cr.classify(beta, bp, [15, 15], CFG).tolist() == [E.CROSSING_GIVE_WAY] * 2


# --------------------------------------------------------------------------- classification boundaries


def test_head_on_boundary():
    th = CFG.head_on
    assert cr.classify([th], [th], [15], CFG)[0] == E.HEAD_ON
    assert cr.classify([-th], [-th], [15], CFG)[0] == E.HEAD_ON
    assert cr.classify([th + 1e-9], [th], [15], CFG)[0] == E.CROSSING_GIVE_WAY
    assert cr.classify([-th], [th + 1e-9], [15], CFG)[0] == E.CROSSING_STAND_ON
    assert cls(0, 0) == E.HEAD_ON


def test_overtaking_overtaken_boundary():
    ab = CFG.abaft_beam
    assert cr.classify([D(5)], [ab + 1e-9], [15], CFG)[0] == E.OVERTAKING
    assert cr.classify([D(5)], [ab], [15], CFG)[0] == E.CROSSING_GIVE_WAY  # 112.5 exactly: still crossing
    assert cr.classify([D(-5)], [-ab - 1e-9], [15], CFG)[0] == E.OVERTAKING
    assert cr.classify([ab + 1e-9], [D(30)], [15], CFG)[0] == E.OVERTAKEN
    assert cr.classify([ab], [D(30)], [15], CFG)[0] == E.CROSSING_GIVE_WAY
    assert cr.classify([-ab], [D(30)], [15], CFG)[0] == E.CROSSING_STAND_ON
    assert cr.classify([-ab - 1e-9], [D(30)], [15], CFG)[0] == E.OVERTAKEN
    assert cls(180, 0) == E.OVERTAKEN
    # both abaft the beam (opening stern to stern): overtaking is tested first (docs/design.md §5 order)
    assert cls(150, 150) == E.OVERTAKING


def test_crossing_sides_and_dead_ahead():
    assert cls(60, -60) == E.CROSSING_GIVE_WAY  # target on starboard
    assert cls(-60, 60) == E.CROSSING_STAND_ON  # target on port
    assert cls(0, 90) == E.CROSSING_GIVE_WAY  # dead ahead, not head-on: documented as give-way
    assert cls(-1e-9, 90) == E.CROSSING_STAND_ON


@pytest.mark.parametrize(
    "nav", [NAV_STATUS_NOT_UNDER_COMMAND, NAV_STATUS_RESTRICTED, NAV_STATUS_FISHING, NAV_STATUS_SAILING]
)
def test_rule18_whatever_the_geometry(nav):
    for beta, bp in ((0, 0), (150, 0), (-60, 60), (5, 150)):
        assert cls(beta, bp, nav) == E.RULE18_GIVE_WAY


def test_not_rule18_statuses_and_vectorised():
    beta = np.radians([0.0, 150.0, -60.0, 60.0, np.nan])
    bp = np.radians([0.0, 0.0, 60.0, -60.0, 0.0])
    nav = [NAV_STATUS_CONSTRAINED_BY_DRAUGHT, 0, NAV_STATUS_UNDEFINED, NAV_STATUS_FISHING, 15]
    out = cr.classify(beta, bp, nav, CFG)
    assert out.tolist() == [E.HEAD_ON, E.OVERTAKEN, E.CROSSING_STAND_ON, E.RULE18_GIVE_WAY, E.NONE]


def test_classify_through_relative_bearings_head_on_scene():
    # own north at origin; target 100 m ahead heading south, 3 m to starboard: head-on
    beta, bp = cr.relative_bearings([0, 0], 0.0, [[100, 3], [50, 50], [100, 0]], [math.pi, -D(90), 0.0])
    assert cr.classify(beta, bp, [15, 15, 15], CFG).tolist() == [E.HEAD_ON, E.CROSSING_GIVE_WAY, E.OVERTAKING]


# --------------------------------------------------------------------------- encounter book


def test_encounter_book_opens_keeps_and_closes():
    book = cr.EncounterBook(CFG)
    d2 = 16.0
    ids = [7]
    assert book.update(ids, [E.HEAD_ON], [0.1], [20.0], [50.0], d2, t_us=0).tolist() == [E.NONE]
    assert book.update(ids, [E.HEAD_ON], [0.9], [-1.0], [50.0], d2, t_us=1).tolist() == [E.NONE]  # TCPA <= 0
    assert book.update(ids, [E.HEAD_ON], [0.5], [15.0], [40.0], d2, t_us=2).tolist() == [E.HEAD_ON]
    assert book.open[7].opened_us == 2 and book.open[7].kind == E.HEAD_ON
    # geometry changes while open (the boat turned): class kept, mu may drop
    assert book.update(ids, [E.CROSSING_GIVE_WAY], [0.0], [5.0], [20.0], d2, t_us=3).tolist() == [E.HEAD_ON]
    # past CPA but still within d2: kept
    assert book.update(ids, [E.CROSSING_STAND_ON], [0.0], [-2.0], [10.0], d2, t_us=4).tolist() == [E.HEAD_ON]
    # opening and beyond d2: closed
    assert book.update(ids, [E.CROSSING_STAND_ON], [0.0], [-3.0], [17.0], d2, t_us=5).tolist() == [E.NONE]
    assert 7 not in book.open
    (rec,) = book.closed
    assert (rec.kind, rec.opened_us, rec.closed_us, rec.closed_by) == (E.HEAD_ON, 2, 5, "cpa")
    # a new risk opens a new encounter with the class at that moment
    assert book.update(ids, [E.OVERTAKEN], [0.8], [30.0], [60.0], d2, t_us=6).tolist() == [E.OVERTAKEN]
    assert book.kind(7) == E.OVERTAKEN


def test_encounter_book_vectorised_and_lost():
    book = cr.EncounterBook(CFG)
    out = book.update(
        [1, 2, 3],
        [E.HEAD_ON, E.CROSSING_GIVE_WAY, E.OVERTAKING],
        [0.3, 0.29, 1.0],
        [10.0, 10.0, 10.0],
        [30.0, 30.0, 30.0],
        np.array([16.0, 16.0, 16.0]),
        t_us=0,
    )
    assert out.tolist() == [E.HEAD_ON, E.NONE, E.OVERTAKING]  # mu_on = 0.3 inclusive
    out = book.update([3], [E.OVERTAKING], [1.0], [9.0], [29.0], 16.0, t_us=1)
    assert out.tolist() == [E.OVERTAKING]
    assert [(r.target_id, r.closed_by) for r in book.closed] == [(1, "lost")]
    assert book.update([], [], [], [], [], 16.0).shape == (0,)


def test_encounter_book_stand_on_release_is_latched():
    """Open stand-on encounters are stood on until released (the pipeline: TCPA <= t_act or danger), then not."""
    book = cr.EncounterBook(CFG)
    t_act = CFG.t_act_s
    book.update([5, 6], [E.CROSSING_STAND_ON, E.OVERTAKEN], [0.9, 0.9], [t_act + 20, t_act + 20], [40, 40], 16.0, 0)
    assert book.standing_on([5, 6, 99]).tolist() == [True, True, False]
    book.release([5], 1, "t_act")
    book.release([5], 2, "danger")  # first release wins
    assert book.standing_on([5, 6]).tolist() == [False, True]
    assert (book.open[5].released_us, book.open[5].released_by) == (1, "t_act")
    book.update([5, 6], [E.NONE, E.NONE], [0.9, 0.9], [t_act + 5, t_act + 18], [30, 38], 16.0, 2)
    assert book.standing_on([5, 6]).tolist() == [False, True]  # latched while the encounter is open
    # give-way classes never stand on
    book.update([7], [E.CROSSING_GIVE_WAY], [0.9], [30.0], [40.0], 16.0, 4)
    assert book.standing_on([7]).tolist() == [False]
    assert cr.may_act([t_act, t_act + 1e-9, float("nan")], CFG).tolist() == [True, False, False]


# --------------------------------------------------------------------------- hard filter


def _deg_vec(course_deg, speed=1.0):
    c = np.radians(np.atleast_1d(course_deg))
    return speed * np.column_stack([np.cos(c), np.sin(c)])


def test_hard_filter_head_on_forbids_port_turns():
    f = cr.hard_filter([0, 0], 0.0, [1, 0], [[100, 0]], [[-1, 0]], [E.HEAD_ON], [1.0, 0.0], CFG)
    cands = np.vstack([_deg_vec([0, 30, 90, -3, -10, -30, -90]), [[0.0, 0.0]]])
    assert f(cands).tolist() == [True, True, True, True, False, False, False, True]  # tol 5 deg; stop allowed


def test_hard_filter_head_on_reference_is_psi_d_not_heading():
    # guidance asks for 20 deg; own heads 0: a course of 10 deg is to port of psi_d -> forbidden
    v_d = _deg_vec(20)[0]
    f = cr.hard_filter([0, 0], 0.0, [1, 0], [[100, 0]], [[-1, 0]], [E.HEAD_ON], v_d, CFG)
    assert f(_deg_vec([10, 16, 20, 40])).tolist() == [False, True, True, True]


def test_hard_filter_give_way_forbids_crossing_ahead():
    # own at origin going north at 1 m/s; target from starboard at (50, 50) going west at 1 m/s
    tgt_p, tgt_v = [[50.0, 50.0]], [[0.0, -1.0]]
    cands = np.array(
        [
            [2.0, 0.0],  # reaches the target's line at t=25 when the target is still 25 m east: ahead -> no
            [0.5, 0.0],  # t=100, target already 50 m west of own's crossing point: astern -> ok
            [0.7, 0.7],  # starboard turn: crosses at e=50 when the target is at e=-21: astern -> ok
            [0.7, -0.7],  # port turn: crosses at e=-50, the target at e=-21 still to come: ahead -> no
            [0.0, 1.0],  # parallel to the target's course: never crosses -> ok
            [-1.0, 0.0],  # away from the line -> ok
        ]
    )
    for kind in (E.CROSSING_GIVE_WAY, E.RULE18_GIVE_WAY):
        f = cr.hard_filter([0, 0], 0.0, [1, 0], tgt_p, tgt_v, [kind], [1.0, 0.0], CFG)
        assert f(cands).tolist() == [False, True, True, False, True, True]
    # the same geometry with no encounter (or overtaking) is unconstrained
    for kind in (E.NONE, E.OVERTAKING):
        f = cr.hard_filter([0, 0], 0.0, [1, 0], tgt_p, tgt_v, [kind], [1.0, 0.0], CFG)
        assert f(cands).all()


def test_crosses_ahead_by_hand_and_stopped_target():
    # target at origin going east; own 10 m south, 5 m east, going north: crosses at t=10 when the
    # target is at e=10, own at e=5: astern
    assert not cr.crosses_ahead(np.array([-10.0, 5.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    assert cr.crosses_ahead(np.array([-10.0, 15.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    assert not cr.crosses_ahead(np.array([-10.0, 15.0]), np.array([1.0, 0.0]), np.array([0.0, 0.0]))


def test_hard_filter_stand_on_keeps_v_d_until_t_act():
    v_d = np.array([0.5, 0.0])
    cands = np.vstack([v_d, _deg_vec([10, 30], 0.5), [[0.5 + 0.1, 0.0], [1.0, 0.0], [0.0, 0.0]]])
    for kind in (E.CROSSING_STAND_ON, E.OVERTAKEN):
        f = cr.hard_filter([0, 0], 0.0, v_d, [[30, -30]], [[0, 0.5]], [kind], v_d, CFG)
        assert f(cands).tolist() == [True, True, False, True, False, False]
        late = cr.hard_filter([0, 0], 0.0, v_d, [[30, -30]], [[0, 0.5]], [kind], v_d, CFG, tcpa=[CFG.t_act_s])
        assert late(cands).all()  # Rule 17(b): may act
        early = cr.hard_filter(
            [0, 0], 0.0, v_d, [[30, -30]], [[0, 0.5]], [kind], v_d, CFG, tcpa=[CFG.t_act_s + 1]
        )
        assert early(cands).tolist() == f(cands).tolist()


def test_hard_filter_combines_targets():
    f = cr.hard_filter(
        [0, 0],
        0.0,
        [1, 0],
        [[100, 0], [50, 50]],
        [[-1, 0], [0, -1]],
        [E.HEAD_ON, E.CROSSING_GIVE_WAY],
        [1.0, 0.0],
        CFG,
    )
    # 2 m/s north crosses ahead of the crossing target; -30 deg is a port turn; 45 deg at 1.4 m/s is fine
    assert f(np.array([[2.0, 0.0], _deg_vec(-30)[0], [1.0, 1.0]])).tolist() == [False, False, True]
    with pytest.raises(ValueError):
        cr.hard_filter([0, 0], 0.0, [1, 0], [[1, 1]], [[0, 0]], [1, 2], [1, 0], CFG)


# --------------------------------------------------------------------------- analysis verdicts


def _straight(p0, v, t):
    return np.asarray(p0, float) + np.outer(t, v)


def test_passed_side_and_ahead_of_bow():
    assert cr.passed_side(0.0, [[0, -5], [0, 5], [5, 0]]).tolist() == [-1, 1, 0]
    assert cr.passed_side(D(90), [5, 0]).item() == -1  # heading east, target north: port
    # target heading north at origin; own at (10, 0) is ahead of its bow, (-10, 3) astern
    assert cr.ahead_of_bow(np.array([[-10.0, 0.0], [10.0, -3.0]]), 0.0).tolist() == [True, False]


def test_crossed_ahead_trajectory():
    t = np.arange(0, 101.0)
    tgt_p = _straight([50, 50], [0, -1], t)
    psi = np.full(t.shape, -D(90))
    assert cr.crossed_ahead(_straight([0, 0], [2.0, 0], t), tgt_p, psi)
    assert not cr.crossed_ahead(_straight([0, 0], [0.5, 0], t), tgt_p, psi)
    assert not cr.crossed_ahead(_straight([0, 0], [0.0, 0], t), tgt_p, psi)


def test_tcpa_series_by_hand():
    # target 10 m ahead, own closing at 1 m/s: TCPA 10 s; equal velocities: inf
    out = cr.tcpa_series([[0, 0], [0, 0]], [[1, 0], [1, 0]], [[10, 0], [10, 0]], [[0, 0], [1, 0]])
    assert out.tolist() == [10.0, np.inf]


def _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=None, psi_d=None, u_d=None, **kw):
    n = own_p.shape[0]
    own_psi = np.arctan2(own_v[:, 1], own_v[:, 0]) if own_psi is None else own_psi
    psi_d = np.zeros(n) if psi_d is None else psi_d
    u_d = np.hypot(own_v[:, 0], own_v[:, 1]) if u_d is None else u_d
    return cr.judge_encounter(
        kind, own_p, own_psi, own_v, psi_d, u_d, tgt_p, tgt_v, np.full(n, np.nan), CFG, **kw
    )


def test_judge_head_on_sides_and_port_turn():
    t = np.arange(0, 60.0, 0.5)
    own_v = np.tile([0.5, 0.0], (t.size, 1))
    own_p = _straight([0, 0], [0.5, 0], t)
    tgt_v = np.tile([-0.5, 0.0], (t.size, 1))
    ok = _judge(E.HEAD_ON, own_p, own_v, _straight([30, -6], [-0.5, 0], t), tgt_v)
    assert ok == (False, "Rule 14")
    bad = _judge(E.HEAD_ON, own_p, own_v, _straight([30, 6], [-0.5, 0], t), tgt_v)
    assert bad.violated and bad.rule == "Rule 14: passed starboard to starboard"
    # heading 20 deg to port of psi_d before CPA (CPA at t=30 s)
    psi = np.where((t > 10) & (t < 20), -D(20), 0.0)
    port = _judge(E.HEAD_ON, own_p, own_v, _straight([30, -6], [-0.5, 0], t), tgt_v, own_psi=psi)
    assert port.violated and port.rule.endswith("turned to port")
    # the same heading after CPA (returning to the route) is not a violation
    psi = np.where(t > 40, -D(20), 0.0)
    assert not _judge(E.HEAD_ON, own_p, own_v, _straight([30, -6], [-0.5, 0], t), tgt_v, own_psi=psi).violated


def test_judge_give_way_and_overtaking():
    t = np.arange(0, 101.0)
    tgt_p = _straight([50, 50], [0, -1], t)
    tgt_v = np.tile([0.0, -1.0], (t.size, 1))
    fast = np.tile([2.0, 0.0], (t.size, 1))
    slow = np.tile([0.5, 0.0], (t.size, 1))
    v = _judge(E.CROSSING_GIVE_WAY, _straight([0, 0], [2, 0], t), fast, tgt_p, tgt_v)
    assert v.violated and v.rule.startswith("Rule 15")
    assert _judge(E.RULE18_GIVE_WAY, _straight([0, 0], [2, 0], t), fast, tgt_p, tgt_v).violated
    assert not _judge(E.CROSSING_GIVE_WAY, _straight([0, 0], [0.5, 0], t), slow, tgt_p, tgt_v).violated
    assert _judge(E.OVERTAKING, _straight([0, 0], [2, 0], t), fast, tgt_p, tgt_v) == (False, "Rule 13")
    assert _judge(E.NONE, _straight([0, 0], [2, 0], t), fast, tgt_p, tgt_v) == (False, "")


def test_judge_stand_on_deviation_only_counts_before_t_act():
    t = np.arange(0, 40.0)
    own_v = np.tile([0.5, 0.0], (t.size, 1))
    own_p = _straight([0, 0], [0.5, 0], t)
    tgt_p = _straight([20, -20], [0, 0.5], t)  # from port, CPA at t=40 s
    tgt_v = np.tile([0.0, 0.5], (t.size, 1))
    tcpa = 40.0 - t
    psi_ok = np.zeros(t.size)
    kw = dict(tcpa=tcpa)
    for kind in (E.CROSSING_STAND_ON, E.OVERTAKEN):
        assert not _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_ok, **kw).violated
        psi_early = np.where((t >= 2) & (t < 10), D(30), 0.0)  # TCPA > t_act = 10 s
        v = _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_early, **kw)
        assert v.violated and "course" in v.rule
        psi_late = np.where(t > 31, D(30), 0.0)  # TCPA < 9 s: Rule 17(b)
        assert not _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_late, **kw).violated
        u = np.where((t >= 2) & (t < 5), 0.1, 0.5)  # slowed down early
        v = _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_ok, own_u=u, **kw)
        assert v.violated and "speed" in v.rule
        # opened while still returning from an earlier manoeuvre (30 deg off, coming back): no change of course
        psi_back = np.radians(np.clip(30.0 - 5.0 * t, 0.0, None))
        assert not _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_back, **kw).violated
        # ... but turning away again from there, by more than the tolerance, is
        psi_away = np.radians(np.where(t < 4, 30.0 - 5.0 * t, 10.0 + 10.0 * (t - 4)))
        v = _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=np.minimum(psi_away, D(60)), **kw)
        assert v.violated and "course" in v.rule
        # the time left to act, when given, decides instead of the TCPA (close quarters before CPA)
        left = np.where(t < 2, 30.0, 9.0)
        assert not _judge(kind, own_p, own_v, tgt_p, tgt_v, own_psi=psi_early, time_left=left, **kw).violated
    # after TCPA first reached t_act, own ship's manoeuvre lengthens the TCPA again: released, not a violation
    tc_back = np.where(t < 31, 40.0 - t, 30.0)
    psi_after = np.where(t >= 31, D(30), 0.0)
    assert not _judge(E.CROSSING_STAND_ON, own_p, own_v, tgt_p, tgt_v, own_psi=psi_after, tcpa=tc_back).violated
    # on a circle: guidance psi_d turns and own follows it: no violation
    psi_d = np.radians(np.linspace(0, -90, t.size))
    assert not _judge(
        E.CROSSING_STAND_ON, own_p, own_v, tgt_p, tgt_v, own_psi=psi_d, psi_d=psi_d, **kw
    ).violated


# --------------------------------------------------------------------------- properties

_ang = st.floats(-10.0, 10.0, allow_nan=False)
_pos = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(_pos, _pos, _ang, _pos, _pos, _ang)
def test_bearings_in_range_and_every_geometry_classified(ox, oy, opsi, tx, ty, tpsi):
    beta, bp = cr.relative_bearings([ox, oy], opsi, [[tx, ty]], [tpsi])
    assert -math.pi < beta[0] <= math.pi and -math.pi < bp[0] <= math.pi
    k = E(int(cr.classify(beta, bp, [15], CFG)[0]))
    assert k != E.NONE and k != E.RULE18_GIVE_WAY
    b, p = abs(beta[0]), abs(bp[0])
    expected = {
        E.HEAD_ON: b <= CFG.head_on and p <= CFG.head_on,
        E.OVERTAKING: p > CFG.abaft_beam,
        E.OVERTAKEN: b > CFG.abaft_beam,
        E.CROSSING_GIVE_WAY: beta[0] >= 0,
        E.CROSSING_STAND_ON: beta[0] < 0,
    }
    assert expected[k]


def test_encounter_opens_only_within_the_tcpa_horizon():
    # one opening rule (core.colregs.opens) for the book and for analysis: mu >= mu_on, 0 < TCPA <= open_tcpa_s
    h = CFG.open_tcpa_s
    assert h == 40.0  # paper.toml: 2 kappa
    assert cr.opens([0.7, 0.7, 0.7, 0.7, 0.2, np.nan], [h + 1.0, h, 1.0, 0.0, 5.0, 5.0], CFG).tolist() == [
        False, True, True, False, False, False,
    ]
    book = cr.EncounterBook(CFG)
    # a small DCPA alone gives mu = w_dcpa = 0.7 >= mu_on at any range: not yet an encounter far out
    assert book.update([9], [E.CROSSING_STAND_ON], [0.7], [3000.0], [1500.0], 16.0, t_us=0).tolist() == [E.NONE]
    assert book.update([9], [E.CROSSING_GIVE_WAY], [0.7], [h], [40.0], 16.0, t_us=1).tolist() == [E.CROSSING_GIVE_WAY]
    assert cr.closes([-1.0, -1.0, 1.0], [17.0, 15.0, 17.0], 16.0).tolist() == [True, False, False]
