"""The daemon's failsafe / takeover state machine. Pure: typed inputs in, state + actions out.

No clock, no socket: ``FailsafeMachine.update(Inputs) -> Output`` is called once per control tick with
the tick time and the latest facts (last heartbeat time, mode, armed, last position time, GPS fix,
operator switch PWM, a risk summary). It returns what the daemon must do this tick:

- ``command``: send the pipeline's setpoints (only in ACTIVE / HANDING_BACK);
- ``neutral``: send the output mode's neutral setpoint (a failsafe stop of a boat we were driving);
- ``actions``: one-shot requests (set a mode, hand back to AUTO, release the overrides);
- ``transition``: the state change of this tick with its reason (the daemon logs and announces it).

States (``State``), in priority order of what decides them:

1. DISABLED — operator switch off (or configured but never seen): no commands at all, not even neutral.
2. FAILSAFE — no autopilot HEARTBEAT for ``heartbeat_timeout_s``, no position for ``position_timeout_s``
   (both: neutral + the configured ``action``, e.g. request HOLD) or no GPS fix (neutral only; resumes by
   itself when the fix is back). Neutral and the action are sent only when the daemon was driving the
   boat ("engaged"); in STANDBY the autopilot is on its own mission and is left alone.
3. Mode logic:
   - ``takeover = "always"``: ACTIVE while the autopilot is armed and in the output's mode (MANUAL for
     rc_override, GUIDED otherwise); WAITING before that.
   - ``takeover = "on_risk"``: STANDBY while the autopilot runs its mission in AUTO; on risk
     (μ_comp ≥ ``mu_on`` with TCPA > 0, or an open encounter in which own ship gives way) TAKING_OVER
     (request the output's mode) -> ACTIVE; once clear (every μ_comp < ``mu_clear`` or TCPA ≤ 0, no
     give-way encounter open) for ``clear_s``: HANDING_BACK (MISSION_SET_CURRENT + AUTO) -> STANDBY.
   - The autopilot leaving the mode the daemon commands (ACTIVE, or a mode other than AUTO/ours while
     taking over or handing back) is a pilot takeover: PILOT, latched. It is cleared by the operator
     switch going off and on, by the autopilot going back to AUTO (on_risk), or, with
     ``resume_on_mode``, by the autopilot going back to the output's mode (always).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from companion.config import _p

US = 1_000_000
GIVE_WAY_ENCOUNTERS = frozenset({"head_on", "overtaking", "crossing_give_way", "rule18_give_way"})


class State(enum.StrEnum):
    WAITING = "waiting"
    STANDBY = "standby"
    TAKING_OVER = "taking_over"
    ACTIVE = "active"
    HANDING_BACK = "handing_back"
    PILOT = "pilot"
    DISABLED = "disabled"
    FAILSAFE = "failsafe"


ENGAGED = frozenset({State.TAKING_OVER, State.ACTIVE, State.HANDING_BACK})


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True, kw_only=True)
class FailsafeConfig:
    """[failsafe]"""

    heartbeat_timeout_s: float = _p("s", 0.0, lo_open=True, default=3.0)  # no autopilot HEARTBEAT
    position_timeout_s: float = _p("s", 0.0, lo_open=True, default=2.0)  # no GLOBAL_POSITION_INT
    require_gps_fix: bool = True  # GPS_RAW_INT.fix_type must be >= min_fix_type (unknown = no fix)
    min_fix_type: int = _p("-", 0, 8, default=3)  # 3 = 3D fix
    action: str = field(default="hold", metadata={"choices": ("hold", "none")})  # on heartbeat/position loss


@dataclass(frozen=True, kw_only=True)
class TakeoverConfig:
    """[takeover]"""

    mode: str = field(default="always", metadata={"choices": ("always", "on_risk")})
    mu_on: float = _p("-", 0.0, 1.0, default=0.5)  # take over at mu_comp >= mu_on with TCPA > 0
    mu_clear: float = _p("-", 0.0, 1.0, default=0.2)  # clear when every mu_comp < mu_clear (or TCPA <= 0)
    give_way: bool = True  # an open encounter in which own ship gives way is a risk by itself
    clear_s: float = _p("s", 0.0, default=10.0)  # clear this long before handing back
    mode_timeout_s: float = _p("s", 0.0, lo_open=True, default=5.0)  # autopilot must switch mode within
    resume_on_mode: bool = False  # always: resume after a pilot takeover when the mode comes back


@dataclass(frozen=True, kw_only=True)
class OperatorConfig:
    """[operator] enable switch on an RC channel (RC_CHANNELS); channel 0 = no switch."""

    channel: int = _p("-", 0, 18, default=0)
    threshold_us: int = _p("us", 800, 2200, default=1700)
    enabled_above: bool = True  # enabled when PWM >= threshold (false: when PWM < threshold)


# --------------------------------------------------------------------------- inputs / outputs


@dataclass(frozen=True)
class RiskSummary:
    """What the avoidance layer says about taking over and handing back."""

    risk: bool = False
    clear: bool = True
    reason: str = ""
    mmsi: int | None = None  # the target behind ``reason``


@dataclass(frozen=True)
class Inputs:
    t_us: int
    heartbeat_t_us: int | None = None  # receive time of the last autopilot HEARTBEAT
    mode: str | None = None  # autopilot mode name ("MANUAL", "AUTO", "GUIDED", "HOLD", ...)
    armed: bool = False
    position_t_us: int | None = None  # receive time of the last GLOBAL_POSITION_INT
    gps_fix: int | None = None  # GPS_RAW_INT.fix_type (None: never seen)
    operator_pwm: int | None = None  # the operator channel from RC_CHANNELS (None: never seen)
    risk: RiskSummary = field(default_factory=RiskSummary)


@dataclass(frozen=True)
class Action:
    kind: str  # "set_mode" (arg: mode name), "handback" (AUTO at the next item), "release"
    arg: str = ""


@dataclass(frozen=True)
class Transition:
    t_us: int
    old: State
    new: State
    reason: str

    def __str__(self) -> str:
        return f"{self.old} -> {self.new}: {self.reason}"


@dataclass(frozen=True)
class Output:
    state: State
    reason: str
    command: bool = False
    neutral: bool = False
    actions: tuple[Action, ...] = ()
    transition: Transition | None = None


# --------------------------------------------------------------------------- risk summary


def assess_risk(ids, mu_comp, tcpa, encounter, cfg: TakeoverConfig) -> RiskSummary:
    """Risk / clear from one avoidance decision (arrays over targets; ``encounter`` names per target)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if ids.size == 0:
        return RiskSummary(False, True, "no targets")
    mu = np.asarray(mu_comp, dtype=float).reshape(-1)
    tc = np.asarray(tcpa, dtype=float).reshape(-1)
    enc = tuple(encounter) if len(encounter) == ids.size else ("none",) * ids.size
    closing = tc > 0
    hot = closing & (mu >= cfg.mu_on)
    give = np.array([cfg.give_way and e in GIVE_WAY_ENCOUNTERS for e in enc], dtype=bool)
    if hot.any() or give.any():
        score = np.where(hot | give, mu, -1.0)
        i = int(np.argmax(score))
        why = f"give-way {enc[i]}" if give[i] else "collision risk"
        return RiskSummary(True, False, f"{why}: MMSI {int(ids[i])} mu {mu[i]:.2f} TCPA {tc[i]:.0f} s",
                           int(ids[i]))
    still = closing & (mu >= cfg.mu_clear)
    if still.any():
        i = int(np.argmax(np.where(still, mu, -1.0)))
        return RiskSummary(False, False, f"MMSI {int(ids[i])} mu {mu[i]:.2f} TCPA {tc[i]:.0f} s", int(ids[i]))
    return RiskSummary(False, True, "clear")


# --------------------------------------------------------------------------- the machine


class FailsafeMachine:
    """One instance per daemon run. ``required_mode``: the autopilot mode the output needs."""

    def __init__(self, failsafe: FailsafeConfig, takeover: TakeoverConfig, operator: OperatorConfig,
                 required_mode: str):
        self.fs, self.to, self.op = failsafe, takeover, operator
        self.required_mode = required_mode
        self.state = State.WAITING
        self.reason = "starting"
        self.cause = "start"  # a stable key of the reason: a new cause in the same state is a transition
        self.since_us: int | None = None
        self.engaged = False  # the daemon was driving the boat (set in TAKING_OVER/ACTIVE/HANDING_BACK)
        self.pilot_latched = False
        self._clear_since_us: int | None = None
        self._pending_since_us: int | None = None  # TAKING_OVER / HANDING_BACK request time
        self._retry_after_us: int | None = None
        self._operator_enabled: bool | None = None
        self._hold_sent = False
        self.transitions: list[Transition] = []

    # -- helpers
    def operator_enabled(self, pwm: int | None) -> bool:
        if self.op.channel == 0:
            return True
        if pwm is None or pwm == 0 or pwm == 65535:
            return False
        return (pwm >= self.op.threshold_us) if self.op.enabled_above else (pwm < self.op.threshold_us)

    def _failsafe(self, i: Inputs) -> tuple[str, str, bool] | None:
        """(cause, reason, take the configured action) when a failsafe applies."""
        t = i.t_us
        if i.heartbeat_t_us is None:
            return None  # never seen: WAITING, not a loss
        age = (t - i.heartbeat_t_us) / US
        if age > self.fs.heartbeat_timeout_s:
            return "heartbeat", f"no autopilot heartbeat for {age:.1f} s (> {self.fs.heartbeat_timeout_s:g} s)", True
        if i.position_t_us is not None:
            age = (t - i.position_t_us) / US
            if age > self.fs.position_timeout_s:
                return "position", f"no position for {age:.1f} s (> {self.fs.position_timeout_s:g} s)", True
            if self.fs.require_gps_fix:
                if i.gps_fix is None:
                    return "gps_fix", "no GPS fix (no GPS_RAW_INT)", False
                if i.gps_fix < self.fs.min_fix_type:
                    return "gps_fix", f"no GPS fix (fix type {i.gps_fix} < {self.fs.min_fix_type})", False
        return None

    # -- the step
    def update(self, i: Inputs) -> Output:
        prev = self.state
        actions: list[Action] = []
        new, cause, reason = self._decide(i, actions)
        transition = None
        if new != prev or cause != self.cause:
            transition = Transition(i.t_us, prev, new, reason)
            self.transitions.append(transition)
            self.since_us = i.t_us
            if new in (State.PILOT, State.DISABLED) and (prev in ENGAGED or self.engaged):
                actions.append(Action("release"))  # hand the channels back at once (rc_override)
        if new != State.FAILSAFE:
            self._hold_sent = False
        self.state, self.cause, self.reason = new, cause, reason
        if new in ENGAGED:
            self.engaged = True
        elif new != State.FAILSAFE:
            self.engaged = False
        command = new == State.ACTIVE or (new == State.HANDING_BACK and i.mode == self.required_mode)
        neutral = new == State.FAILSAFE and self.engaged
        return Output(new, reason, command, neutral, tuple(actions), transition)

    def _keep(self, state: State) -> tuple[State, str, str]:
        return state, self.cause, self.reason

    def _decide(self, i: Inputs, actions: list[Action]) -> tuple[State, str, str]:
        # 1. operator switch
        enabled = self.operator_enabled(i.operator_pwm)
        was, self._operator_enabled = self._operator_enabled, enabled
        if not enabled:
            self._clear_since_us = self._pending_since_us = None
            if i.operator_pwm is None:
                return State.DISABLED, "operator", f"operator switch (RC{self.op.channel}) not seen yet"
            if self.state == State.DISABLED and self.cause == "operator":
                return self._keep(State.DISABLED)
            return State.DISABLED, "operator", f"operator switch RC{self.op.channel} off ({i.operator_pwm} us)"
        if was is False:
            self.pilot_latched = False  # switch off -> on re-arms after a pilot takeover
        # 2. failsafes
        fs = self._failsafe(i)
        if fs is not None:
            cause, reason, act = fs
            if act and self.fs.action == "hold" and not self._hold_sent and (self.state in ENGAGED or self.engaged):
                actions.append(Action("set_mode", "HOLD"))
                self._hold_sent = True
            self._clear_since_us = self._pending_since_us = None
            if self.state == State.FAILSAFE and self.cause == cause:
                return self._keep(State.FAILSAFE)
            return State.FAILSAFE, cause, reason
        if i.heartbeat_t_us is None or i.mode is None:
            return State.WAITING, "no_heartbeat", "no autopilot heartbeat yet"
        if i.position_t_us is None:
            return State.WAITING, "no_position", "no position yet"
        # 3. mode logic
        if self.to.mode == "always":
            return self._always(i)
        return self._on_risk(i, actions)

    def _pilot(self, i: Inputs) -> tuple[State, str, str]:
        self.pilot_latched = True
        self._clear_since_us = self._pending_since_us = None
        return State.PILOT, "pilot", f"pilot took over: autopilot left {self.required_mode} for {i.mode}"

    def _waiting(self, cause: str, reason: str) -> tuple[State, str, str]:
        if self.state == State.WAITING and self.cause == cause:
            return self._keep(State.WAITING)
        return State.WAITING, cause, reason

    def _always(self, i: Inputs) -> tuple[State, str, str]:
        req = self.required_mode
        in_mode = i.mode == req
        if self.state == State.PILOT and self.pilot_latched:
            if in_mode and self.to.resume_on_mode:
                self.pilot_latched = False
            else:
                return self._keep(State.PILOT)
        if self.state == State.ACTIVE:
            if not in_mode:
                return self._pilot(i)
            if not i.armed:
                return State.WAITING, "disarmed", f"autopilot disarmed in {req}"
            return self._keep(State.ACTIVE)
        if not in_mode:
            return self._waiting(f"mode:{i.mode}", f"autopilot in {i.mode}, waiting for {req}")
        if not i.armed:
            return self._waiting("disarmed", f"autopilot in {req} but disarmed")
        return State.ACTIVE, "active", f"autopilot armed in {req}: commanding"

    def _on_risk(self, i: Inputs, actions: list[Action]) -> tuple[State, str, str]:
        req, risk, t = self.required_mode, i.risk, i.t_us
        st = self.state
        if st == State.PILOT and self.pilot_latched:
            if i.mode != "AUTO":
                return self._keep(State.PILOT)
            self.pilot_latched = False
            st = State.WAITING
        timeout = self.to.mode_timeout_s * US
        if st == State.TAKING_OVER:
            if i.mode == req:
                self._clear_since_us = None
                return State.ACTIVE, "active", f"took over in {req}"
            if i.mode != "AUTO":
                return self._pilot(i)
            if self._pending_since_us is not None and t - self._pending_since_us > timeout:
                self._pending_since_us = None
                self._retry_after_us = t + timeout
                return State.STANDBY, "takeover_failed", f"takeover failed: autopilot did not switch to {req}"
            return self._keep(State.TAKING_OVER)
        if st == State.HANDING_BACK:
            if i.mode == "AUTO":
                self._pending_since_us = None
                return State.STANDBY, "handed_back", "handed back to AUTO"
            if i.mode != req:
                return self._pilot(i)
            if self._pending_since_us is not None and t - self._pending_since_us > timeout:
                self._pending_since_us = self._clear_since_us = None
                return State.ACTIVE, "handback_failed", "hand-back failed: autopilot did not switch to AUTO"
            return self._keep(State.HANDING_BACK)
        if st == State.ACTIVE:
            if i.mode != req:
                return self._pilot(i)
            if risk.clear:
                if self._clear_since_us is None:
                    self._clear_since_us = t
                if (t - self._clear_since_us) / US >= self.to.clear_s:
                    self._pending_since_us = t
                    actions.append(Action("handback"))
                    return State.HANDING_BACK, "handback", f"clear for {self.to.clear_s:g} s: handing back to AUTO"
            else:
                self._clear_since_us = None
            return self._keep(State.ACTIVE)
        # STANDBY / WAITING / recovering from FAILSAFE or DISABLED
        if i.mode != "AUTO":
            if st == State.FAILSAFE and self.engaged and i.mode == req and i.armed:
                return State.ACTIVE, "active", f"failsafe cleared, still in {req}: commanding"
            return self._waiting(f"mode:{i.mode}", f"autopilot in {i.mode}, waiting for AUTO")
        if not i.armed:
            return self._waiting("disarmed", "autopilot in AUTO but disarmed")
        if risk.risk and (self._retry_after_us is None or t >= self._retry_after_us):
            self._retry_after_us = None
            self._pending_since_us = t
            actions.append(Action("set_mode", req))
            return State.TAKING_OVER, "taking_over", f"taking over ({req}): {risk.reason}"
        if st == State.STANDBY:
            return self._keep(State.STANDBY)
        return State.STANDBY, "standby", "autopilot armed in AUTO: watching"
