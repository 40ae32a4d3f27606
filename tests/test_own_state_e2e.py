"""End to end: own state from the autopilot is validated (companion/own_state_check.py).

`sitl vehicle` -> a fault-injecting relay (tests/mavlink_relay.py) -> `companion run` (guided_velocity, failsafe
action "none" so that the autopilot stays in GUIDED and the daemon resumes by itself). A NaN yaw and then a
position at lat 91° / lon 181° arrive for 4 s (vehicle time) each: each is rejected, counted and logged, and after
the 2 s position timeout the daemon goes to its failsafe and sends neutral; valid telemetry again -> commanding.
"""

from __future__ import annotations

import time

from tests.test_autopilot_failsafe_e2e import K, start, wait_line


def wait_after(daemon, n0: int, pred, timeout: float) -> str | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for _t, _s, line in daemon.snapshot()[n0:]:
            if pred(line):
                return line
        time.sleep(0.05)
    return None


def test_nan_yaw_and_lat_91_are_rejected_counted_and_lead_to_the_failsafe(tmp_path):
    vehicle, daemon, _ = start(tmp_path, [], relay=True, extra='[failsafe]\naction = "none"\n')
    relay = vehicle.relay
    try:
        wait_line(daemon, "-> active:", 60.0)
        time.sleep(2.0 / K)
        for fault, key, why in (("yaw_nan", "heading_not_finite", "heading or yaw rate not finite"),
                                ("lat91", "lat_lon_range", "out of range")):
            n0 = len(daemon.snapshot())
            relay.fault = fault
            hit = wait_after(daemon, n0, lambda line: "-> failsafe:" in line, 4.0 / K + 10.0)
            lines = [x for _t, _s, x in daemon.snapshot()[n0:]]
            assert hit is not None, "\n".join(lines)[-4000:]
            assert "no position for" in hit and "rejected: " in hit and why in hit, hit
            assert any(f"own state rejected ({key}" in x for x in lines), "\n".join(lines)[-3000:]
            n1 = len(daemon.snapshot())
            line = wait_after(daemon, n1, lambda x: "state=failsafe" in x and "neutral=" in x, 10.0)
            assert line is not None and "neutral=0 " not in line, line
            relay.fault = None
            assert wait_after(daemon, n1, lambda x: "failsafe -> active" in x, 20.0) is not None, \
                daemon.text()[-3000:]
        assert relay.rewritten > 0
    finally:
        relay.fault = None
        daemon.stop()
        vehicle.stop()
        relay.close()
