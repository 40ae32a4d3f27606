"""Target tracks from position/velocity reports: one constant-velocity Kalman filter per target, closed form.

State x = [n, e, vn, ve] (m, m/s). A report measures all four (H = I, R = diag(σ_p², σ_p², σ_v², σ_v²)), or
only the position when its velocity is unknown (vn = ve = NaN: AIS course / speed "not available"; H = [I 0]).
Process noise is white acceleration of std ``accel_sigma_mps2`` (filterpy's ``Q_discrete_white_noise``
model). Reports come at irregular intervals (AIS: 2 s to minutes): the filter is predicted to each report's
time, then updated.

Closed form: R and Q are the same on both axes and a new track's P is diagonal, so P stays block-diagonal
with the *same* 2x2 block [[pa, pb], [pb, pc]] (position, position-velocity, velocity variance) for north and
east, whatever the sequence of reports. The filter is therefore three numbers plus the state, predicted
and updated with scalar arithmetic (the same maths as filterpy's ``KalmanFilter.predict`` / ``update``: see
tests/test_tracker.py, equal to rounding) at a few µs per report instead of ~200 µs.

A new track whose report has no velocity starts at v = 0 with velocity std ``unknown_speed_sigma_mps``:
its predicted position uncertainty (and the radius inflation, ``inflate_sigmas``) grows with that until
successive positions give the velocity.

Plausibility (never obeyed blindly): a reported speed above ``max_speed_mps`` is not used (the report
updates the position only; ``flagged['implausible_speed']``). A report whose position is farther from the
track's last report than ``max_speed_mps``·dt + ``jump_margin_m`` (a teleport) is *held* as a hypothesis
(``rejected['implausible']``) and the track carries on; the next report decides: if it is consistent with
the hypothesis and not with the track, the track is re-initialised at that report (``flagged['jump_confirmed']``,
``Track.jumps``); if it is consistent with the track, the hypothesis is discarded. ``events`` lists (t_us, id,
what) of these for the caller to log (the core does no I/O).

Track cap (``max_tracks``): when full, a new target is ranked against the tracks by its distance at the
closest point of approach to the reference (own ship, ``set_reference``; the origin at rest when unset)
within ``cap_horizon_s``, ties by range: the least dangerous of all is dropped (``rejected['track_cap']``),
so the nearest and most dangerous are kept.

``predict(t_us)`` works on stacked copies of the states (one array op for all tracks), so it is idempotent.

Rejections in ``rejected`` by reason: 'own' (own id), 'nan' (non-finite position, or infinite velocity),
'range' (from the origin > max_range), 'stale' (older than max_age before the newest time seen),
'out_of_order' (not newer than the track's last update; an exact repeat of the time counts here too),
'implausible' (a held jump), 'track_cap'.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from companion.config import TrackerConfig
from companion.core.types import US, TargetReport, TargetSet


@dataclass(slots=True)
class Track:
    """One target's filter (state n, e, vn, ve; per-axis covariance pa, pb, pc) and the latest facts about it."""

    target_id: int
    n: float
    e: float
    vn: float
    ve: float
    pa: float  # position variance (each axis), m²
    pb: float  # position-velocity covariance, m²/s
    pc: float  # velocity variance, m²/s²
    t_us: int  # time of the last accepted report (the filter's time)
    radius: float  # configuration radius r_o, m (before uncertainty inflation)
    nav_status: int
    heading: float  # rad, NaN when unknown
    last_xy: tuple[float, float]  # position of the last accepted report (the jump test's reference)
    n_reports: int = 1
    source: str = "ais"
    jumps: int = 0  # times re-initialised after a confirmed jump
    held: TargetReport | None = None  # a jump report waiting for confirmation

    @property
    def x(self) -> np.ndarray:
        """State [n, e, vn, ve]."""
        return np.array([self.n, self.e, self.vn, self.ve])

    @property
    def P(self) -> np.ndarray:
        """The full 4x4 covariance of [n, e, vn, ve]."""
        p = np.zeros((4, 4))
        for i in (0, 1):
            p[i, i], p[i, i + 2], p[i + 2, i], p[i + 2, i + 2] = self.pa, self.pb, self.pb, self.pc
        return p


def _cpa_distance(pn, pe, vn, ve, horizon_s: float):
    """Distance at the closest point of approach within [0, horizon_s] for relative positions (pn, pe) and
    velocities (vn, ve), arrays over targets (``Tracker._make_room`` writes the same for one in scalars)."""
    vv = vn * vn + ve * ve
    t = np.clip(-(pn * vn + pe * ve) / np.maximum(vv, 1e-12), 0.0, horizon_s)
    return np.hypot(pn + vn * t, pe + ve * t)


class Tracker:
    """Tracks keyed by target id (MMSI); pure: time comes in as ``t_us`` with every call."""

    def __init__(self, cfg: TrackerConfig, own_id: int | None = None):
        self.cfg = cfg
        self.own_id = own_id
        self.tracks: dict[int, Track] = {}
        self.rejected: Counter[str] = Counter()
        self.flagged: Counter[str] = Counter()  # used with a caveat: no_velocity, implausible_speed, jump_confirmed
        self.accepted = 0
        self.events: deque[tuple[int, int, str]] = deque(maxlen=1024)  # (t_us, id, what) for the caller to log
        self._t_latest_us: int | None = None
        self._rp, self._rv = cfg.pos_sigma_m**2, cfg.vel_sigma_mps**2
        self._var = cfg.accel_sigma_mps2**2
        self._ref = (0.0, 0.0, 0.0, 0.0)  # own n, e, vn, ve for the track cap's ranking
        self._stack_cache: tuple | None = None  # (ids, S (N, 8), t_us (N,)): see _stack
        self._rows: dict[int, int] = {}  # id -> row of the stack
        self._cap_cache: tuple[int, int, float, float] | None = None  # see _least_dangerous

    def __len__(self) -> int:
        return len(self.tracks)

    def set_reference(self, n: float, e: float, vn: float = 0.0, ve: float = 0.0) -> None:
        """Own ship's position and velocity (NED) for ranking targets when the track cap is reached (the
        ranking is recomputed when tracks change or a second has passed)."""
        vals = (float(n), float(e), float(vn), float(ve))
        if all(math.isfinite(v) for v in vals):
            self._ref = vals

    def _see(self, t_us: int) -> None:
        if self._t_latest_us is None or t_us > self._t_latest_us:
            self._t_latest_us = int(t_us)

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        return False

    # ------------------------------------------------------------------ reports

    def report(self, rep: TargetReport) -> bool:
        """Predict the target's filter to ``rep.t_us`` and update it with the report (new track on first
        report); False = not used (rejected, or held as a jump hypothesis)."""
        cfg = self.cfg
        tid = int(rep.target_id)
        if self.own_id is not None and tid == self.own_id:
            return self._reject("own")
        x, y, vn, ve = float(rep.x), float(rep.y), float(rep.vn), float(rep.ve)
        if not (math.isfinite(x) and math.isfinite(y)) or math.isinf(vn) or math.isinf(ve):
            return self._reject("nan")
        if math.hypot(x, y) > cfg.max_range_m:
            return self._reject("range")
        t_us = int(rep.t_us)
        if self._t_latest_us is not None and self._t_latest_us - t_us > cfg.max_age_s * US:
            return self._reject("stale")
        tr = self.tracks.get(tid)
        if tr is not None and t_us <= tr.t_us:
            return self._reject("out_of_order")
        vel_known = math.isfinite(vn) and math.isfinite(ve)
        if vel_known and math.hypot(vn, ve) > cfg.max_speed_mps:
            self.flagged["implausible_speed"] += 1
            self.events.append((t_us, tid, "implausible_speed"))
            vel_known = False
        elif not vel_known:
            self.flagged["no_velocity"] += 1
        if tr is None:
            if len(self.tracks) >= cfg.max_tracks and not self._make_room(rep, vel_known):
                return self._reject("track_cap")
            self.tracks[tid] = self._new_track(rep, vel_known)
            self._stack_cache = self._cap_cache = None
        elif self._jumped(tr, rep, t_us):
            held = tr.held
            if held is not None and self._consistent(held.x, held.y, held.t_us, x, y, t_us):
                self.flagged["jump_confirmed"] += 1
                self.events.append((t_us, tid, "jump_confirmed"))
                new = self._new_track(rep, vel_known)
                new.jumps = tr.jumps + 1
                self.tracks[tid] = new
            else:
                tr.held = rep
                self.events.append((t_us, tid, "implausible_jump"))
                return self._reject("implausible")
            self._stack_cache = self._cap_cache = None
        else:
            self._update(tr, rep, t_us, x, y, vn, ve, vel_known)
            self._restack(tr)
        self._see(t_us)
        self.accepted += 1
        return True

    def _consistent(self, x0: float, y0: float, t0_us: int, x: float, y: float, t_us: int) -> bool:
        dt = abs(t_us - t0_us) / US
        return math.hypot(x - x0, y - y0) <= self.cfg.max_speed_mps * dt + self.cfg.jump_margin_m

    def _jumped(self, tr: Track, rep: TargetReport, t_us: int) -> bool:
        lx, ly = tr.last_xy
        return not self._consistent(lx, ly, tr.t_us, float(rep.x), float(rep.y), t_us)

    def _new_track(self, rep: TargetReport, vel_known: bool) -> Track:
        radius = float(rep.radius) if math.isfinite(rep.radius) and rep.radius > 0.0 else self.cfg.default_radius_m
        x, y = float(rep.x), float(rep.y)
        vn, ve = (float(rep.vn), float(rep.ve)) if vel_known else (0.0, 0.0)
        pc = self._rv if vel_known else self.cfg.unknown_speed_sigma_mps**2
        return Track(target_id=int(rep.target_id), n=x, e=y, vn=vn, ve=ve, pa=self._rp, pb=0.0, pc=pc,
                     t_us=int(rep.t_us), radius=radius, nav_status=int(rep.nav_status),
                     heading=float(rep.heading), last_xy=(x, y), source=rep.source)

    def _update(self, tr: Track, rep: TargetReport, t_us: int, x: float, y: float, vn: float, ve: float,
                vel_known: bool) -> None:
        # predict: x' = F x, P' = F P Fᵀ + Q(dt) on one axis block (F = [[1, dt], [0, 1]])
        dt = (t_us - tr.t_us) / US
        q = self._var
        dt2 = dt * dt
        pa = tr.pa + 2.0 * dt * tr.pb + dt2 * tr.pc + 0.25 * dt2 * dt2 * q
        pb = tr.pb + dt * tr.pc + 0.5 * dt2 * dt * q
        pc = tr.pc + dt2 * q
        n, e = tr.n + dt * tr.vn, tr.e + dt * tr.ve
        rp = self._rp
        if vel_known:  # H = I: S = P + R, K = P S⁻¹, P⁺ = R S⁻¹ P (= (I − K) P)
            rv = self._rv
            sa, sc = pa + rp, pc + rv
            det = sa * sc - pb * pb
            k11, k12 = (pa * sc - pb * pb) / det, pb * rp / det
            k21, k22 = pb * rv / det, (pc * sa - pb * pb) / det
            yn, ye, yvn, yve = x - n, y - e, vn - tr.vn, ve - tr.ve
            tr.n, tr.e = n + k11 * yn + k12 * yvn, e + k11 * ye + k12 * yve
            tr.vn, tr.ve = tr.vn + k21 * yn + k22 * yvn, tr.ve + k21 * ye + k22 * yve
            tr.pa, tr.pb, tr.pc = rp * sc * pa / det - rp * pb * pb / det, rp * pb * rv / det, \
                rv * (sa * pc - pb * pb) / det
        else:  # H = [1 0]: S = pa + rp, K = [pa, pb] / S
            s = pa + rp
            k1, k2 = pa / s, pb / s
            yn, ye = x - n, y - e
            tr.n, tr.e = n + k1 * yn, e + k1 * ye
            tr.vn, tr.ve = tr.vn + k2 * yn, tr.ve + k2 * ye
            tr.pa, tr.pb, tr.pc = pa - k1 * pa, pb - k1 * pb, pc - k2 * pb
        tr.t_us = t_us
        tr.last_xy = (x, y)
        tr.held = None
        tr.n_reports += 1
        if math.isfinite(rep.radius) and rep.radius > 0.0:
            tr.radius = float(rep.radius)
        tr.nav_status = int(rep.nav_status)
        tr.heading = float(rep.heading)
        tr.source = rep.source

    def _make_room(self, rep: TargetReport, vel_known: bool) -> bool:
        """Track cap: evict the least dangerous track if the new target is more dangerous; False = no room."""
        t_us = int(rep.t_us)
        worst_id, d_worst, r_worst = self._least_dangerous(t_us)
        rn, re_, rvn, rve = self._ref
        pn, pe = float(rep.x) - rn, float(rep.y) - re_
        vn = (float(rep.vn) if vel_known else 0.0) - rvn
        ve = (float(rep.ve) if vel_known else 0.0) - rve
        vv = vn * vn + ve * ve  # the CPA distance of _cpa_distance, for one target in scalars
        t_cpa = min(max(-(pn * vn + pe * ve) / max(vv, 1e-12), 0.0), self.cfg.cap_horizon_s)
        d_new = math.hypot(pn + vn * t_cpa, pe + ve * t_cpa)
        if (d_new, math.hypot(pn, pe)) >= (d_worst, r_worst):
            return False
        del self.tracks[worst_id]
        self._stack_cache = self._cap_cache = None
        self.rejected["track_cap"] += 1
        self.events.append((t_us, worst_id, "track_cap_evicted"))
        return True

    def _least_dangerous(self, t_us: int) -> tuple[int, float, float]:
        """(id, CPA distance, range) of the least dangerous track at ``t_us``; computed over all tracks when
        tracks came or went or a second of report time has passed, else the last answer."""
        c = self._cap_cache
        if c is None or abs(t_us - c[0]) > US:
            ids, S, t_tr = self._stack()
            dt = (t_us - t_tr) / US
            rn, re_, rvn, rve = self._ref
            pn, pe = S[:, 0] + dt * S[:, 2] - rn, S[:, 1] + dt * S[:, 3] - re_
            d = _cpa_distance(pn, pe, S[:, 2] - rvn, S[:, 3] - rve, self.cfg.cap_horizon_s)
            rng = np.hypot(pn, pe)
            k = int(np.lexsort((rng, d))[-1])
            c = self._cap_cache = (t_us, int(ids[k]), float(d[k]), float(rng[k]))
        return c[1], c[2], c[3]

    # ------------------------------------------------------------------ prediction

    def _stack(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids (N,) sorted, S (N, 8) = n, e, vn, ve, pa, pb, pc, radius, t_us (N,)), kept up to date row by row
        (``_restack``) and rebuilt when tracks come or go."""
        if self._stack_cache is None:
            ids = sorted(self.tracks)
            trs = [self.tracks[i] for i in ids]
            S = np.array([(t.n, t.e, t.vn, t.ve, t.pa, t.pb, t.pc, t.radius) for t in trs], dtype=float)
            self._rows = {i: k for k, i in enumerate(ids)}
            self._stack_cache = (np.array(ids, dtype=np.int64), S.reshape(len(ids), 8),
                                 np.array([t.t_us for t in trs], dtype=np.int64),
                                 np.array([t.nav_status for t in trs], dtype=np.int64))
        return self._stack_cache[:3]

    def _restack(self, t: Track) -> None:
        if self._stack_cache is not None:
            _ids, S, T, nav = self._stack_cache
            k = self._rows[t.target_id]
            S[k] = (t.n, t.e, t.vn, t.ve, t.pa, t.pb, t.pc, t.radius)
            T[k], nav[k] = t.t_us, t.nav_status

    def predict(self, t_us: int) -> TargetSet:
        """All tracks predicted to ``t_us`` (copies; stored filters unchanged), radius inflated by inflate_sigmas·σ_max(P_pos).

        Vectorised over tracks: x' = F(dt) x and the position block of F P Fᵀ + Q(dt). A track whose last report
        is newer than ``t_us`` is extrapolated backwards (dt < 0, Q at |dt|). Rows are in id order.
        """
        self._see(t_us)
        if not self.tracks:
            return TargetSet.empty()
        ids, S, t_tr = self._stack()
        dt = (int(t_us) - t_tr) / US
        a = np.abs(dt)
        pos = np.empty((len(ids), 2))
        pos[:, 0] = S[:, 0] + dt * S[:, 2]
        pos[:, 1] = S[:, 1] + dt * S[:, 3]
        # the position variance of F P Fᵀ + Q in the order of the einsum of ``_predict_reference``; the two axes
        # have the same variance and no covariance, so that is also the largest eigenvalue
        pa = ((S[:, 4] + S[:, 5] * dt) + dt * S[:, 5]) + (dt * S[:, 6]) * dt + a**4 / 4 * self._var
        radius = S[:, 7] + self.cfg.inflate_sigmas * np.sqrt(pa)
        return TargetSet(ids=ids.copy(), p=pos, v=S[:, 2:4].copy(), radius=radius, nav_status=self._stack_cache[3].copy())

    def _predict_reference(self, t_us: int) -> TargetSet:
        """``predict`` as first written (stacked F, Q and einsum on full 4x4 P); kept for the equivalence tests."""
        if not self.tracks:
            return TargetSet.empty()
        ids = sorted(self.tracks)
        trs = [self.tracks[i] for i in ids]
        x = np.stack([tr.x for tr in trs])  # (N, 4)
        P = np.stack([tr.P for tr in trs])  # (N, 4, 4)
        dt = (int(t_us) - np.array([tr.t_us for tr in trs], dtype=np.int64)) / US  # (N,)
        F = np.broadcast_to(np.eye(4), (len(trs), 4, 4)).copy()
        F[:, 0, 2] = F[:, 1, 3] = dt
        a = np.abs(dt)
        q = np.zeros((len(trs), 4, 4))
        for i, j, val in ((0, 0, a**4 / 4), (0, 2, a**3 / 2), (2, 2, a**2)):
            for axis in (0, 1):
                q[:, i + axis, j + axis] = val * self._var
                q[:, j + axis, i + axis] = val * self._var
        xp = np.einsum("nij,nj->ni", F, x)
        Pp = np.einsum("nij,njk,nlk->nil", F, P, F) + q
        pa, pb, pc = Pp[:, 0, 0], Pp[:, 0, 1], Pp[:, 1, 1]
        lam_max = 0.5 * (pa + pc) + np.sqrt(0.25 * (pa - pc) ** 2 + pb**2)
        radius = np.array([tr.radius for tr in trs]) + self.cfg.inflate_sigmas * np.sqrt(lam_max)
        return TargetSet.of(ids, xp[:, :2], xp[:, 2:], radius, [tr.nav_status for tr in trs])

    # ------------------------------------------------------------------ ageing

    def age_s(self, t_us: int) -> dict[int, float]:
        """Seconds since each track's last report."""
        return {i: (int(t_us) - tr.t_us) / US for i, tr in self.tracks.items()}

    def drop_stale(self, t_us: int) -> list[int]:
        """Drop tracks with no report for more than max_age_s; returns their ids (sorted)."""
        self._see(t_us)
        limit = int(t_us) - self.cfg.max_age_s * US
        gone = sorted(i for i, tr in self.tracks.items() if tr.t_us < limit)
        for i in gone:
            del self.tracks[i]
        if gone:
            self._stack_cache = self._cap_cache = None
        return gone

    def coasting(self, t_us: int) -> list[int]:
        """Ids (sorted) of tracks with no report for more than coast_s: predicted only, not confirmed."""
        limit = int(t_us) - self.cfg.coast_s * US
        return sorted(i for i, tr in self.tracks.items() if tr.t_us < limit)

    def pop_events(self) -> list[tuple[int, int, str]]:
        """The (t_us, id, what) events since the last call (implausible_speed / implausible_jump /
        jump_confirmed / track_cap_evicted), for the caller to log."""
        out = list(self.events)
        self.events.clear()
        return out
