"""Every shipped scenario with an ``[expect]`` block, over MAVLink: `sitl vehicle` + `companion run` as two
processes, judged like the lockstep twin (tests/test_scenarios_paper.py) by the same expectations.

The speed-up is the one `companion sim --over-mavlink` calibrates at start (sitl/calibrate.py); a run that did
not keep its rates (sitl/run_validity.py) is not judged: it is run again at half the speed-up, at most three
runs (``run_until_valid``), and the test fails if none was valid — the figures are in the message. Wall time
is the simulated time over the speed-up plus ~10 s per run for the two processes to start: measured in
docs/results.md ("Over MAVLink").

Not part of CI yet (marker ``campaign``; run it with ``python -m pytest -m campaign``): only fig09_cross_fast and
sea_head_on_ship have been seen to pass with a valid run on this machine, fig08_head_on had no valid run, and the
other scenarios have not been run; at a calibrated speed-up of 1-2.5 the whole set takes longer than CI's budget.
"""

from __future__ import annotations

import pytest

from companion.analysis.metrics import evaluate
from sitl.expect import has_expectations, unmet
from sitl.mavlink_run import run_until_valid
from sitl.run_validity import failed
from sitl.scenario import list_scenarios, load_scenario

SCENARIOS = [n for n in list_scenarios() if has_expectations(load_scenario(n).expect)]
TEST_DURATION_S = {"fig12_star": 360.0}  # as the lockstep twin


def test_every_scenario_with_expectations_is_here():
    assert len(SCENARIOS) >= 12 and {"fig08_head_on", "fig13_active_four", "sea_head_on_ship"} <= set(SCENARIOS)


@pytest.mark.slow
@pytest.mark.interop
@pytest.mark.campaign  # not in CI yet: see the module docstring
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_over_mavlink_meets_its_expectations(name, tmp_path):
    sc = load_scenario(name)
    log = run_until_valid(sc, "tvo", duration_s=TEST_DURATION_S.get(name), workdir=tmp_path)
    v = log.extra["validity"]
    assert v["valid"], f"{name}: no valid run in {log.extra['attempts']} ([speed-up, valid]): {failed(v)}"
    m = evaluate(log, sc.method_config())
    what = "\n".join(f"  {e.target_name}({e.target_id}) {e.type} cpa {e.cpa_m:.2f} sep {e.separation_m:.2f} "
                     f"side {e.side} ahead {e.crossed_ahead} violation {e.violation_reason or '-'}"
                     for e in m.encounters)
    assert not unmet(m, sc.expect), f"{name} at speed-up {v['speedup']:g}: {unmet(m, sc.expect)}\n{what}"
