"""End to end, the telemetry faults of the README's fault catalogue not covered elsewhere: frozen telemetry, GPS
fix lost, GPS jump, and the daemon killed and restarted. `sitl vehicle` -> fault-injecting relay
(tests/mavlink_relay.py) -> `companion run` (guided_velocity, failsafe action "none": the autopilot stays in
GUIDED, so each recovery shows as the daemon commanding again).
"""

from __future__ import annotations

import time

import pytest

from tests.test_autopilot_failsafe_e2e import K, start, wait_line
from tests.test_daemon_e2e import Proc
from tests.test_own_state_e2e import wait_after

pytestmark = pytest.mark.interop  # real processes over loopback sockets


def test_frozen_telemetry_gps_fix_lost_gps_jump_and_daemon_restart(tmp_path):
    vehicle, daemon, _ = start(tmp_path, [], relay=True, extra='[failsafe]\naction = "none"\n')
    relay = vehicle.relay
    daemon2 = None
    try:
        wait_line(daemon, "-> active:", 60.0)
        time.sleep(2.0 / K)
        # frozen telemetry: the same position / attitude again and again -> rejected -> failsafe after 2 s
        n0 = len(daemon.snapshot())
        relay.fault = "freeze"
        hit = wait_after(daemon, n0, lambda x: "-> failsafe:" in x, 4.0 / K + 10.0)
        assert hit is not None and "position sample repeated" in hit, daemon.text()[-3000:]
        relay.fault = None
        assert wait_after(daemon, n0, lambda x: "failsafe -> active" in x, 20.0), daemon.text()[-3000:]
        # GPS fix lost: neutral, resumes with the fix
        n0 = len(daemon.snapshot())
        relay.fault = "no_fix"
        hit = wait_after(daemon, n0, lambda x: "-> failsafe:" in x, 10.0)
        assert hit is not None and "no GPS fix" in hit, daemon.text()[-3000:]
        line = wait_after(daemon, n0, lambda x: "state=failsafe" in x and "neutral=" in x, 10.0)
        assert line is not None and "neutral=0 " not in line, line
        relay.fault = None
        assert wait_after(daemon, n0, lambda x: "failsafe -> active" in x, 20.0), daemon.text()[-3000:]
        # GPS jump of ~1.1 km: rejected; persisting, it is taken as an estimator reset (logged)
        n0 = len(daemon.snapshot())
        relay.fault = "jump"
        assert wait_after(daemon, n0, lambda x: "own state rejected (jump" in x, 10.0), daemon.text()[-3000:]
        assert wait_after(daemon, n0, lambda x: "taken as the new position" in x, 10.0), daemon.text()[-3000:]
        relay.fault = None
        # killed (SIGKILL) and restarted: the new daemon finds GUIDED + armed and commands again
        daemon.p.kill()
        daemon.stop()
        daemon2 = Proc(daemon.args, tmp_path)
        assert daemon2.wait_for(lambda x: "-> active:" in x, 120.0) is not None, daemon2.text()[-3000:]
        assert daemon2.wait_for(lambda x: x.startswith("companion t=") and "sp=0 " not in x
                                and "state=active" in x, 20.0) is not None, daemon2.text()[-3000:]
    finally:
        relay.fault = None
        daemon.stop()
        if daemon2 is not None:
            daemon2.stop()
        vehicle.stop()
        relay.close()
