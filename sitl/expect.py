"""A scenario's ``[expect]`` block against a run's metrics: ``unmet(metrics, expect) -> [reasons]``.

The same judgement as tests/test_scenarios_paper.py (the lockstep twin): collisions, goal, violations at most,
encounters at least, and per target the first encounter's class, side at CPA, astern/ahead and separation.
Used by the over-MAVLink scenario test and tools/compare_over_mavlink.py.
"""

from __future__ import annotations


def has_expectations(expect) -> bool:
    return any(v is not None for v in (expect.collisions, expect.goal_reached, expect.max_violations,
                                       expect.min_encounters)) or bool(expect.targets)


def unmet(m, ex) -> list[str]:
    """What of ``ex`` (`sitl.scenario.Expect`) the run with metrics ``m`` (`RunMetrics`) did not meet."""
    out = []
    if ex.collisions is not None and m.collisions != ex.collisions:
        out.append(f"collisions {m.collisions} (expected {ex.collisions})")
    if ex.goal_reached is not None and m.goal_reached != ex.goal_reached:
        out.append(f"goal reached {m.goal_reached} (expected {ex.goal_reached})")
    if ex.max_violations is not None and m.violations > ex.max_violations:
        out.append(f"violations {m.violations} (at most {ex.max_violations})")
    if ex.min_encounters is not None and len(m.encounters) < ex.min_encounters:
        out.append(f"encounters {len(m.encounters)} (at least {ex.min_encounters})")
    for t in ex.targets:
        mine = [e for e in m.encounters if e.target_id == t.id]
        if not mine:
            out.append(f"no encounter with target {t.id}")
            continue
        e = mine[0]  # the first encounter with the target is the one the figure is about
        if t.encounter is not None and e.type != t.encounter.replace("_", "-"):
            out.append(f"target {t.id}: {e.type} (expected {t.encounter})")
        if t.side is not None and e.side != t.side:
            out.append(f"target {t.id}: passed on own {e.side} (expected {t.side})")
        if t.astern is not None and e.crossed_ahead is not (not t.astern):
            out.append(f"target {t.id}: crossed {'ahead' if e.crossed_ahead else 'astern'} "
                       f"(expected {'astern' if t.astern else 'ahead'})")
        if t.min_separation_m is not None and e.separation_m < t.min_separation_m:
            out.append(f"target {t.id}: separation {e.separation_m:.2f} m (at least {t.min_separation_m:g})")
    return out
