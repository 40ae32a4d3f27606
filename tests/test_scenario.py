"""sitl/scenario.py and config/scenarios/*.toml: strict loading, the paper's values, worlds that run."""

import math
import tomllib

import numpy as np
import pytest

from companion.config import ConfigError
from sitl.scenario import SCENARIO_DIR, ScenarioError, list_scenarios, load_scenario, parse_scenario
from sitl.traffic import ActiveSpec, ConstantSpec, RuleBreakerSpec, SinusoidalSpec

ALL = list_scenarios()
PAPER = [n for n in ALL if n.startswith("fig")]
EXPECTED = {
    "fig08_head_on", "fig08_overtake_far", "fig08_overtake_near", "fig09_cross_slow", "fig09_cross_fast",
    "fig10_cross_port_rule_breaker", "fig11_three_targets", "fig12_star", "fig13_active_four",
    "fig14_active_four", "sea_head_on_ship", "sea_crossing_current",
}


def test_all_expected_files_exist():
    assert EXPECTED <= set(ALL)


@pytest.mark.parametrize("name", ALL)
def test_every_scenario_loads_and_its_world_runs(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.source.endswith(f"{name}.toml")
    sc.method_config()
    boat = sc.boat_profile()
    assert sc.route_waypoints().ndim == 2 and sc.route_waypoints().shape[1] == 2
    world = sc.make_world()
    assert world.own_radius == boat.hull.radius_m
    p = np.array(sc.own.start, dtype=float)
    psi = sc.own_heading()
    v = sc.own.speed_mps * np.array([math.cos(psi), math.sin(psi)])
    reports, states = [], 0
    for k in range(300):  # 3 s at the scenario step
        t_us = round(k * sc.dt_s * 1e6)
        world.environment.step(sc.dt_s)
        world.sensors.observe(t_us, p, v, psi, 0.0)
        states += world.sensors.own_state(t_us) is not None
        reports += world.traffic.reports(t_us)
        world.traffic.step(t_us, sc.dt_s, p, v, psi)
        p = p + v * sc.dt_s
    assert states > 0
    assert {r.target_id for r in reports} == {s.id for s in sc.traffic}  # everyone reported at t ~ 0
    assert len(sc.targets_true()) == len(sc.traffic)


def test_paper_scenarios_use_paper_method_and_boat_and_no_disturbance():
    for name in PAPER:
        sc = load_scenario(name)
        assert (sc.method, sc.boat) == ("paper", "paper_usv"), name
        assert not sc.environment.enabled, name
        assert sc.expect.collisions == 0, name


def test_sea_scenarios():
    ship = load_scenario("sea_head_on_ship")
    assert (ship.method, ship.boat) == ("default", "otter")
    assert ship.traffic[0].speed_mps == 10.0 and ship.traffic[0].heading_deg == 180.0
    cross = load_scenario("sea_crossing_current")
    assert (cross.method, cross.boat) == ("default", "otter") and cross.environment.enabled
    env = cross.make_world().environment
    assert np.hypot(*env.current_ne()) > 0.1 and np.any(env.tau_env(0.0, (2.0, 0.0, 0.0)) != 0.0)


def test_paper_values():
    far, near = load_scenario("fig08_overtake_far"), load_scenario("fig08_overtake_near")
    for sc, start in ((far, (-2.0, -15.0)), (near, (-2.0, -5.0))):
        assert sc.own.start == start and sc.u_d() == 0.5
        b = sc.traffic[0]
        assert b.start == (0.0, 18.0) and b.speed_mps == 0.16 and b.heading_deg == sc.own.heading_deg
    slow = load_scenario("fig09_cross_slow")
    assert slow.own.start == (-20.0, 35.0) and slow.u_d() == 0.37
    assert slow.traffic[0].start == (0.0, 50.0) and slow.traffic[0].speed_mps == 0.33
    fast = load_scenario("fig09_cross_fast")
    assert fast.u_d() == 0.5 and fast.traffic[0].start == (0.0, 50.0)
    assert isinstance(load_scenario("fig10_cross_port_rule_breaker").traffic[0].behaviour, RuleBreakerSpec)
    for name in ("fig11_three_targets", "fig14_active_four"):
        sc = load_scenario(name)
        assert sc.own.start == (0.0, 0.0)
        assert [v.start for v in sc.traffic] == [(40.0, 0.0), (20.0, 15.0), (-25.0, 40.0)]
    for v in load_scenario("fig14_active_four").traffic:
        assert isinstance(v.behaviour, ActiveSpec) and v.radius_m == 2.0
    radii = {v.radius_m for n in PAPER for v in load_scenario(n).traffic}
    assert radii <= {2.0, 3.5, 4.5, 5.5}  # Table 1


def _crosses(a, b, q):
    """Does the segment a->b pass within 1e-6 of point q?"""
    a, b, q = (np.asarray(x, float) for x in (a, b, q))
    lam = np.clip((q - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return np.hypot(*(a + lam * (b - a) - q)) < 1e-6


def test_fig13_four_vessels_converge_on_0_30():
    sc = load_scenario("fig13_active_four")
    starts = [sc.own.start] + [v.start for v in sc.traffic]
    goals = [sc.own.route[-1]] + [v.behaviour.route[-1] for v in sc.traffic]
    for s, g in zip(starts, goals, strict=True):
        assert _crosses(s, g, (0.0, 30.0))
    bearings = sorted(round(math.degrees(math.atan2(s[1] - 30.0, s[0]))) % 360 for s in starts)
    assert bearings == [0, 90, 180, 270]  # four directions
    assert all(v.radius_m == 2.0 and isinstance(v.behaviour, ActiveSpec) for v in sc.traffic)


def test_fig12_star_and_circle_geometry():
    sc = load_scenario("fig12_star")
    apex = [(40.0 * math.cos(math.radians(72 * k)), 40.0 * math.sin(math.radians(72 * k))) for k in range(5)]
    pent = [0, 2, 4, 1, 3]
    starts = set()
    for v in sc.traffic:
        b = v.behaviour
        assert isinstance(b, SinusoidalSpec) and b.loop and b.mean_mps == 0.5
        idx = [min(range(5), key=lambda k, w=w: math.dist(w, apex[k])) for w in b.waypoints]
        assert all(math.dist(w, apex[k]) < 0.01 for w, k in zip(b.waypoints, idx, strict=True))
        i0 = pent.index(idx[0])
        assert idx == pent[i0:] + pent[:i0]  # pentagram order, same direction for all
        assert math.dist(v.start, b.waypoints[0]) < 1e-9
        starts.add(idx[0])
    assert len(starts) == 3
    per = {v.behaviour.period_s for v in sc.traffic}
    ph = {v.behaviour.phase_deg for v in sc.traffic}
    assert len(per) == 1 and len(ph) == 3
    # the circle: anticlockwise on a north-up map = bearing from the centre decreasing
    wps = sc.route_waypoints()
    assert sc.route_loop and np.allclose(np.hypot(*wps.T), 25.0)
    bearings = np.unwrap(np.arctan2(wps[:, 1], wps[:, 0]))
    assert np.all(np.diff(bearings) < 0)
    assert math.dist(sc.own.start, (0.0, 0.0)) == pytest.approx(25.0)


def test_fig12_encounters_really_happen():
    """Without any avoidance (USV exactly on its circle), targets come close many times per run."""
    sc = load_scenario("fig12_star")
    tr = sc.make_world().traffic
    dt, rc = 0.1, 25.0
    gaps = []
    phi0 = math.atan2(sc.own.start[1], sc.own.start[0])
    w = sc.u_d() / rc  # u_d() reads the method file: once
    for k in range(round(sc.duration_s / dt)):
        phi = phi0 - w * k * dt
        own = np.array([rc * math.cos(phi), rc * math.sin(phi)])
        tr.step(round(k * dt * 1e6), dt, own, np.zeros(2))
        s = tr.states()
        gaps.append(np.hypot(*(s.p - own).T) - s.radius - 2.0)
    g = np.array(gaps)
    minima = (g[1:-1] < g[:-2]) & (g[1:-1] <= g[2:]) & (g[1:-1] < 10.0)
    assert minima.sum() >= 10
    assert (g < 0).any(axis=0).sum() >= 2  # at least two targets would hit the USV


def _nominal_cpa(sc, v):
    psi = sc.own_heading()
    va = sc.u_d() * np.array([math.cos(psi), math.sin(psi)])
    vb = v.speed_mps * np.array([math.cos(math.radians(v.heading_deg)), math.sin(math.radians(v.heading_deg))])
    p = np.array(v.start) - np.array(sc.own.start)
    w = vb - va
    t = max(0.0, -(p @ w) / (w @ w))
    return float(np.hypot(*(p + w * t))), t


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if n not in ("fig12_star", "fig13_active_four")))
def test_scripted_targets_are_on_collision_courses(name):
    """Every straight-line target would come within r_R + r_o + margin of the unswerving own ship."""
    sc = load_scenario(name)
    r_own = sc.boat_profile().hull.radius_m
    margin = sc.method_config().tvo.margin_m
    for v in sc.traffic:
        d, t = _nominal_cpa(sc, v)
        assert d < r_own + v.radius_m + margin, (name, v.name, d)
        assert 0 < t < sc.duration_s


# ------------------------------------------------------------------------------------ bad files


def _data(name="fig11_three_targets"):
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def _error(data) -> str:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data)
    assert isinstance(exc.value, ConfigError)
    return str(exc.value)


def test_error_unknown_key():
    d = _data()
    d["traffic"][1]["colour"] = "red"
    assert _error(d).startswith("traffic[1].colour: unknown key")
    d = _data()
    d["own"]["speeed_mps"] = 1.0
    assert _error(d).startswith("own.speeed_mps: unknown key")
    d = _data()
    d["extra"] = 1
    assert _error(d).startswith("extra: unknown key")
    d = _data("fig12_star")
    d["traffic"][0]["behaviour"]["speed_mps"] = 0.5  # not a field of kind sinusoidal
    assert _error(d).startswith("traffic[0].behaviour.speed_mps: unknown key")


def test_error_wrong_type():
    d = _data()
    d["duration_s"] = "long"
    assert _error(d).startswith("duration_s: expected a number")
    d = _data()
    d["traffic"][2]["start"] = [1.0, "x"]
    assert _error(d).startswith("traffic[2].start[1]: expected a number")
    d = _data()
    d["traffic"] = {"id": 2}
    assert _error(d).startswith("traffic: expected an array")
    d = _data()
    d["own"]["route"] = [[1.0, 2.0, 3.0]]
    assert _error(d).startswith("own.route[0]: expected [x north, y east]")
    d = _data()
    d["seed"] = 1.5
    assert _error(d).startswith("seed: expected an integer")


def test_error_bad_values():
    d = _data()
    d["traffic"][2]["radius_m"] = -1.0
    assert _error(d).startswith("traffic[2].radius_m: -1.0 out of range, must be > 0.0 m")
    d = _data("fig12_star")
    d["traffic"][2]["behaviour"] = {"kind": "waypoints", "waypoints": [[0, 0], [1, 1]], "speed_mps": 0.0}
    assert _error(d).startswith("traffic[2].behaviour.speed_mps: 0.0 out of range, must be > 0.0")
    d = _data("fig12_star")
    d["traffic"][1]["behaviour"]["amplitude_mps"] = 0.6
    assert _error(d).startswith("traffic[1].behaviour.amplitude_mps: must be < mean_mps")
    d = _data()
    d["traffic"][0]["behaviour"] = {"kind": "teleport"}
    assert _error(d).startswith("traffic[0].behaviour.kind: 'teleport' is not one of constant")
    d = _data("fig10_cross_port_rule_breaker")
    d["traffic"][0]["behaviour"]["mode"] = "polite"
    assert _error(d).startswith("traffic[0].behaviour.mode: 'polite' is not one of never_give_way, wrong_way")
    d = _data()
    d["boat"] = "titanic"
    assert _error(d).startswith("boat: no such boat profile 'titanic'")
    d = _data()
    d["method"] = "magic"
    assert _error(d).startswith("method: no such method config 'magic'")
    d = _data()
    d["log_dt_s"] = 1000.0
    assert _error(d).startswith("log_dt_s: must be <= duration_s")
    d = _data()
    d["traffic"][1]["id"] = 2
    assert _error(d).startswith("traffic[1].id: 2 is not unique")
    d = _data()
    d["expect"]["targets"][0]["id"] = 99
    assert _error(d).startswith("expect.targets[0].id: 99 is not a traffic id")
    d = _data()
    d["expect"]["targets"][0]["side"] = "left"
    assert _error(d).startswith("expect.targets[0].side: 'left' is not one of port, starboard")
    d = _data("sea_crossing_current")
    d["environment"]["current_speed_mps"] = -0.3
    assert _error(d).startswith("environment.current_speed_mps: -0.3 out of range")
    d = _data()
    d["sensors"]["gnss"]["rate_hz"] = 0.0
    assert _error(d).startswith("sensors.gnss.rate_hz: 0.0 out of range")


def test_error_missing_fields():
    d = _data()
    del d["own"]["route"]
    assert _error(d).startswith("own.route: give exactly one of own.route (waypoints) or own.circle")
    d = _data("fig12_star")
    d["own"]["route"] = [[0.0, 0.0]]
    assert _error(d).startswith("own.route: give exactly one of")
    d = _data()
    d["own"]["route"] = []
    assert _error(d).startswith("own.route: needs at least 1 waypoint")
    d = _data()
    del d["traffic"][0]["heading_deg"]
    assert _error(d).startswith("traffic[0].heading_deg: missing (required by behaviour kind 'constant')")
    d = _data()
    del d["traffic"][0]["behaviour"]
    assert _error(d).startswith("traffic[0].behaviour: missing")
    d = _data()
    del d["traffic"][0]["behaviour"]["kind"]
    assert _error(d).startswith("traffic[0].behaviour.kind: missing")
    d = _data("fig13_active_four")
    del d["traffic"][2]["behaviour"]["route"]
    assert _error(d).startswith("traffic[2].behaviour.route: missing")
    d = _data()
    del d["duration_s"]
    assert _error(d).startswith("duration_s: missing")
    d = _data()
    del d["traffic"][1]["radius_m"]
    assert _error(d).startswith("traffic[1].radius_m: missing")


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(SCENARIO_DIR / "fig08_head_on.toml").read().replace("radius_m = 2.0", "radius_m = -2.0"))
    with pytest.raises(ScenarioError, match=r"bad\.toml: traffic\[0\]\.radius_m: -2\.0 out of range"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario("no_such_scenario")
    broken = tmp_path / "broken.toml"
    broken.write_text("name = ")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(broken)


def test_defaults_and_behaviour_kinds():
    sc = load_scenario("fig08_head_on")
    assert (sc.dt_s, sc.log_dt_s) == (0.01, 0.5)
    assert isinstance(sc.traffic[0].behaviour, ConstantSpec)
    d = _data("fig08_head_on")
    del d["dt_s"], d["log_dt_s"], d["sensors"], d["environment"], d["expect"], d["traffic"][0]["ais"]
    sc = parse_scenario(d)
    assert (sc.dt_s, sc.log_dt_s, sc.environment.enabled, sc.sensors.perfect) == (0.01, 0.5, False, False)
    assert sc.traffic[0].ais.interval_s is None  # class A by speed
    d["sensors"] = {"perfect": True}
    assert parse_scenario(d).make_world().sensors.cfg.gnss.rate_hz == math.inf
