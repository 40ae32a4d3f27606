"""ArduPilot Rover's estimator check and failsafes inside `sitl vehicle` (mixed into
`sitl.vehicle_modes.RoverAutopilot`; what is reproduced and from where: that module's docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass

MANUAL, ACRO, STEERING, HOLD, LOITER, AUTO, RTL, GUIDED = 0, 1, 3, 4, 5, 10, 11, 15

# MAVLink EKF_STATUS_FLAGS
EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT, EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS = 1, 2, 4, 8, 16
EKF_POS_VERT_ABS, EKF_CONST_POS_MODE, EKF_PRED_POS_HORIZ_REL, EKF_PRED_POS_HORIZ_ABS = 32, 128, 256, 512
EKF_HEALTHY = (EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT | EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS
               | EKF_POS_VERT_ABS | EKF_PRED_POS_HORIZ_REL | EKF_PRED_POS_HORIZ_ABS)
REQUIRES_POSITION = (AUTO, GUIDED, RTL, LOITER)
MODE_SWITCH_BANDS_US = (1231, 1361, 1491, 1621, 1750)  # RC_Channel::read_mode_switch
EKF_CHECK_ITERATIONS_MAX = 10  # Rover/ekf_check.cpp, at 10 Hz


@dataclass
class EkfModel:
    """When the simulated estimator has an origin and a position (simulation time, s)."""

    origin_after_s: float = 0.0
    ready_after_s: float = 0.0
    lost: tuple[tuple[float, float], ...] = ()  # (from, duration) without a position estimate

    def origin_set(self, t: float) -> bool:
        return t >= self.origin_after_s

    def position_ok(self, t: float) -> bool:
        return self.origin_set(t) and t >= self.ready_after_s and not any(a <= t < a + d for a, d in self.lost)

    def flags(self, t: float) -> int:
        if self.position_ok(t):
            return EKF_HEALTHY
        if self.origin_set(t):
            return EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_CONST_POS_MODE | EKF_PRED_POS_HORIZ_ABS
        return EKF_ATTITUDE | EKF_CONST_POS_MODE


def parse_ekf_lost(spec: str) -> tuple[float, float]:
    """``T:DUR`` (s) -> (T, DUR)."""
    a, sep, d = spec.partition(":")
    try:
        t0, dur = float(a), float(d)
    except ValueError:
        t0 = dur = math.nan
    if not sep or not (math.isfinite(t0) and math.isfinite(dur) and t0 >= 0 and dur > 0):
        raise ValueError(f"--ekf-lost {spec!r}: expected T:DURATION in seconds (T >= 0, DURATION > 0)")
    return t0, dur


class RoverFailsafes:
    """Needs RoverAutopilot's fields: params, mode, armed, overrides, texts, ekf, failsafe_ekf and the private
    failsafe counters; ``rc_in``, ``set_mode`` and ``gcs_sysid``."""

    def position_ok(self, t: float) -> bool:
        """Rover::ekf_position_ok: disarmed a predicted position will do, armed it must be a real one."""
        return self.ekf.position_ok(t) or (not self.armed and self.ekf.origin_set(t))

    # 10 Hz, as Rover's scheduler runs these
    def heartbeat_from(self, sysid: int, t: float) -> None:
        if sysid == self.gcs_sysid:
            self._gcs_seen_t = t

    def update_failsafes(self, t: float) -> None:
        if t < self._next_check_t - 1e-9:
            return
        self._next_check_t = t + 0.1
        self._read_mode_switch(t)
        self._ekf_check(t)
        self._gcs_failsafe_check(t)

    def _to_hold(self) -> None:
        self.mode = HOLD

    def _ekf_check(self, t: float) -> None:
        if not self.ekf.origin_set(t):
            return
        if not self.armed or self.params.get("FS_EKF_THRESH", 0.8) <= 0:
            self._ekf_fail_count = 0
            self._ekf_off()
            return
        if not self.ekf.position_ok(t):  # ekf_over_threshold: position not ok once armed
            if not self.failsafe_ekf:
                self._ekf_fail_count += 1
                if self._ekf_fail_count >= EKF_CHECK_ITERATIONS_MAX:
                    self._ekf_fail_count = EKF_CHECK_ITERATIONS_MAX
                    if not self._ekf_warned:
                        self._ekf_warned = True
                        self.texts.append((2, "EKF variance"))
                    self.failsafe_ekf = True
                    self.texts.append((2, "EKF failsafe!"))
                    if self.mode in REQUIRES_POSITION and int(self.params.get("FS_EKF_ACTION", 1)) != 0:
                        self._to_hold()
        elif self._ekf_fail_count > 0:
            self._ekf_fail_count -= 1
            if self.failsafe_ekf and self._ekf_fail_count == 0:
                self._ekf_off()

    def _ekf_off(self) -> None:
        if self.failsafe_ekf:
            self.failsafe_ekf = False
            self._ekf_warned = False
            self.texts.append((2, "EKF failsafe cleared"))

    def _gcs_failsafe_check(self, t: float) -> None:
        p = self.params
        if not p.get("FS_GCS_ENABLE", 0) or self._gcs_seen_t is None:
            on = False
        else:
            on = t - self._gcs_seen_t >= p.get("FS_GCS_TIMEOUT", 5.0)
        if on and self._fs_bits_since is None:
            self._fs_bits_since = t
        if not on:
            self._fs_bits_since = None
            if self._fs_triggered:
                self._fs_triggered = False
                self.texts.append((6, "GCS Failsafe Cleared"))
            return
        if not self._fs_triggered and t - self._fs_bits_since > p.get("FS_TIMEOUT", 1.5) \
                and self.mode not in (HOLD, RTL):
            self._fs_triggered = True
            self.texts.append((4, "GCS Failsafe"))
            self.overrides.clear()
            if int(p.get("FS_ACTION", 2)) != 0:
                self._to_hold()

    def _read_mode_switch(self, t: float) -> None:
        ch = int(self.params.get("MODE_CH", 0))
        if not 1 <= ch <= 18:
            self._mode_switch_pos = None
            return
        pwm = self.rc_in(ch, t)
        pos = sum(pwm >= b for b in MODE_SWITCH_BANDS_US)
        prev, self._mode_switch_pos = self._mode_switch_pos, pos
        if prev is None or pos == prev:
            return
        mode = int(self.params.get(f"MODE{pos + 1}", MANUAL))
        if mode != self.mode:
            self.set_mode(mode, t)  # ModeReason::RC_COMMAND
