"""Exact feasible sets of the translation along straight lines, at a fixed orientation.

At a fixed orientation R, leg *i*'s vector is ``l_i = T + c_i`` with
``c_i = (0, 0, home_z) + R·p_i − b_i``, so in translation space (T, mm, relative to home):

* the stroke limits make a spherical shell ``Lmin_i ≤ |T + c_i| ≤ Lmax_i`` around ``−c_i``;
* each inclination limit makes a cone with apex ``−c_i``: ``angle(l_i, a) ≤ θ`` for the base
  mount axis (and the platform one: global +z by default, or ``R·a_p`` for moving axes).

Along a line ``T(t) = P + t·e`` every one of these sets is one or two intervals of t, found in
closed form (roots of quadratics). Intersecting the 6 × 3 sets gives the feasible set of the line
exactly. The same kernel also gives rigorous *inner* and *outer* sets for a tube of radius
``pad`` around the line (for all / for some point within ``pad`` of the line), which bound the
volume of a map.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hexview.geometry import Geometry
from hexview.kinematics import rotation_from_angles

__all__ = ["EXACT", "INNER", "OUTER", "MAX_PIECES", "LegSets", "leg_sets", "line_sets",
           "margins_at", "sample_columns"]

EXACT, INNER, OUTER = 0, 1, 2
#: Most disjoint intervals a line's feasible set may have (far above what a hexapod produces).
MAX_PIECES = 8


class LegSets:
    """The per-leg analytic shapes of one geometry at one orientation (T-space, mm).

    Attributes
    ----------
    centres : (6, 3) array, mm
        ``c_i``; the shell centre and cone apex of leg i is ``−c_i``.
    lmin, lmax : (6,) arrays, mm
    cone_axes : (6, 2, 3) array
        Unit axes of the base and platform inclination cones of each leg.
    n_cones : int
        1 when both cones coincide (the paper's default: both global +z), else 2.
    theta_deg : float
    """

    def __init__(self, geom: Geometry, orientation: tuple[float, float, float]) -> None:
        rot = rotation_from_angles(np.asarray(orientation, dtype=float).reshape(3))
        rot = np.asarray(rot).reshape(3, 3)
        self.centres = np.array([0.0, 0.0, geom.home_z]) + geom.platform_joints @ rot.T \
            - geom.base_joints
        plat_axes = (
            np.tile([0.0, 0.0, 1.0], (6, 1)) if geom.platform_axes is None
            else geom.platform_axes @ rot.T
        )
        axes = np.stack([geom.base_axes, plat_axes], axis=1)
        same = np.allclose(axes[:, 0], axes[:, 1], atol=1e-15, rtol=0)
        self.n_cones = 1 if same else 2
        self.cone_axes = np.ascontiguousarray(axes)
        self.lmin = np.ascontiguousarray(geom.length_min, dtype=float)
        self.lmax = np.ascontiguousarray(geom.length_max, dtype=float)
        self.theta_deg = float(geom.max_inclination)


def leg_sets(geom: Geometry, orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> LegSets:
    """The analytic per-leg shapes at ``orientation`` (rx, ry, rz in degrees)."""
    return LegSets(geom, orientation)


@numba.njit(cache=True, nogil=True, inline="always")
def _intersect(cur_lo, cur_hi, n, al_lo, al_hi, m, tmp_lo, tmp_hi):  # pragma: no cover
    """cur ∩ allowed, both sorted disjoint interval lists; result back in cur, returns count."""
    if n == 1 and m == 1:  # the common case: one interval each
        lo = max(cur_lo[0], al_lo[0])
        hi = min(cur_hi[0], al_hi[0])
        if hi > lo:
            cur_lo[0], cur_hi[0] = lo, hi
            return 1
        return 0
    k = 0
    i = 0
    j = 0
    while i < n and j < m:
        lo = max(cur_lo[i], al_lo[j])
        hi = min(cur_hi[i], al_hi[j])
        if hi > lo and k < tmp_lo.shape[0]:
            tmp_lo[k] = lo
            tmp_hi[k] = hi
            k += 1
        if cur_hi[i] < al_hi[j]:
            i += 1
        else:
            j += 1
    for q in range(k):
        cur_lo[q] = tmp_lo[q]
        cur_hi[q] = tmp_hi[q]
    return k


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _line_sets_kernel(origins, e, centres, lmin, lmax, cone_axes, n_cones, theta, pad, mode,
                      out_lo, out_hi, out_n):  # pragma: no cover - compiled
    kmax = out_lo.shape[1]
    cur_lo, cur_hi, tmp_lo, tmp_hi = np.empty(kmax), np.empty(kmax), np.empty(kmax), \
        np.empty(kmax)
    al_lo, al_hi, s_arr, r_arr = np.empty(4), np.empty(4), np.empty(6), np.empty(6)
    deg = np.pi / 180.0
    cot_t = math.cos(theta * deg) / math.sin(theta * deg)
    ex, ey, ez = e[0], e[1], e[2]
    for n in range(origins.shape[0]):
        ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
        t0 = -np.inf
        t1 = np.inf
        # 1. outer spheres: t range, |u| <= A with u = s + t
        for i in range(6):
            qx = ox + centres[i, 0]
            qy = oy + centres[i, 1]
            qz = oz + centres[i, 2]
            s = qx * ex + qy * ey + qz * ez
            rho = math.sqrt(max(0.0, qx * qx + qy * qy + qz * qz - s * s))
            s_arr[i] = s
            r_arr[i] = rho
            if mode == 1:
                rho_e = rho + pad
            elif mode == 2:
                rho_e = max(0.0, rho - pad)
            else:
                rho_e = rho
            if rho_e >= lmax[i]:
                t0 = np.inf
                break
            a = math.sqrt(lmax[i] * lmax[i] - rho_e * rho_e)
            t0 = max(t0, -a - s)
            t1 = min(t1, a - s)
        if not t1 > t0:
            out_n[n] = 0
            continue
        cur_lo[0] = t0
        cur_hi[0] = t1
        k = 1
        for i in range(6):
            if k == 0:
                break
            s, rho = s_arr[i], r_arr[i]
            # 2. inner sphere: |u| >= B
            if mode == 1:
                rho_e = max(0.0, rho - pad)
            elif mode == 2:
                rho_e = rho + pad
            else:
                rho_e = rho
            if rho_e < lmin[i]:
                b = math.sqrt(lmin[i] * lmin[i] - rho_e * rho_e)
                if k == 1 and cur_lo[0] >= -b - s:  # the hole lies below: keep t >= b - s
                    cur_lo[0] = max(cur_lo[0], b - s)
                    k = 1 if cur_hi[0] > cur_lo[0] else 0
                else:
                    al_lo[0], al_hi[0] = t0, -b - s
                    al_lo[1], al_hi[1] = b - s, t1
                    k = _intersect(cur_lo, cur_hi, k, al_lo, al_hi, 2, tmp_lo, tmp_hi)
            # 3. inclination cones
            qx = ox + centres[i, 0]
            qy = oy + centres[i, 1]
            qz = oz + centres[i, 2]
            for c in range(n_cones):
                if k == 0:
                    break
                ax, ay, az = cone_axes[i, c, 0], cone_axes[i, c, 1], cone_axes[i, c, 2]
                ea = ex * ax + ey * ay + ez * az
                m = 0
                if abs(ea) > 1.0 - 1e-12:
                    # axis along the line: sigma*u >= rho*cot(theta), exact for any theta
                    if (mode == 1) == (cot_t > 0.0) and mode != 0:
                        rho_e = rho + pad
                    elif mode != 0:
                        rho_e = max(0.0, rho - pad)
                    else:
                        rho_e = rho
                    kk = rho_e * cot_t
                    if ea > 0:
                        al_lo[0], al_hi[0] = kk - s, t1
                    else:
                        al_lo[0], al_hi[0] = t0, -kk - s
                    m = 1
                else:
                    # general axis: angle tolerance delta bounds the angle change over the tube
                    th = theta
                    if mode != 0:
                        dl = math.asin(min(1.0, pad / lmin[i])) / deg
                        th = theta - dl if mode == 1 else theta + dl
                    if th <= 0.0:
                        k = 0
                        break
                    if th >= 180.0:
                        continue
                    ct = math.cos(th * deg)
                    c2 = ct * ct
                    qa = qx * ax + qy * ay + qz * az
                    qq = qx * qx + qy * qy + qz * qz
                    qa_ = ea * ea - c2
                    qb = 2.0 * (qa * ea - c2 * s)
                    qc = qa * qa - c2 * qq
                    r1, r2 = t1, t1
                    if abs(qa_) < 1e-14:
                        if qb != 0.0:
                            r1 = -qc / qb
                            r2 = r1
                    else:
                        disc = qb * qb - 4.0 * qa_ * qc
                        if disc >= 0.0:
                            sq = math.sqrt(disc)
                            # stable quadratic roots
                            qq_ = -0.5 * (qb + sq if qb >= 0 else qb - sq)
                            ra = qq_ / qa_
                            rb = qc / qq_ if qq_ != 0.0 else ra
                            r1, r2 = min(ra, rb), max(ra, rb)
                    r1 = min(max(r1, t0), t1)
                    r2 = min(max(r2, t0), t1)
                    for p in range(3):
                        lo = t0 if p == 0 else (r1 if p == 1 else r2)
                        hi = r1 if p == 0 else (r2 if p == 1 else t1)
                        if not hi > lo:
                            continue
                        tm = 0.5 * (lo + hi)
                        lx, ly, lz = qx + tm * ex, qy + tm * ey, qz + tm * ez
                        g = lx * ax + ly * ay + lz * az - ct * math.sqrt(lx * lx + ly * ly
                                                                          + lz * lz)
                        if g >= 0.0:
                            if m > 0 and al_hi[m - 1] >= lo:
                                al_hi[m - 1] = hi
                            else:
                                al_lo[m], al_hi[m] = lo, hi
                                m += 1
                k = _intersect(cur_lo, cur_hi, k, al_lo, al_hi, m, tmp_lo, tmp_hi)
        out_n[n] = k
        for q in range(k):
            out_lo[n, q] = cur_lo[q]
            out_hi[n, q] = cur_hi[q]


@numba.njit(cache=True, nogil=True)
def _place_kernel(lo, hi, cnt, h_bound, u_accept, u_z, xy, out):  # pragma: no cover - compiled
    """Rejection step of uniform sampling: accept candidate n with probability h/h_bound[n]
    (h = its vertical set length), then place z uniformly on the set. Returns accepted count."""
    m = 0
    for n in range(lo.shape[0]):
        k = cnt[n]
        h = 0.0
        for q in range(k):
            h += hi[n, q] - lo[n, q]
        if k == 0 or u_accept[n] * h_bound[n] >= h:
            continue
        s = u_z[n] * h
        q = 0
        while q < k - 1 and s > hi[n, q] - lo[n, q]:
            s -= hi[n, q] - lo[n, q]
            q += 1
        out[m, 0], out[m, 1] = xy[n, 0], xy[n, 1]
        out[m, 2] = min(lo[n, q] + s, hi[n, q])
        m += 1
    return m


def line_sets(
    sets: LegSets,
    origins: np.ndarray,
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0),
    pad: float = 0.0,
    mode: int = EXACT,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible intervals of ``t`` along the lines ``T = origin + t·direction``.

    Parameters
    ----------
    sets : LegSets
    origins : (M, 3) array, mm
        A point of each line (pose translation, relative to home).
    direction : (3,) unit vector
    pad : float, mm
        Tube radius for ``mode`` INNER / OUTER.
    mode : EXACT, INNER or OUTER
        EXACT: the line itself. INNER: t where *every* point within ``pad`` of the line
        (perpendicular to it) is feasible. OUTER: a superset of the t where *some* such point
        is feasible.

    Returns
    -------
    lo, hi : (M, MAX_PIECES) arrays, mm
        Interval ends (valid up to ``count``), sorted, disjoint.
    count : (M,) int
    """
    origins = np.ascontiguousarray(np.asarray(origins, dtype=float).reshape(-1, 3))
    e = np.asarray(direction, dtype=float)
    e = e / np.linalg.norm(e)
    m = origins.shape[0]
    lo = np.zeros((m, MAX_PIECES))
    hi = np.zeros((m, MAX_PIECES))
    count = np.zeros(m, dtype=np.int64)
    _line_sets_kernel(origins, e, sets.centres, sets.lmin, sets.lmax, sets.cone_axes,
                      sets.n_cones, sets.theta_deg, float(pad), int(mode), lo, hi, count)
    return lo, hi, count


def sample_columns(
    sets: LegSets, xy: np.ndarray, h_bound: np.ndarray, u_accept: np.ndarray, u_z: np.ndarray,
) -> np.ndarray:
    """Accept candidate columns ``xy`` (M, 2) with probability h/h_bound and place z uniformly
    on each accepted column's exact vertical set; returns the accepted points (K, 3), mm."""
    xy = np.ascontiguousarray(xy, dtype=float)
    lo, hi, cnt = line_sets(sets, np.c_[xy, np.zeros(len(xy))])
    out = np.empty((len(xy), 3))
    m = _place_kernel(lo, hi, cnt, np.ascontiguousarray(h_bound, dtype=float), u_accept, u_z,
                      xy, out)
    return out[:m]


@numba.njit(cache=True, nogil=True)
def _margin_kernel(points, centres, lmin, lmax, stroke, cone_axes, n_cones, theta,
                   out):  # pragma: no cover - compiled
    """Normalised min margin at fixed orientation (same definition as
    hexview.constraints.min_normalized_margin), legs from the precomputed centres."""
    deg = np.pi / 180.0
    for n in range(points.shape[0]):
        best = np.inf
        for i in range(6):
            lx = points[n, 0] + centres[i, 0]
            ly = points[n, 1] + centres[i, 1]
            lz = points[n, 2] + centres[i, 2]
            length = math.sqrt(lx * lx + ly * ly + lz * lz)
            best = min(best, (length - lmin[i]) / stroke, (lmax[i] - length) / stroke)
            for c in range(n_cones):
                cos_a = (lx * cone_axes[i, c, 0] + ly * cone_axes[i, c, 1]
                         + lz * cone_axes[i, c, 2]) / length
                ang = math.acos(min(1.0, max(-1.0, cos_a))) / deg
                best = min(best, (theta - ang) / theta)
        out[n] = best


def margins_at(sets: LegSets, points: np.ndarray, stroke: float) -> np.ndarray:
    """Normalised min margin of translations ``points`` (N, 3) mm at the sets' orientation."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    out = np.empty(pts.shape[0])
    _margin_kernel(pts, sets.centres, sets.lmin, sets.lmax, float(stroke), sets.cone_axes,
                   sets.n_cones, sets.theta_deg, out)
    return out
