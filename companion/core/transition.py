"""The way to a new velocity: own ship's turn and speed change, checked against nearby targets (ours).

Eq 15 picks the free velocity nearest v_d as if own ship could take it at once. It cannot: a turn of Δψ
takes about |Δψ|/r_max plus the time to build up the yaw rate, and a small boat close to a target can
sweep through that target's obstacle on the way (measured on the star: own ship slowed right beside an
overtaking target, then turned back to its route across the target's bow, the chosen velocity free by
2-3 deg, and the turn through it hit; docs/results.md has the counts). So a candidate is also checked
along its transition: own ship turns the short way (the heading controller does) with the boat's yaw
acceleration and yaw-rate limits, changes speed at its surge-acceleration limit, and then holds the
candidate; each nearby target moves on at its reported velocity. A candidate fails when that path comes
closer to a target than r_R + r_o + margin (or than it is now, when it is already closer) and closer than
the candidate taken at once would. A candidate below ``min_heading_speed`` (waiting: a crawl with the heading
held) must also keep out of each close target's reach, the disc it could cover in ``tvo.reach_horizon_s`` had
it turned at once, by as much as the best escape at top speed would (less ``tvo.reach_slack_m``; at most by
the radius): the straight-line prediction calls waiting beside a passing target free, and on the
star both targets that hit a waiting own ship turned at their apexes 1-2 m from it (docs/results.md). A boat
with way on is left to the rest of the check. The pipeline applies this only to targets in close quarters (within
one such radius of their disc), and falls back to the plain selection when no candidate passes, so it
refines the TVO's answer and never leaves own ship without one. All three modes use it (it is part of
the selection, not of the expansion or COLREGS).
"""

from __future__ import annotations

import numpy as np

from companion.config import LimitsConfig


def heading_swept(t, dpsi_abs, limits: LimitsConfig) -> np.ndarray:
    """Angle turned by time t for a turn of |Δψ|: yaw acceleration up to r_max, then r_max, capped at |Δψ|."""
    a, r = limits.max_yaw_acc_rps2, limits.max_yaw_rate_rps
    t_ramp = r / a
    t = np.asarray(t, dtype=float)
    phi = np.where(t < t_ramp, 0.5 * a * t * t, r * t - 0.5 * r * t_ramp)
    return np.minimum(phi, dpsi_abs)


def transition_paths(own_psi: float, own_speed: float, cands, limits: LimitsConfig, min_heading_speed: float,
                     dt_s: float, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Own positions relative to now, (M, K, 2), at times (K,) dt, 2 dt, ..., for each candidate velocity (M, 2).

    Heading: the short way to the candidate's course (held where its speed is below ``min_heading_speed``,
    as the pipeline holds it there); speed: to |c| at ``max_surge_acc``. Midpoint integration.
    """
    c = np.asarray(cands, dtype=float).reshape(-1, 2)
    k = max(1, int(np.ceil(horizon_s / dt_s)))
    t = dt_s * np.arange(1, k + 1)
    tm = t - 0.5 * dt_s
    speed_c = np.hypot(c[:, 0], c[:, 1])
    course = np.arctan2(c[:, 1], c[:, 0])
    dpsi = np.pi - np.mod(np.pi - (course - own_psi), 2.0 * np.pi)  # wrap to (-π, π]
    dpsi = np.where(speed_c < min_heading_speed, 0.0, dpsi)
    psi = own_psi + np.sign(dpsi)[:, None] * heading_swept(tm[None, :], np.abs(dpsi)[:, None], limits)
    du = speed_c - own_speed
    u = own_speed + np.sign(du)[:, None] * np.minimum(np.abs(du)[:, None], limits.max_surge_acc_mps2 * tm[None, :])
    step = np.stack([u * np.cos(psi), u * np.sin(psi)], axis=-1) * dt_s
    return np.cumsum(step, axis=1), t


class TransitionCheck:
    """``candidate_filter`` (M, 2) -> (M,) bool: the way to each candidate keeps clear of targets p_rel, v_o, radius (N,).

    A candidate is blocked by a target when, on the way there (turn and speed change, then the candidate held
    to the horizon), own ship comes closer to it than its radius (r_R + r_o + margin; than the distance now
    where it is already closer) *and* closer than the candidate taken at once would: the check adds only what
    the transition adds; the straight part stays the obstacle polygon's call (its truncation chord included),
    so the expansion's choice of side is kept.
    """

    def __init__(self, p_rel, v_o, radius, own_psi: float, own_speed: float, limits: LimitsConfig,
                 min_heading_speed: float, dt_s: float, horizon_s: float, reach_s: float = 0.0,
                 reach_slack_m: float = 1.0, u_max: float = 0.0):
        self.p_rel = np.asarray(p_rel, dtype=float).reshape(-1, 2)
        self.v_o = np.asarray(v_o, dtype=float).reshape(-1, 2)
        self.own_psi, self.own_speed, self.limits = float(own_psi), float(own_speed), limits
        self.min_heading_speed, self.dt_s, self.horizon_s = min_heading_speed, dt_s, horizon_s
        now = np.hypot(self.p_rel[:, 0], self.p_rel[:, 1])
        self.keep = np.minimum(np.asarray(radius, dtype=float).reshape(-1), now * (1.0 - 1e-6))
        # the step times and the targets' tracks over the horizon are the same for every candidate
        k = max(1, int(np.ceil(horizon_s / dt_s)))
        self.t = dt_s * np.arange(1, k + 1)
        self.tgt = self.p_rel[None, :, :] + self.t[:, None, None] * self.v_o[None, :, :]  # (K, N, 2)
        # reach (waiting candidates only): target j could be anywhere within |v_o| t of where it is now, had it
        # turned at once; keep out of it as far as the best of a fan of escapes at top speed does, less the slack
        self.reach_k = int(np.count_nonzero(self.t <= reach_s + 1e-9)) if reach_s > 0.0 else 0
        if self.reach_k:
            self.reach_r = self.t[: self.reach_k, None] * np.hypot(self.v_o[:, 0], self.v_o[:, 1])[None, :]  # (Kr, N)
            fan = np.linspace(-np.pi, np.pi, 36, endpoint=False) + own_psi
            esc = u_max * np.stack([np.cos(fan), np.sin(fan)], axis=1)
            q_esc, _ = transition_paths(self.own_psi, self.own_speed, esc, limits, min_heading_speed, dt_s, horizon_s)
            best = np.max(self._reach_clearance(q_esc), axis=0)  # (N,) the best escape's clearance
            self.reach_keep = np.minimum(np.asarray(radius, dtype=float).reshape(-1), best - reach_slack_m)

    def _reach_clearance(self, q) -> np.ndarray:
        """(M, N) smallest distance minus target reach over the reach horizon along own paths q (M, K, 2)."""
        d = q[:, : self.reach_k, None, :] - self.p_rel[None, None, :, :]  # (M, Kr, N, 2)
        return np.min(np.hypot(d[..., 0], d[..., 1]) - self.reach_r[None], axis=1)

    def blocking(self, cands) -> np.ndarray:
        """(M, N) bool: target j comes too close on the way to candidate i, closer than the candidate itself would."""
        c = np.asarray(cands, dtype=float).reshape(-1, 2)
        q, _ = transition_paths(self.own_psi, self.own_speed, c, self.limits, self.min_heading_speed, self.dt_s,
                                self.horizon_s)
        way = _min_dist2(self.tgt, q)
        at_once = _min_dist2(self.tgt, self.t[None, :, None] * c[:, None, :])
        blocked = (way < (self.keep * self.keep)[None, :]) & (way < at_once)
        if self.reach_k:  # waiting (a crawl, heading held) where a close target could reach own ship by turning
            wait = np.hypot(c[:, 0], c[:, 1]) < self.min_heading_speed
            if wait.any():
                blocked[wait] |= self._reach_clearance(q[wait]) < self.reach_keep[None, :]
        return blocked

    def __call__(self, cands) -> np.ndarray:
        return ~np.any(self.blocking(cands), axis=1)


def _min_dist2(tgt, q) -> np.ndarray:
    """(M, N) smallest squared distance over the K steps between targets tgt (K, N, 2) and own paths q (M, K, 2)."""
    d = tgt[None, :, :, :] - q[:, :, None, :]  # (M, K, N, 2)
    return np.min(d[..., 0] ** 2 + d[..., 1] ** 2, axis=1)
