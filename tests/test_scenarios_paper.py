"""The paper's experiments (Figs 8-14) and the sea-scale scenarios, run once each with ``tvo``.

Parametrised over the scenario files: every ``config/scenarios/*.toml`` with an ``[expect]`` block is run in
lockstep with its own seed and judged by ``companion.analysis.metrics.evaluate`` (the same analysis the CLI
prints), and its expectations are asserted: collisions, goal, violations, encounters, and per target the
side passed at CPA, astern/ahead, the encounter class that opened and the separation. A new file with an
``[expect]`` block is tested automatically. Behaviour is asserted, not pixels (docs/design.md §9).
"""

from __future__ import annotations

import pytest

from companion.analysis.metrics import evaluate
from sitl.runner import run_lockstep
from sitl.scenario import list_scenarios, load_scenario


def _has_expectations(name: str) -> bool:
    e = load_scenario(name).expect
    return any(
        v is not None for v in (e.collisions, e.goal_reached, e.max_violations, e.min_encounters)
    ) or bool(e.targets)


SCENARIOS = [n for n in list_scenarios() if _has_expectations(n)]
# shorter runs where the scenario's point is reached earlier (test time, docs/design.md §9); the full runs are the tools'
TEST_DURATION_S = {
    "fig12_star": 360.0,  # first USV lap: 6 encounters incl. the hard D crossing at ~310-340 s; 600 s in tools/table2.py
}


def test_every_paper_figure_has_a_scenario_with_expectations():
    figs = {n.split("_")[0] for n in SCENARIOS if n.startswith("fig")}
    assert figs == {f"fig{k:02d}" for k in range(8, 15)}


def _describe(m) -> str:
    return "\n".join(
        f"  {e.target_name}({e.target_id}) {e.type} t_open {e.t_open_s:.1f} cpa {e.cpa_m:.2f} side {e.side} "
        f"ahead {e.crossed_ahead} collision {e.collision} violation {e.violation_reason or '-'}"
        for e in m.encounters
    )


# A known failure, measured (docs/results.md, "fig08_overtake_near on a knife edge"): own ship trails B at a
# relative speed of ~0.03 m/s, where TCPA is ill-conditioned, and the closed loop amplifies 1e-12 differences
# until the leg it leaves by flips; with the closed-form tracker it passes B's port side (CPA 4.52 m, no
# collision) where the paper's Fig 8c passes its starboard side. Strict: if it passes again, this must go.
KNOWN_FAILURES = {
    "fig08_overtake_near": "side flips with 1e-12 noise in the trailing phase (docs/results.md); paper: B's "
                           "starboard side",
}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_FAILURES[n], strict=True))
                                  if n in KNOWN_FAILURES else n for n in SCENARIOS])
@pytest.mark.slow
def test_paper_scenario_behaviour(name):
    sc = load_scenario(name)
    log = run_lockstep(sc, "tvo", duration_s=TEST_DURATION_S.get(name))
    m = evaluate(log, sc.method_config())
    ex = sc.expect
    what = f"{name}: {len(m.encounters)} encounters\n{_describe(m)}"
    if ex.collisions is not None:
        assert m.collisions == ex.collisions, what
    if ex.goal_reached is not None:
        assert m.goal_reached == ex.goal_reached, what
    if ex.max_violations is not None:
        assert m.violations <= ex.max_violations, what
    if ex.min_encounters is not None:
        assert len(m.encounters) >= ex.min_encounters, what
    for t in ex.targets:
        mine = [e for e in m.encounters if e.target_id == t.id]
        assert mine, f"no encounter with target {t.id}\n{what}"
        # the first encounter with the target is the one the figure is about
        e = mine[0]
        if t.encounter is not None:
            assert e.type == t.encounter.replace("_", "-"), what
        if t.side is not None:
            assert e.side == t.side, what
        if t.astern is not None:
            assert e.crossed_ahead is (not t.astern), what
        if t.min_separation_m is not None:
            assert e.separation_m >= t.min_separation_m, what
