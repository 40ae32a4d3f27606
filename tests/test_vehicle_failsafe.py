"""`sitl vehicle`'s copy of ArduPilot Rover's EKF check, GCS failsafe and RC mode switch (sitl/vehicle_failsafe.py),
stepped in process (simulation time passed in)."""

from __future__ import annotations

from sitl.vehicle_failsafe import EKF_HEALTHY, EkfModel, parse_ekf_lost
from sitl.vehicle_modes import GUIDED, HOLD, MANUAL, RoverAutopilot, VehicleTruth


def run(ap: RoverAutopilot, t0: float, t1: float, dt: float = 0.02) -> float:
    t = t0
    while t < t1 - 1e-9:
        ap.step(t, VehicleTruth())
        t += dt
    return t


def texts(ap):
    return [x for _s, x in ap.texts]


def test_no_origin_refuses_arming_then_predicted_position_arms_and_fails_over_to_hold():
    ap = RoverAutopilot(ekf=EkfModel(origin_after_s=5.0, ready_after_s=20.0))
    assert ap.ekf.flags(1.0) & 16 == 0 and not ap.ekf.origin_set(1.0)
    assert not ap.arm(True, 1.0) and texts(ap) == ["PreArm: AHRS: waiting for home"]
    assert ap.set_mode(GUIDED, 6.0)  # disarmed: any mode
    assert ap.arm(True, 6.0)  # disarmed Rover accepts a predicted position
    t = run(ap, 6.0, 6.85)
    assert ap.mode == GUIDED  # the 10th bad check at 10 Hz comes 0.9 s after the first
    t = run(ap, t, 7.2)
    assert ap.mode == HOLD and ap.failsafe_ekf and texts(ap)[-2:] == ["EKF variance", "EKF failsafe!"]
    assert not ap.set_mode(GUIDED, t) and texts(ap)[-1] == "Flight mode change failed"
    t = run(ap, t, 21.5)
    assert not ap.failsafe_ekf and texts(ap)[-1] == "EKF failsafe cleared" and ap.mode == HOLD
    assert ap.ekf.flags(t) == EKF_HEALTHY and ap.set_mode(GUIDED, t)


def test_manual_is_not_taken_to_hold_by_the_ekf_failsafe():
    ap = RoverAutopilot(ekf=EkfModel(lost=(parse_ekf_lost("2:3"),)))
    ap.arm(True, 0.0)
    run(ap, 0.0, 4.0)
    assert ap.mode == MANUAL and ap.failsafe_ekf


def test_gcs_failsafe_after_timeouts_and_cleared():
    ap = RoverAutopilot()
    ap.params["FS_GCS_ENABLE"] = 1.0
    ap.set_mode(GUIDED, 0.0)
    ap.arm(True, 0.0)
    ap.heartbeat_from(255, 0.0)
    t = run(ap, 0.0, 6.4)  # 5 s FS_GCS_TIMEOUT + 1.5 s FS_TIMEOUT not yet
    assert ap.mode == GUIDED
    t = run(ap, t, 6.8)
    assert ap.mode == HOLD and texts(ap)[-1] == "GCS Failsafe"
    ap.heartbeat_from(255, t)
    run(ap, t, t + 0.3)
    assert texts(ap)[-1] == "GCS Failsafe Cleared"


def test_rc_mode_switch_changes_mode_on_a_new_position_only():
    ap = RoverAutopilot()
    ap.params["MODE_CH"] = 5.0
    ap.radio[5] = 1800  # position 6 at boot: only the reference
    t = run(ap, 0.0, 0.5)
    assert ap.mode == MANUAL
    ap.radio[5] = 1550  # position 4 -> MODE4 (GUIDED)
    run(ap, t, t + 0.3)
    assert ap.mode == GUIDED
