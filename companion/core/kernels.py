"""Compiled (numba) kernels of the avoidance tick: the same arithmetic as the numpy code, fused per target.

The numpy functions in risk.py, tvo.py and selection.py stay the readable, equation-by-equation API; these
kernels are their transcriptions into loops, operation for operation (same order, same rounding, no
fastmath), so the answers agree with the numpy composition to the last bit or so (tests/test_kernels.py,
tests/test_avoid_equivalence.py). Loops here are compiled: no Python loop per target runs in the hot path.

``@njit(cache=True)``: a process loads the compiled machine code from ``__pycache__`` on the first call of
each kernel (the very first process after a source change compiles and writes it). Callers reach this
module through ``jit.kernels()`` (numba is imported on first use); ``jit.warm_up()`` makes those first
calls on tiny inputs, so a daemon can pay that at start instead of on its first real tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import (  # noqa: F401  (parameter slots, shared with the callers)
    P_B,
    P_C,
    P_CAP_FACTOR,
    P_CAP_SEGMENTS,
    P_EDGE_EPS,
    P_INCLUDE,
    P_K1,
    P_K2,
    P_KAPPA,
    P_LAMBDA1,
    P_LAMBDA2,
    P_MARGIN,
    P_REL_EDGE,
    P_RHO1,
    P_SECTOR,
    P_STEPS,
    P_TINY,
    R_D1_EXTRA,
    R_D2_FACTOR,
    R_D2_MIN,
    R_FLOOR,
    R_W_DCPA,
    R_W_TCPA,
)

__all__ = ["risk_kernel", "obstacles_kernel", "select_kernel", "free_mask_kernel", "avoid_kernel"]

TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------------- risk


@njit(cache=True)
def _wrap(a):
    """geometry.wrap_angle for one float: np.mod(a + π, 2π) (numpy's floor-mod), (0, 2π], minus π."""
    x = a + math.pi
    w = np.fmod(x, TWO_PI)
    if w != 0.0:
        if w < 0.0:
            w += TWO_PI
    else:
        w = 0.0
    if w <= 0.0:
        w += TWO_PI
    return w - math.pi


@njit(cache=True)
def risk_kernel(p_rel, v_rel, d1, d2, v_floor, w_dcpa, w_tcpa):
    """Eqs 1-8 (risk.assess) fused per target: rows chi, dcpa, tcpa, mu_dcpa, mu_tcpa, t1, t2, mu_comp, |v_A|B|."""
    n = p_rel.shape[0]
    out = np.empty((9, n))
    for j in range(n):
        px, py = p_rel[j, 0], p_rel[j, 1]
        vx, vy = v_rel[j, 0], v_rel[j, 1]
        rng = math.hypot(px, py)
        v_norm = math.hypot(vx, vy)
        v_fl = max(v_norm, v_floor)
        chi = _wrap(math.atan2(py, px) - math.atan2(vy, vx))  # Eq 1
        abs_chi = abs(chi)
        tcpa = rng * math.cos(abs_chi) / v_fl  # Eq 3
        dcpa = rng if (tcpa <= 0.0 or v_norm < v_floor) else rng * math.sin(abs_chi)  # Eq 2
        a, b = d1[j], d2[j]
        span = b - a if b > a else 1.0  # Eq 4
        p = 0.5 - 0.5 * math.sin(math.pi / span * (dcpa - 0.5 * (a + b)))
        md = 1.0 if dcpa <= a else (p if dcpa < b else 0.0)
        t1 = math.sqrt(max(a * a - dcpa * dcpa, 0.0)) / v_fl if dcpa <= a else 0.0  # Eqs 6-7
        t2 = math.sqrt(max(b * b - dcpa * dcpa, 0.0)) / v_fl if dcpa <= b else 0.0
        span = t2 - t1 if t2 > t1 else 1.0  # Eq 5
        r = (t2 - tcpa) / span
        if tcpa > 0.0 and tcpa <= t1:
            mt = 1.0
        elif tcpa > t1 and tcpa < t2 and tcpa > 0.0:
            mt = r * r
        else:
            mt = 0.0
        out[0, j] = chi
        out[1, j] = dcpa
        out[2, j] = tcpa
        out[3, j] = md
        out[4, j] = mt
        out[5, j] = t1
        out[6, j] = t2
        out[7, j] = min(w_dcpa * md + w_tcpa * mt, 1.0)  # Eq 8
        out[8, j] = v_norm
    return out


# ------------------------------------------------------------------------------------------ obstacles

@njit(cache=True)
def _bottom(z, k):
    """Index of the lowest (min y, then min x) of the first k vertices of z (k, 2): tvo._bottom."""
    ymin = z[0, 1]
    for i in range(1, k):
        if z[i, 1] < ymin:
            ymin = z[i, 1]
    best = -1
    bx = np.inf
    for i in range(k):
        if z[i, 1] <= ymin and (best < 0 or z[i, 0] < bx):
            best = i
            bx = z[i, 0]
    return best


@njit(cache=True)
def obstacles_kernel(p_rel, v_o, radius_sum, mu, chi, v_rel_norm, prm, u_max, expand):
    """Eqs 9-14 (tvo.expanded_obstacles) fused per target: TVO polygon, V_B polygon, their Minkowski sum, half-planes.

    ``prm``: tvo_params(cfg) (κ, k1, Λ1, ρ1, include_reported_speed, Λ2, k2, b, c, arc steps, margin, and the
    polygon constants of tvo.py).
    """
    kappa, k1, lambda1, rho1 = prm[P_KAPPA], prm[P_K1], prm[P_LAMBDA1], prm[P_RHO1]
    include_speed = prm[P_INCLUDE] != 0.0
    lambda2, k2, b, c_mps = prm[P_LAMBDA2], prm[P_K2], prm[P_B], prm[P_C]
    steps, cap_segments = int(prm[P_STEPS]), int(prm[P_CAP_SEGMENTS])
    cap_factor, tiny_range, rel_edge, edge_eps = prm[P_CAP_FACTOR], prm[P_TINY], prm[P_REL_EDGE], prm[P_EDGE_EPS]
    n = p_rel.shape[0]
    kt = cap_segments + 3
    kb = steps + 3 if expand else 1
    k = kt + kb if expand else kt
    tvo = np.empty((n, kt, 2))
    vb = np.empty((n, kb, 2))
    verts = np.empty((n, k, 2))
    normals = np.empty((n, k, 2))
    offsets = np.empty((n, k))
    vb_mag = np.empty((n, 2))
    dphi_out = np.empty(n)
    ang = np.empty(k)
    edges = np.empty((k, 2))
    for j in range(n):
        px, py = p_rel[j, 0], p_rel[j, 1]
        vox, voy = v_o[j, 0], v_o[j, 1]
        rs = radius_sum[j]
        speed = math.hypot(vox, voy)
        # Eqs 12-14: V_B magnitude range and direction expansion
        if expand:
            m = mu[j]
            lo = k1 * speed
            hi = lo + lambda1 * speed * (1.0 - math.exp(-rho1 * m))
            if include_speed:
                lo = min(lo, speed)
                hi = max(hi, speed)
            fast = lambda2 if abs(chi[j]) <= b else 0.0
            dphi = fast if v_rel_norm[j] > c_mps else lambda2 * (1.0 + k2 * m)
            dphi = min(dphi, math.pi)
            phi = math.atan2(voy, vox)
            delta = dphi / steps
            rho = hi / math.cos(0.5 * delta)
            vb[j, 0, 0] = lo * math.cos(phi)
            vb[j, 0, 1] = lo * math.sin(phi)
            for i in range(steps + 1):
                a = phi + delta * float(i)
                vb[j, i + 1, 0] = rho * math.cos(a)
                vb[j, i + 1, 1] = rho * math.sin(a)
            a = phi + dphi
            vb[j, steps + 2, 0] = lo * math.cos(a)
            vb[j, steps + 2, 1] = lo * math.sin(a)
            vb_max = hi / math.cos(0.5 * dphi / steps)
        else:
            lo = speed
            hi = speed
            dphi = 0.0
            vb[j, 0, 0] = vox
            vb[j, 0, 1] = voy
            vb_max = speed
        vb_mag[j, 0] = lo
        vb_mag[j, 1] = hi
        dphi_out[j] = dphi
        cap = cap_factor * (u_max + vb_max) + rs / kappa
        # Eqs 9-11: the truncated cone (chord, legs, far cap) about p̂
        d = math.hypot(px, py)
        if d > tiny_range:
            inv = 1.0 / d
            ux, uy = px * inv, py * inv
            sin_l = min(rs / d, 1.0)
        else:
            ux, uy = 1.0, py * 0.0
            sin_l = 1.0
        cos_l = math.sqrt(max(1.0 - sin_l * sin_l, 0.0))
        lam = math.asin(sin_l)
        chord_r = math.sqrt(max(d * d - rs * rs, 0.0)) / kappa
        step = (2.0 / cap_segments) * lam
        cap_r = max(cap, 2.0 * chord_r) / math.cos(0.5 * step)
        if chord_r < rel_edge * cap_r:
            chord_r = 0.0
        for i in range(kt):
            if i == 0:
                ca, sa, r = cos_l, -sin_l, chord_r
            elif i == kt - 1:
                ca, sa, r = cos_l, sin_l, chord_r
            else:
                a = step * float(i - 1) - lam
                ca, sa, r = math.cos(a), math.sin(a), cap_r
            tvo[j, i, 0] = r * (ca * ux - sa * uy)
            tvo[j, i, 1] = r * (ca * uy + sa * ux)
        # TVO ⊕ V_B: edges of both merged by angle in [0, 2π) from the sum of the lowest vertices
        if expand:
            ia = _bottom(tvo[j], kt)
            ib = _bottom(vb[j], kb)
            sx = tvo[j, ia, 0] + vb[j, ib, 0]
            sy = tvo[j, ia, 1] + vb[j, ib, 1]
            for i in range(kt):
                i2 = i + 1 if i + 1 < kt else 0
                edges[i, 0] = tvo[j, i2, 0] - tvo[j, i, 0]
                edges[i, 1] = tvo[j, i2, 1] - tvo[j, i, 1]
            for i in range(kb):
                i2 = i + 1 if i + 1 < kb else 0
                edges[kt + i, 0] = vb[j, i2, 0] - vb[j, i, 0]
                edges[kt + i, 1] = vb[j, i2, 1] - vb[j, i, 1]
            for i in range(k):
                t = math.atan2(edges[i, 1], edges[i, 0])
                if t < 0.0:
                    t += 2.0 * math.pi
                ang[i] = t
            order = np.argsort(ang, kind="mergesort")
            verts[j, 0, 0] = sx
            verts[j, 0, 1] = sy
            cx = edges[order[0], 0]
            cy = edges[order[0], 1]
            for i in range(1, k):
                verts[j, i, 0] = sx + cx
                verts[j, i, 1] = sy + cy
                cx += edges[order[i], 0]
                cy += edges[order[i], 1]
        else:
            for i in range(kt):
                verts[j, i, 0] = tvo[j, i, 0] + vox
                verts[j, i, 1] = tvo[j, i, 1] + voy
        # half-planes: outward unit normal (e_y, −e_x)/|e| and offset n·z of every edge
        size = 0.0
        for i in range(k):
            size = max(size, abs(verts[j, i, 0]), abs(verts[j, i, 1]))
        tol = max(edge_eps, rel_edge * size)
        for i in range(k):
            i2 = i + 1 if i + 1 < k else 0
            ex = verts[j, i2, 0] - verts[j, i, 0]
            ey = verts[j, i2, 1] - verts[j, i, 1]
            length = math.hypot(ex, ey)
            if length > tol:
                inv = 1.0 / length
                nx, ny = ey * inv, -ex * inv
                normals[j, i, 0] = nx
                normals[j, i, 1] = ny
                offsets[j, i] = nx * verts[j, i, 0] + ny * verts[j, i, 1]
            else:
                normals[j, i, 0] = 0.0
                normals[j, i, 1] = 0.0
                offsets[j, i] = np.inf
    return verts, normals, offsets, tvo, vb, vb_mag, dphi_out


# ------------------------------------------------------------------------------------------ selection

EPS = 1e-7
REACH_TOL = 1e-6
ON_BOUNDARY = 1e-5
MAX_PAIR_EDGES = 256
TTC_NEVER = 1e9
DISC_SLACK = 1e-9


@njit(cache=True)
def _contains(x, y, u, full, half_or_less, dlx, dly, drx, dry):
    """selection._Region.contains for one velocity (REACH_TOL on every boundary)."""
    sq = x * x + y * y
    ok = sq <= (u + REACH_TOL) * (u + REACH_TOL)
    if full or not ok:
        return ok
    in_l = dlx * y - dly * x >= -REACH_TOL
    in_r = x * dry - y * drx >= -REACH_TOL
    ang = (in_l and in_r) if half_or_less else (in_l or in_r)
    return ang or sq <= REACH_TOL * REACH_TOL


@njit(cache=True)
def _is_free(x, y, nrm, off, starts, last):
    """Eq 15 free test of one velocity: outside (n·v − c ≥ 0 for some edge of) every obstacle; early exit.

    ``last[0]`` is the obstacle that rejected the previous candidate: tested first (it usually rejects again).
    """
    nobs = starts.shape[0] - 1
    for q in range(-1, nobs):
        if q == -1:
            o = last[0]
            if o < 0:
                continue
        else:
            o = q
            if o == last[0]:
                continue
        inside = True
        for h in range(starts[o], starts[o + 1]):
            if x * nrm[h, 0] + y * nrm[h, 1] - off[h] >= 0.0:
                inside = False
                break
        if inside:
            last[0] = o
            return False
    return True


@njit(cache=True)
def _first_free(c, m, nrm, off, starts, covered, last):
    """Index of the first free row of the sorted candidates c[:m] (Eq 15 nearest first), or -1."""
    if covered:
        return -1
    for i in range(m):
        if _is_free(c[i, 0], c[i, 1], nrm, off, starts, last):
            return i
    return -1


@njit(cache=True)
def free_mask_kernel(v, nrm, off, starts, covered):
    """Eq 15 free test of many velocities (selection._FreeTest): outside every obstacle's relevant half-planes."""
    m = v.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    if covered:
        return out
    last = np.full(1, -1, dtype=np.int64)
    for i in range(m):
        out[i] = _is_free(v[i, 0], v[i, 1], nrm, off, starts, last)
    return out


@njit(cache=True)
def _sorted_rows(c, m, vdx, vdy, limit, u, full, half, dlx, dly, drx, dry):
    """selection._sorted_by_distance: reachable rows of c[:m] nearer to v_d than limit, nearest first (stable)."""
    d2 = np.empty(m)
    keep = np.empty(m, dtype=np.int64)
    nk = 0
    lim2 = limit * limit
    for i in range(m):
        dx = c[i, 0] - vdx
        dy = c[i, 1] - vdy
        q = dx * dx + dy * dy
        if q < lim2 and _contains(c[i, 0], c[i, 1], u, full, half, dlx, dly, drx, dry):
            keep[nk] = i
            d2[nk] = q
            nk += 1
    order = np.argsort(d2[:nk], kind="mergesort")
    out = np.empty((nk, 2))
    for i in range(nk):
        r = keep[order[i]]
        out[i, 0] = c[r, 0]
        out[i, 1] = c[r, 1]
    return out


@njit(cache=True)
def _ttc_one(vx, vy, px, py, ox, oy, rr):
    """selection.time_to_collision for one velocity and one target: first t ≥ 0 with |p − (v − v_o) t| = R."""
    wx = vx - ox
    wy = vy - oy
    pw = wx * px + wy * py
    ww = wx * wx + wy * wy
    c = (px * px + py * py) - rr * rr
    if c <= 0.0 and pw > 0.0:
        return 0.0
    disc = pw * pw - ww * c
    if disc >= 0.0 and pw > 0.0 and ww > 0.0:
        return max((pw - math.sqrt(disc)) / ww, 0.0)
    return TTC_NEVER


@njit(cache=True)
def _may_hit(p_rel, v_o, radius, speed):
    """selection._may_hit: (N,) some own velocity |v| ≤ speed can reach target j's disc (closing, in its cone)."""
    n = p_rel.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for j in range(n):
        px, py = p_rel[j, 0], p_rel[j, 1]
        rr = radius[j]
        d = math.hypot(px, py)
        qx, qy = -v_o[j, 0], -v_o[j, 1]
        far = d > rr * (1.0 + 1e-9) + 1e-9
        if not far:
            out[j] = True
            continue
        inv = 1.0 / d
        sin_l = rr * inv
        cos_l = math.sqrt(max(1.0 - sin_l * sin_l, 0.0))
        along = (qx * px + qy * py) * inv
        perp = abs(qx * py - qy * px) * inv
        q = math.hypot(qx, qy)
        gap = perp * cos_l - along * sin_l if along * cos_l + perp * sin_l > 0.0 else q
        out[j] = gap <= speed + 1e-6 * (1.0 + q + speed)
    return out


@njit(cache=True)
def _max_viol(x, y, normals, offsets, o):
    """max over all edges k of obstacle o of n_k·v − c_k (≥ 0: v outside it); selection._violation."""
    mx = -np.inf
    for h in range(offsets.shape[1]):
        val = x * normals[o, h, 0] + y * normals[o, h, 1] - offsets[o, h]
        if val > mx:
            mx = val
    return mx


@njit(cache=True)
def _done(vx, vy, vd, normals, offsets, kept, p_rel, v_o, radius, u, ttc, have_ttc):
    """selection.select_velocity's done(): clamp to u_max, the active set, first-contact time."""
    sp = math.hypot(vx, vy)
    if sp > u and u > 0.0:
        f = u / sp
        vx = vx * f
        vy = vy * f
    n_all = p_rel.shape[0]
    active = np.zeros(n_all, dtype=np.bool_)
    for o in kept:
        active[o] = _max_viol(vd[0], vd[1], normals, offsets, o) < 0.0 or _max_viol(
            vx, vy, normals, offsets, o) < ON_BOUNDARY
    if not have_ttc:
        ttc = np.inf
        if n_all:
            ttc = TTC_NEVER
            for j in range(n_all):
                t = _ttc_one(vx, vy, p_rel[j, 0], p_rel[j, 1], v_o[j, 0], v_o[j, 1], radius[j])
                if t < ttc:
                    ttc = t
    if ttc >= TTC_NEVER:
        ttc = np.inf
    v_r = np.empty(2)
    v_r[0] = vx
    v_r[1] = vy
    return v_r, active, ttc


@njit(cache=True)
def _relevant(normals, offsets, u):
    """Prune obstacles out of reach, keep the half-planes whose line comes within the disc (selection._FreeTest).

    Returns kept obstacles, CSR starts over the obstacles with relevant half-planes, each half-plane's
    (obstacle, edge), normal and offset, and ``covered`` (some kept obstacle contains the whole disc).
    """
    n_all, k_v = offsets.shape
    kept = np.empty(n_all, dtype=np.int64)
    nk = 0
    for o in range(n_all):
        mn = np.inf
        for h in range(k_v):
            mn = min(mn, offsets[o, h])
        if mn >= -(u + REACH_TOL):
            kept[nk] = o
            nk += 1
    starts = np.zeros(nk + 1, dtype=np.int64)
    hp = np.empty((nk * k_v, 2), dtype=np.int64)
    nrm = np.empty((nk * k_v, 2))
    off = np.empty(nk * k_v)
    nh = 0
    ns = 0
    covered = False
    lim = u + REACH_TOL + DISC_SLACK
    for q in range(nk):
        o = kept[q]
        h0 = nh
        for h in range(k_v):
            if offsets[o, h] <= lim:
                hp[nh, 0] = o
                hp[nh, 1] = h
                nrm[nh, 0] = normals[o, h, 0]
                nrm[nh, 1] = normals[o, h, 1]
                off[nh] = offsets[o, h]
                nh += 1
        if nh == h0:
            covered = True
        else:
            starts[ns] = h0
            ns += 1
    starts[ns] = nh
    return kept[:nk].copy(), starts[: ns + 1].copy(), hp[:nh].copy(), nrm[:nh].copy(), off[:nh].copy(), covered


@njit(cache=True)
def _segments(vertices, hp, nrm, u):
    """The relevant half-planes' edges a + t e (t ∈ [0, 1]) that come within the disc: a, e, normals, |e|²."""
    nh = hp.shape[0]
    k_v = vertices.shape[1]
    a = np.empty((nh, 2))
    e = np.empty((nh, 2))
    en = np.empty((nh, 2))
    ee = np.empty(nh)
    ne = 0
    r2 = (u + REACH_TOL) * (u + REACH_TOL)
    for h in range(nh):
        o = hp[h, 0]
        kk = hp[h, 1]
        k2 = kk + 1
        if k2 == k_v:
            k2 = 0
        ax = vertices[o, kk, 0]
        ay = vertices[o, kk, 1]
        ex = vertices[o, k2, 0] - ax
        ey = vertices[o, k2, 1] - ay
        q = ex * ex + ey * ey
        t0 = min(max(-(ax * ex + ay * ey) / q, 0.0), 1.0)
        x0 = ax + t0 * ex
        y0 = ay + t0 * ey
        if x0 * x0 + y0 * y0 <= r2:
            a[ne, 0] = ax
            a[ne, 1] = ay
            e[ne, 0] = ex
            e[ne, 1] = ey
            en[ne, 0] = nrm[h, 0]
            en[ne, 1] = nrm[h, 1]
            ee[ne] = q
            ne += 1
    return a[:ne].copy(), e[:ne].copy(), en[:ne].copy(), ee[:ne].copy()


@njit(cache=True)
def _cheap_candidates(vdx, vdy, a, e, en, ee, u, heading, full, dlx, dly, drx, dry):
    """v_d, its feet on the edges, edges ∩ top-speed circle, the reachable set's boundary points, edges ∩ sector
    edges (selection.select_velocity's cheap candidates, in its order; NaN rows where a circle root is missing).

    Returns the candidate rows and each edge's distance to v_d.
    """
    ne = a.shape[0]
    n_sec = 0 if full else 2
    cheap = np.empty((1 + 3 * ne + 6 + n_sec * ne, 2))
    edge_dist = np.empty(ne)
    cheap[0, 0] = vdx
    cheap[0, 1] = vdy
    m = 1
    for i in range(ne):  # v_d's foot on each edge, pushed EPS outside
        ax, ay, ex, ey = a[i, 0], a[i, 1], e[i, 0], e[i, 1]
        t = min(max(((vdx - ax) * ex + (vdy - ay) * ey) / ee[i], 0.0), 1.0)
        fx = ax + t * ex
        fy = ay + t * ey
        edge_dist[i] = math.hypot(fx - vdx, fy - vdy)
        cheap[m, 0] = fx + EPS * en[i, 0]
        cheap[m, 1] = fy + EPS * en[i, 1]
        m += 1
    for root in range(2):  # edges ∩ top-speed circle: all "−" roots, then all "+" roots
        sign = -1.0 if root == 0 else 1.0
        for i in range(ne):
            ax, ay, ex, ey = a[i, 0], a[i, 1], e[i, 0], e[i, 1]
            qa = ex * ex + ey * ey
            qb = 2.0 * (ax * ex + ay * ey)
            qc = (ax * ax + ay * ay) - u * u
            disc = qb * qb - 4.0 * qa * qc
            ok = disc >= 0.0
            sq = math.sqrt(disc) if ok else 0.0
            t = (-qb + sign * sq) / (2.0 * qa)
            if not (t >= 0.0 and t <= 1.0 and ok):
                t = np.nan
            cheap[m, 0] = (ax + EPS * en[i, 0]) + t * ex
            cheap[m, 1] = (ay + EPS * en[i, 1]) + t * ey
            m += 1
    cheap[m, 0] = 0.0  # the reachable set's boundary: origin, v_d scaled to u, sector corners, projections
    cheap[m, 1] = 0.0
    m += 1
    nd = math.hypot(vdx, vdy)
    if nd > 1e-12:
        f = u / nd
        cheap[m, 0] = vdx * f
        cheap[m, 1] = vdy * f
    else:
        cheap[m, 0] = u * math.cos(heading)
        cheap[m, 1] = u * math.sin(heading)
    m += 1
    if not full:
        for side in range(2):
            dx = dlx if side == 0 else drx
            dy = dly if side == 0 else dry
            cheap[m, 0] = u * dx
            cheap[m, 1] = u * dy
            m += 1
            p = min(max(vdx * dx + vdy * dy, 0.0), u)
            cheap[m, 0] = dx * p
            cheap[m, 1] = dy * p
            m += 1
        for i in range(ne):  # edges ∩ sector edges (segments origin -> u·d)
            ax, ay, ex, ey = a[i, 0], a[i, 1], e[i, 0], e[i, 1]
            pn = math.hypot(en[i, 0], en[i, 1])
            if not pn > 0.0:
                pn = 1.0
            for side in range(2):
                sx = u * (dlx if side == 0 else drx)
                sy = u * (dly if side == 0 else dry)
                den = ex * sy - ey * sx
                if not abs(den) > 1e-15:
                    continue
                inv = 1.0 / den
                ddx = 0.0 - ax
                ddy = 0.0 - ay
                t = (ddx * sy - ddy * sx) * inv
                s2 = (ddx * ey - ddy * ex) * inv
                if t >= 0.0 and t <= 1.0 and s2 >= 0.0 and s2 <= 1.0:
                    cheap[m, 0] = ax + t * ex + EPS * (en[i, 0] / pn)
                    cheap[m, 1] = ay + t * ey + EPS * (en[i, 1] / pn)
                    m += 1
    return cheap[:m].copy(), edge_dist


@njit(cache=True)
def _edge_pairs(a, e, en, near):
    """Intersections of the segments ``near`` pairwise (i < j in that order), pushed outside both (selection._edge_pairs)."""
    nn = near.shape[0]
    pts = np.empty((nn * (nn - 1) // 2, 2))
    npts = 0
    for ii in range(nn):
        i = near[ii]
        ax, ay, ex, ey = a[i, 0], a[i, 1], e[i, 0], e[i, 1]
        for jj in range(ii + 1, nn):
            j = near[jj]
            den = ex * e[j, 1] - ey * e[j, 0]
            if not abs(den) > 1e-15:
                continue
            inv = 1.0 / den
            dx = a[j, 0] - ax
            dy = a[j, 1] - ay
            t = (dx * e[j, 1] - dy * e[j, 0]) * inv
            if not (t >= 0.0 and t <= 1.0):
                continue
            s2 = (dx * ey - dy * ex) * inv
            if not (s2 >= 0.0 and s2 <= 1.0):
                continue
            qx = en[i, 0] + en[j, 0]
            qy = en[i, 1] + en[j, 1]
            pn = math.hypot(qx, qy)
            if not pn > 0.0:
                pn = 1.0
            pts[npts, 0] = ax + t * ex + EPS * (qx / pn)
            pts[npts, 1] = ay + t * ey + EPS * (qy / pn)
            npts += 1
    return pts[:npts].copy()


@njit(cache=True)
def _ring_points(vdx, vdy, u, heading, ring_y, ring_speeds):
    """selection._ring: speed-major rings at ring_speeds·u and at |v_d| (capped), courses heading + ring_y."""
    na = ring_y.shape[0]
    nsp = ring_speeds.shape[0] + 1
    ring = np.empty((nsp * na, 2))
    for i in range(nsp):
        if i < nsp - 1:
            r = u * ring_speeds[i]
        else:
            r = u * (min(math.hypot(vdx, vdy), 1.0 * u) / max(u, 1e-12))
        for q in range(na):
            ang = heading + ring_y[q]
            ring[i * na + q, 0] = r * math.cos(ang)
            ring[i * na + q, 1] = r * math.sin(ang)
    return ring


@njit(cache=True)
def _boxed_pick(pool, vdx, vdy, p_rel, v_o, radius, u):
    """Boxed in: the pool row with the largest time to first contact (rounded to 1e-6 s), ties nearest v_d."""
    hits = np.flatnonzero(_may_hit(p_rel, v_o, radius, u + REACH_TOL))
    pick = 0
    best_score = 0.0
    best_dist = 0.0
    best_ttc = 0.0
    for i in range(pool.shape[0]):
        x = pool[i, 0]
        y = pool[i, 1]
        ttc = TTC_NEVER
        for j in hits:
            t = _ttc_one(x, y, p_rel[j, 0], p_rel[j, 1], v_o[j, 0], v_o[j, 1], radius[j])
            if t < ttc:
                ttc = t
        score = np.rint(ttc * 1e6) / 1e6  # np.round(ttc, 6)
        dist = math.hypot(x - vdx, y - vdy)
        if i == 0 or score > best_score or (score == best_score and dist < best_dist):
            pick = i
            best_score = score
            best_dist = dist
            best_ttc = ttc
    return pick, best_ttc


@njit(cache=True)
def select_kernel(vd, vertices, normals, offsets, p_rel, v_o, radius, u, heading, s, ring_y, ring_speeds):
    """Eq 15 (selection.select_velocity without a candidate filter): nearest free reachable velocity to v_d.

    ``ring_y``: the fallback ring's course offsets from the heading, ``ring_speeds``: its speeds / u_max (the
    ring at |v_d| is added here). Returns (v_r, active, boxed_in, candidates, ttc), the Selection fields.
    """
    vdx = vd[0]
    vdy = vd[1]
    full = s >= math.pi
    half = s <= 0.5 * math.pi
    dlx = math.cos(heading - s)
    dly = math.sin(heading - s)
    drx = math.cos(heading + s)
    dry = math.sin(heading + s)
    kept, starts, hp, nrm, off, covered = _relevant(normals, offsets, u)
    last = np.full(1, -1, dtype=np.int64)
    if _contains(vdx, vdy, u, full, half, dlx, dly, drx, dry) and (
            not covered and _is_free(vdx, vdy, nrm, off, starts, last)):
        v_r, active, ttc = _done(vdx, vdy, vd, normals, offsets, kept, p_rel, v_o, radius, u, 0.0, False)
        return v_r, active, False, 1, ttc

    a, e, en, ee = _segments(vertices, hp, nrm, u)
    cheap, edge_dist = _cheap_candidates(vdx, vdy, a, e, en, ee, u, heading, full, dlx, dly, drx, dry)
    n_cand = cheap.shape[0]
    srt = _sorted_rows(cheap, n_cand, vdx, vdy, np.inf, u, full, half, dlx, dly, drx, dry)
    k = _first_free(srt, srt.shape[0], nrm, off, starts, covered, last)
    best = srt[k].copy() if k >= 0 else np.zeros(0)
    d_best = math.hypot(best[0] - vdx, best[1] - vdy) if k >= 0 else np.inf

    # pairwise edge intersections among the edges nearer than the best so far (both twins counted)
    near = np.flatnonzero(edge_dist < d_best)
    if near.shape[0] > MAX_PAIR_EDGES:
        near = near[np.argsort(edge_dist[near], kind="mergesort")[:MAX_PAIR_EDGES]]
    if near.shape[0] >= 2:
        pts = _edge_pairs(a, e, en, near)
        n_cand += 2 * pts.shape[0]
        ps = _sorted_rows(pts, pts.shape[0], vdx, vdy, d_best, u, full, half, dlx, dly, drx, dry)
        kp = _first_free(ps, ps.shape[0], nrm, off, starts, covered, last)
        if kp >= 0:
            best = ps[kp].copy()
    if best.shape[0]:
        v_r, active, ttc = _done(best[0], best[1], vd, normals, offsets, kept, p_rel, v_o, radius, u, 0.0, False)
        return v_r, active, False, n_cand, ttc

    # no exact candidate is free: the sampled ring, then max time to first contact (boxed in)
    ring = _ring_points(vdx, vdy, u, heading, ring_y, ring_speeds)
    n_cand += ring.shape[0]
    rs = _sorted_rows(ring, ring.shape[0], vdx, vdy, np.inf, u, full, half, dlx, dly, drx, dry)
    kr = _first_free(rs, rs.shape[0], nrm, off, starts, covered, last)
    if kr >= 0:
        v_r, active, ttc = _done(rs[kr, 0], rs[kr, 1], vd, normals, offsets, kept, p_rel, v_o, radius, u, 0.0,
                                 False)
        return v_r, active, False, n_cand, ttc
    nc = min(srt.shape[0], MAX_PAIR_EDGES)
    pool = np.zeros((max(rs.shape[0] + nc, 1), 2))
    for i in range(rs.shape[0]):
        pool[i, 0] = rs[i, 0]
        pool[i, 1] = rs[i, 1]
    for i in range(nc):
        pool[rs.shape[0] + i, 0] = srt[i, 0]
        pool[rs.shape[0] + i, 1] = srt[i, 1]
    pick, ttc = _boxed_pick(pool, vdx, vdy, p_rel, v_o, radius, u)
    v_r, active, ttc = _done(pool[pick, 0], pool[pick, 1], vd, normals, offsets, kept, p_rel, v_o, radius, u, ttc,
                             True)
    return v_r, active, True, n_cand, ttc


# ------------------------------------------------------------------------------------ the whole tick


@njit(cache=True)
def avoid_kernel(own_p, own_v, v_d, psi, r_own, u_max, tp, tv, tr, rprm, tprm, expand, ring_y, ring_speeds):
    """tvo.avoid without a candidate filter: risk (Eqs 1-8) -> obstacles (Eqs 9-14) -> selection (Eq 15), one call.

    Returns (finite, p_rel, radius_sum, risk rows, the obstacles_kernel arrays, the select_kernel fields);
    ``finite`` is False (and nothing else computed) when an input is NaN or infinite.
    """
    n = tp.shape[0]
    finite = math.isfinite(psi + r_own + u_max)
    for i in range(2):
        finite = finite and math.isfinite(own_p[i]) and math.isfinite(own_v[i]) and math.isfinite(v_d[i])
    for j in range(n):
        finite = finite and math.isfinite(tp[j, 0] + tp[j, 1] + tv[j, 0] + tv[j, 1] + tr[j])
    if not finite:
        n = 0
        tv = np.zeros((0, 2))
    p_rel = np.empty((n, 2))
    v_rel = np.empty((n, 2))
    d1 = np.empty(n)
    d2 = np.empty(n)
    radius_sum = np.empty(n)
    for j in range(n):
        p_rel[j, 0] = tp[j, 0] - own_p[0]
        p_rel[j, 1] = tp[j, 1] - own_p[1]
        v_rel[j, 0] = own_v[0] - tv[j, 0]
        v_rel[j, 1] = own_v[1] - tv[j, 1]
        d1[j] = tr[j] + (r_own + rprm[R_D1_EXTRA])  # Table 1 (risk.d1_d2)
        d2[j] = max(rprm[R_D2_FACTOR] * d1[j], rprm[R_D2_MIN])
        radius_sum[j] = r_own + tr[j] + tprm[P_MARGIN]
    risk = risk_kernel(p_rel, v_rel, d1, d2, rprm[R_FLOOR], rprm[R_W_DCPA], rprm[R_W_TCPA])
    verts, normals, offsets, tvo, vb, vb_mag, dphi = obstacles_kernel(
        p_rel, tv, radius_sum, risk[7], risk[0], risk[8], tprm, u_max, expand)
    v_r, active, boxed, n_cand, ttc = select_kernel(v_d, verts, normals, offsets, p_rel, tv, radius_sum, u_max,
                                                    psi, tprm[P_SECTOR], ring_y, ring_speeds)
    return (finite, p_rel, radius_sum, risk, verts, normals, offsets, tvo, vb, vb_mag, dphi, v_r, active, boxed,
            n_cand, ttc)
