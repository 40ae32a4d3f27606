"""Target tracks from position/velocity reports: one constant-velocity Kalman filter (filterpy) per target.

State x = [n, e, vn, ve] (m, m/s); a report measures all four (H = I, R = diag(σ_p², σ_p², σ_v², σ_v²)).
Process noise is white acceleration of std ``accel_sigma_mps2`` (filterpy ``Q_discrete_white_noise``).
Reports come at irregular intervals (AIS: 2 s to minutes): the stored filter is predicted to each
report's time, then updated. ``predict(t_us)`` works on copies of the states (stacked numpy arrays, one
array op for all tracks), so it is idempotent and never advances the stored filters.

Rejections are counted in ``Tracker.rejected`` by reason: 'own' (own id), 'nan' (non-finite position or
velocity), 'speed' (> max_speed), 'range' (from the origin > max_range), 'stale' (older than max_age
before the newest time the tracker has seen), 'out_of_order' (not newer than the track's last update;
an exact repeat of the time counts here too).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from companion.config import TrackerConfig
from companion.core.types import US, TargetReport, TargetSet


def _F(dt: float) -> np.ndarray:
    """Constant-velocity transition for [n, e, vn, ve] over dt seconds."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def _Q(dt: float, var: float) -> np.ndarray:
    """White-acceleration process noise for [n, e, vn, ve] (filterpy, ordered by derivative)."""
    return Q_discrete_white_noise(dim=2, dt=dt, var=var, block_size=2, order_by_dim=False)


@dataclass
class Track:
    """One target's filter and the latest non-kinematic facts about it."""

    target_id: int
    kf: KalmanFilter
    t_us: int  # time of the last accepted report (the filter's time)
    radius: float  # configuration radius r_o, m (before uncertainty inflation)
    nav_status: int
    heading: float  # rad, NaN when unknown
    n_reports: int = 1
    source: str = "ais"


class Tracker:
    """Tracks keyed by target id (MMSI); pure: time comes in as ``t_us`` with every call."""

    def __init__(self, cfg: TrackerConfig, own_id: int | None = None):
        self.cfg = cfg
        self.own_id = own_id
        self.tracks: dict[int, Track] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self._t_latest_us: int | None = None
        self._R = np.diag([cfg.pos_sigma_m**2] * 2 + [cfg.vel_sigma_mps**2] * 2)
        self._var = cfg.accel_sigma_mps2**2

    def __len__(self) -> int:
        return len(self.tracks)

    def _see(self, t_us: int) -> None:
        if self._t_latest_us is None or t_us > self._t_latest_us:
            self._t_latest_us = int(t_us)

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        return False

    def report(self, rep: TargetReport) -> bool:
        """Predict the target's filter to ``rep.t_us`` and update it with the report (new track on first report); False = rejected."""
        cfg = self.cfg
        if self.own_id is not None and rep.target_id == self.own_id:
            return self._reject("own")
        z = np.array([rep.x, rep.y, rep.vn, rep.ve], dtype=float)
        if not np.all(np.isfinite(z)):
            return self._reject("nan")
        if math.hypot(rep.vn, rep.ve) > cfg.max_speed_mps:
            return self._reject("speed")
        if math.hypot(rep.x, rep.y) > cfg.max_range_m:
            return self._reject("range")
        t_us = int(rep.t_us)
        if self._t_latest_us is not None and self._t_latest_us - t_us > cfg.max_age_s * US:
            return self._reject("stale")
        tr = self.tracks.get(rep.target_id)
        if tr is not None and t_us <= tr.t_us:
            return self._reject("out_of_order")
        radius = float(rep.radius) if math.isfinite(rep.radius) and rep.radius > 0.0 else None
        if tr is None:
            kf = KalmanFilter(dim_x=4, dim_z=4)
            kf.x = z.copy()
            kf.P = self._R.copy()
            kf.H = np.eye(4)
            kf.R = self._R.copy()
            tr = Track(
                target_id=int(rep.target_id),
                kf=kf,
                t_us=t_us,
                radius=cfg.default_radius_m if radius is None else radius,
                nav_status=int(rep.nav_status),
                heading=float(rep.heading),
                source=rep.source,
            )
            self.tracks[tr.target_id] = tr
        else:
            dt = (t_us - tr.t_us) / US
            tr.kf.predict(F=_F(dt), Q=_Q(dt, self._var))
            tr.kf.update(z)
            tr.t_us = t_us
            tr.n_reports += 1
            if radius is not None:
                tr.radius = radius
            tr.nav_status = int(rep.nav_status)
            tr.heading = float(rep.heading)
            tr.source = rep.source
        self._see(t_us)
        self.accepted += 1
        return True

    def predict(self, t_us: int) -> TargetSet:
        """All tracks predicted to ``t_us`` (copies; stored filters unchanged), radius inflated by inflate_sigmas·σ_max(P_pos).

        Vectorised over tracks: x' = F(dt) x, P' = F P Fᵀ + Q(dt) with stacked arrays. A track whose last
        report is newer than ``t_us`` is extrapolated backwards (dt < 0, Q at |dt|). Rows are in id order.
        """
        self._see(t_us)
        if not self.tracks:
            return TargetSet.empty()
        ids = sorted(self.tracks)
        trs = [self.tracks[i] for i in ids]
        x = np.array([tr.kf.x.reshape(4) for tr in trs])  # (N, 4)
        P = np.array([tr.kf.P for tr in trs])  # (N, 4, 4)
        dt = (int(t_us) - np.array([tr.t_us for tr in trs], dtype=np.int64)) / US  # (N,)
        a = np.abs(dt)
        # x' = F x and the position block of F P Fᵀ + Q written out for F = I + dt·[[0, I], [0, 0]]: the same
        # products, summed in the order the einsum of ``_predict_reference`` sums them (bit-identical)
        pos = np.empty((len(trs), 2))
        pos[:, 0] = x[:, 0] + dt * x[:, 2]
        pos[:, 1] = x[:, 1] + dt * x[:, 3]
        q_pos = a**4 / 4 * self._var
        pa = ((P[:, 0, 0] + P[:, 0, 2] * dt) + dt * P[:, 2, 0]) + (dt * P[:, 2, 2]) * dt + q_pos
        pb = ((P[:, 0, 1] + P[:, 0, 3] * dt) + dt * P[:, 2, 1]) + (dt * P[:, 2, 3]) * dt
        pc = ((P[:, 1, 1] + P[:, 1, 3] * dt) + dt * P[:, 3, 1]) + (dt * P[:, 3, 3]) * dt + q_pos
        lam_max = 0.5 * (pa + pc) + np.sqrt(0.25 * (pa - pc) ** 2 + pb**2)
        radius = np.array([tr.radius for tr in trs]) + self.cfg.inflate_sigmas * np.sqrt(lam_max)
        return TargetSet.of(ids, pos, x[:, 2:], radius, [tr.nav_status for tr in trs])

    def _predict_reference(self, t_us: int) -> TargetSet:
        """``predict`` as first written (stacked F, Q and einsum); kept for the equivalence tests."""
        if not self.tracks:
            return TargetSet.empty()
        ids = sorted(self.tracks)
        trs = [self.tracks[i] for i in ids]
        x = np.stack([tr.kf.x.reshape(4) for tr in trs])  # (N, 4)
        P = np.stack([tr.kf.P for tr in trs])  # (N, 4, 4)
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

    def age_s(self, t_us: int) -> dict[int, float]:
        """Seconds since each track's last report."""
        return {i: (int(t_us) - tr.t_us) / US for i, tr in self.tracks.items()}

    def drop_stale(self, t_us: int) -> list[int]:
        """Drop tracks with no report for more than max_age_s; returns their ids (sorted)."""
        self._see(t_us)
        gone = sorted(i for i, age in self.age_s(t_us).items() if age > self.cfg.max_age_s)
        for i in gone:
            del self.tracks[i]
        return gone

    def coasting(self, t_us: int) -> list[int]:
        """Ids (sorted) of tracks with no report for more than coast_s: predicted only, not confirmed."""
        return sorted(i for i, age in self.age_s(t_us).items() if age > self.cfg.coast_s)
