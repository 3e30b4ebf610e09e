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

__all__ = ["EXACT", "INNER", "OUTER", "MAX_PIECES", "ColumnSets", "LegSets", "column_sets",
           "fill_columns", "leg_sets", "line_sets", "margins_at", "sample_columns"]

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
    vertical : bool
        Every cone axis is global +z and 0 < θ < 90° (the default geometry). Then each leg's set
        along a vertical line is the single interval
        ``u ∈ [max(ρ·cot θ, √(Lmin² − ρ²)), √(Lmax² − ρ²)]`` of ``u = l_z`` (ρ: horizontal
        distance of the line from the apex; the cone excludes the lower half of the shell).
        See :meth:`vertical_cosines` for the general fast-path condition.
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
        self.vertical = bool(np.all(axes[..., 2] >= 1.0 - 1e-12)
                             and 0.0 < self.theta_deg < 90.0)
        self.cot_theta = (1.0 / math.tan(math.radians(self.theta_deg))
                          if 0.0 < self.theta_deg < 180.0 else 0.0)

    def vertical_cosines(self, pad: float = 0.0, mode: int = EXACT) -> np.ndarray | None:
        """Per-leg cosine of the (tube-adjusted) cone half-angle for the closed-form vertical-line
        path, or None when that path does not apply.

        It applies when θ' (θ ∓ asin(pad/Lmin) for INNER / OUTER, as in the general kernel)
        lies in (0°, 90°) for every leg — each cone is then convex, so a line meets it in one
        interval — and no tilted cone axis is within 1e-6 (in cos²) of the cone surface
        direction (a degenerate quadratic). Lines whose shell and cone sets still leave two
        pieces are flagged by the kernel and solved by the general kernel.
        """
        theta = self.theta_deg
        if not 0.0 < theta < 90.0:
            return None
        dl = np.degrees(np.arcsin(np.minimum(1.0, pad / self.lmin))) if mode != EXACT \
            else np.zeros(6)
        th = theta - dl if mode == INNER else theta + dl
        az = self.cone_axes[:, : self.n_cones, 2]
        general = az < 1.0 - 1e-12
        if general.any():
            if not ((th > 0.0) & (th < 90.0)).all():
                return None
            c2 = np.cos(np.radians(th))[:, None] ** 2
            if (general & (np.abs(az * az - c2) < 1e-6)).any():
                return None
        return np.ascontiguousarray(np.cos(np.radians(np.clip(th, 0.0, 90.0))))

    @property
    def legs_vertical(self) -> np.ndarray:
        """(6,) bool: every cone of the leg is about +z."""
        return np.ascontiguousarray(
            (self.cone_axes[:, : self.n_cones, 2] >= 1.0 - 1e-12).all(axis=1))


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


@numba.njit(cache=True, nogil=True, inline="always")
def _cone_interval(p, az, r2, cc, iqa):  # pragma: no cover - compiled
    """Interval of ``u`` where ``p + u·a_z ≥ cc·√(ρ² + u²)`` (a convex cone, cc = cos θ' > 0):
    roots of ``(a_z² − cc²)u² + 2p·a_z·u + p² − cc²ρ² = 0`` (discriminant/4
    ``cc²(p² + (a_z² − cc²)ρ²)``; ``iqa = 1/(a_z² − cc²)``), each in its cancellation-free
    form; the nappe side is the one with ``p + u·a_z ≥ 0``. Returns (lo, hi), empty when
    hi < lo."""
    b = p * az
    x = p * p + (az * az - cc * cc) * r2
    if x < 0.0:
        return 1.0, -1.0
    sd = cc * math.sqrt(x)
    c0 = p * p - cc * cc * r2
    if iqa > 0.0:  # ±z inside the cone: a half-line
        if az > 0.0:  # u >= the larger root
            if b <= 0.0:
                return (sd - b) * iqa, np.inf
            return c0 / (-b - sd), np.inf
        if b >= 0.0:  # u <= the smaller root
            return -np.inf, -(b + sd) * iqa
        return -np.inf, c0 / (sd - b)
    q = -(b + sd) if b >= 0.0 else -(b - sd)
    if q == 0.0:
        return 1.0, -1.0
    ra = q * iqa
    rb = c0 / q
    u1, u2 = min(ra, rb), max(ra, rb)
    if p + 0.5 * (u1 + u2) * az < 0.0:  # the segment lies on the other nappe
        return 1.0, -1.0
    return u1, u2


@numba.njit(cache=True, nogil=True, inline="always")
def _vertical_set(ox, oy, oz, centres, lmin, lmax, axes, n_cones, legs_vertical, cot_t, dp,
                  cth, iqa):  # pragma: no cover - compiled
    """Feasible ``(lo, hi, status)`` of t on the vertical line through (ox, oy, oz) when
    :meth:`LegSets.vertical_cosines` allows it; status 1: the interval [lo, hi]; 0: empty;
    −1: some leg's set has two pieces (solve the line with the general kernel).

    ``dp = 0``: the line itself; ``dp = +pad``: INNER (every point within ``pad``);
    ``dp = −pad``: OUTER (some point within ``pad``). With ``u = t + q_z``:

    * shell: ``u ≤ √(Lmax² − ρ'²)`` and ``|u| ≥ √(Lmin² − ρ'²)`` (when ρ' < Lmin), for
      every/some ρ' in [ρ − pad, ρ + pad]: the worst/best ρ';
    * cone about +z: ``u ≥ ρ'·cot θ`` (worst/best ρ' again, as the general kernel does), which
      also rules out the lower half of the shell;
    * tilted cone, axis a, half-angle θ' (``cth = cos θ'``, tube-adjusted per leg):
      :func:`_cone_interval`, then intersected with the shell's one or two pieces.
    """
    lo = -np.inf
    hi = np.inf
    c2t = cot_t * cot_t
    for i in range(6):
        qx = ox + centres[i, 0]
        qy = oy + centres[i, 1]
        r2 = qx * qx + qy * qy
        if dp == 0.0:
            ra2 = r2
            rb2 = r2
        else:
            rho = math.sqrt(r2)
            ra = max(0.0, rho + dp)  # for the outer sphere and the vertical cone
            rb = max(0.0, rho - dp)  # for the inner sphere
            ra2 = ra * ra
            rb2 = rb * rb
        a2 = lmax[i] * lmax[i] - ra2
        if not a2 > 0.0:
            return 0.0, 0.0, 0
        qz = oz + centres[i, 2]
        top = math.sqrt(a2)
        b2 = lmin[i] * lmin[i] - rb2  # hole |u| < b when b2 > 0
        if legs_vertical[i]:
            # u >= max(ρ·cot θ, b) with one square root (both sides are >= 0)
            low = math.sqrt(max(ra2 * c2t, b2))
            up = top
        else:
            cl, ch = -top, top
            for c in range(n_cones):
                az = axes[i, c, 2]
                if az >= 1.0 - 1e-12:
                    cl = max(cl, math.sqrt(ra2) * cot_t)
                else:
                    x0, x1 = _cone_interval(qx * axes[i, c, 0] + qy * axes[i, c, 1], az, r2,
                                            cth[i], iqa[i, c])
                    cl, ch = max(cl, x0), min(ch, x1)
            if not ch > cl:
                return 0.0, 0.0, 0
            if b2 > 0.0:
                bb = math.sqrt(b2)
                up_ok = ch > bb
                down_ok = cl < -bb
                if up_ok and down_ok:
                    return 0.0, 0.0, -1
                if up_ok:
                    cl = max(cl, bb)
                elif down_ok:
                    ch = min(ch, -bb)
                else:
                    return 0.0, 0.0, 0
            low, up = cl, ch
        lo = max(lo, low - qz)
        hi = min(hi, up - qz)
        if not hi > lo:
            return 0.0, 0.0, 0
    return lo, hi, 1


@numba.njit(cache=True, nogil=True, inline="always")
def _vertical_set_z(ox, oy, oz, centres, lmin, lmax, cot_t, dp):  # pragma: no cover - compiled
    """:func:`_vertical_set` when every cone is about +z (``LegSets.vertical``): the leg sets
    are single intervals, nothing is ever flagged. Kept separate (and small) because the
    compiled loop is several times faster than the general one."""
    lo = -np.inf
    hi = np.inf
    c2t = cot_t * cot_t
    for i in range(6):
        qx = ox + centres[i, 0]
        qy = oy + centres[i, 1]
        r2 = qx * qx + qy * qy
        if dp == 0.0:
            ra2 = r2
            rb2 = r2
        else:
            rho = math.sqrt(r2)
            ra = max(0.0, rho + dp)
            rb = max(0.0, rho - dp)
            ra2 = ra * ra
            rb2 = rb * rb
        a2 = lmax[i] * lmax[i] - ra2
        if not a2 > 0.0:
            return 0.0, 0.0
        qz = oz + centres[i, 2]
        low = math.sqrt(max(ra2 * c2t, lmin[i] * lmin[i] - rb2))
        lo = max(lo, low - qz)
        hi = min(hi, math.sqrt(a2) - qz)
        if not hi > lo:
            return 0.0, 0.0
    return lo, hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _vertical_kernel_z(origins, centres, lmin, lmax, cot_t, dp, lo, hi,
                       count):  # pragma: no cover - compiled
    for n in range(origins.shape[0]):
        a, b = _vertical_set_z(origins[n, 0], origins[n, 1], origins[n, 2], centres, lmin, lmax,
                               cot_t, dp)
        if b > a:
            lo[n, 0], hi[n, 0], count[n] = a, b, 1
        else:
            count[n] = 0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _columns_kernel_z(origins, centres, lmin, lmax, cot_t, pad, lo, hi, count, length, len_in,
                      len_out):  # pragma: no cover - compiled
    """:func:`_columns_kernel` for ``LegSets.vertical``."""
    bounds = pad > 0.0
    for n in range(origins.shape[0]):
        ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
        count[n] = 0
        length[n] = 0.0
        if bounds:
            len_in[n] = 0.0
            a, b = _vertical_set_z(ox, oy, oz, centres, lmin, lmax, cot_t, -pad)
            len_out[n] = max(0.0, b - a)
            if not b > a:
                continue
        a, b = _vertical_set_z(ox, oy, oz, centres, lmin, lmax, cot_t, 0.0)
        if not b > a:
            continue
        lo[n, 0], hi[n, 0], count[n], length[n] = a, b, 1, b - a
        if bounds:
            a, b = _vertical_set_z(ox, oy, oz, centres, lmin, lmax, cot_t, pad)
            len_in[n] = max(0.0, b - a)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _vertical_kernel(origins, centres, lmin, lmax, axes, n_cones, legs_vertical, cot_t, dp, cth,
                     iqa, lo, hi, count):  # pragma: no cover - compiled
    """count −1 flags lines for the general kernel."""
    for n in range(origins.shape[0]):
        a, b, st = _vertical_set(origins[n, 0], origins[n, 1], origins[n, 2], centres, lmin,
                                 lmax, axes, n_cones, legs_vertical, cot_t, dp, cth, iqa)
        if st == 1 and b > a:
            lo[n, 0], hi[n, 0], count[n] = a, b, 1
        else:
            count[n] = -1 if st < 0 else 0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _columns_kernel(origins, centres, lmin, lmax, axes, n_cones, legs_vertical, cot_t, pad, cth,
                    cth_in, cth_out, iqa, iqa_in, iqa_out, lo, hi, count, length, len_in,
                    len_out):  # pragma: no cover - compiled
    """Exact sets and lengths of vertical lines; with ``pad > 0`` also the INNER and OUTER set
    lengths (OUTER first: when it is empty, so are the others). count −1 flags lines for the
    general kernel."""
    bounds = pad > 0.0
    for n in range(origins.shape[0]):
        ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
        count[n] = 0
        length[n] = 0.0
        if bounds:
            len_in[n] = 0.0
            a, b, st = _vertical_set(ox, oy, oz, centres, lmin, lmax, axes, n_cones,
                                     legs_vertical, cot_t, -pad, cth_out, iqa_out)
            if st < 0:
                count[n] = -1
                continue
            len_out[n] = max(0.0, b - a) if st == 1 else 0.0
            if not (st == 1 and b > a):
                continue
        a, b, st = _vertical_set(ox, oy, oz, centres, lmin, lmax, axes, n_cones, legs_vertical,
                                 cot_t, 0.0, cth, iqa)
        if st < 0:
            count[n] = -1
            continue
        if not (st == 1 and b > a):
            continue
        lo[n, 0], hi[n, 0], count[n], length[n] = a, b, 1, b - a
        if bounds:
            a, b, st = _vertical_set(ox, oy, oz, centres, lmin, lmax, axes, n_cones,
                                     legs_vertical, cot_t, pad, cth_in, iqa_in)
            if st < 0:
                count[n] = -1
                continue
            len_in[n] = max(0.0, b - a) if st == 1 else 0.0


@numba.njit(cache=True, nogil=True)
def _set_lengths(lo, hi, count, out):  # pragma: no cover - compiled
    for n in range(lo.shape[0]):
        h = 0.0
        for q in range(count[n]):
            h += hi[n, q] - lo[n, q]
        out[n] = h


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
    fast: bool = True,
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
    fast : bool
        Use the closed-form vertical path (one interval per line, ``lo``/``hi`` have one
        column) when the direction is +z and :meth:`LegSets.vertical_cosines` allows it; False
        forces the general kernel.

    Returns
    -------
    lo, hi : (M, K) arrays, mm
        Interval ends (valid up to ``count``), sorted, disjoint; K = 1 on the vertical fast
        path, else :data:`MAX_PIECES`.
    count : (M,) int
    """
    origins = np.ascontiguousarray(np.asarray(origins, dtype=float).reshape(-1, 3))
    e = np.asarray(direction, dtype=float)
    e = e / np.linalg.norm(e)
    m = origins.shape[0]
    count = np.zeros(m, dtype=np.int64)
    cth = sets.vertical_cosines(pad, mode) if fast and e[2] == 1.0 else None
    if cth is not None:
        lo = np.zeros((m, 1))
        hi = np.zeros((m, 1))
        dp = 0.0 if mode == EXACT else (float(pad) if mode == INNER else -float(pad))
        if sets.vertical:
            _vertical_kernel_z(origins, sets.centres, sets.lmin, sets.lmax, sets.cot_theta, dp,
                               lo, hi, count)
        else:
            _vertical_kernel(origins, sets.centres, sets.lmin, sets.lmax, sets.cone_axes,
                             sets.n_cones, sets.legs_vertical, sets.cot_theta, dp, cth,
                             _inv_qa(sets, cth), lo, hi, count)
        flagged = np.flatnonzero(count < 0)
        if len(flagged) == 0:
            return lo, hi, count
        # two-piece lines: the general kernel for those
        glo, ghi, gn = line_sets(sets, origins[flagged], e, pad, mode, fast=False)
        lo = np.pad(lo, ((0, 0), (0, MAX_PIECES - 1)))
        hi = np.pad(hi, ((0, 0), (0, MAX_PIECES - 1)))
        lo[flagged], hi[flagged], count[flagged] = glo, ghi, gn
        return lo, hi, count
    lo = np.zeros((m, MAX_PIECES))
    hi = np.zeros((m, MAX_PIECES))
    _line_sets_kernel(origins, e, sets.centres, sets.lmin, sets.lmax, sets.cone_axes,
                      sets.n_cones, sets.theta_deg, float(pad), int(mode), lo, hi, count)
    return lo, hi, count


def _inv_qa(sets: LegSets, cth: np.ndarray) -> np.ndarray:
    """``1/(a_z² − cos²θ')`` per leg and cone (the quadratic's leading coefficient)."""
    az = sets.cone_axes[:, :, 2]
    qa = az * az - (cth * cth)[:, None]
    with np.errstate(divide="ignore"):
        return np.ascontiguousarray(np.where(qa != 0.0, 1.0 / np.where(qa != 0.0, qa, 1.0),
                                             0.0))


class ColumnSets:
    """Exact sets of vertical lines (columns), their lengths and optional tube-bound lengths.

    Attributes
    ----------
    lo, hi : (M, K) arrays, mm
        Interval ends of t (z relative to the origins), valid up to ``count``.
    count : (M,) int
    length : (M,) array, mm
        Total length of each exact set.
    length_inner, length_outer : (M,) arrays or None
        Lengths of the INNER and OUTER sets of a tube of radius ``pad`` (None without a pad).
    """

    def __init__(self, lo, hi, count, length, length_inner=None, length_outer=None) -> None:
        self.lo, self.hi, self.count, self.length = lo, hi, count, length
        self.length_inner, self.length_outer = length_inner, length_outer


def column_sets(sets: LegSets, origins: np.ndarray, pad: float = 0.0,
                fast: bool = True) -> ColumnSets:
    """Exact vertical sets of the columns through ``origins`` ((M, 2) or (M, 3), mm) and, with
    ``pad > 0``, the INNER / OUTER lengths for tubes of radius ``pad`` — one fused pass on the
    closed-form vertical path (:meth:`LegSets.vertical_cosines`), three passes of the general
    kernel otherwise."""
    origins = np.asarray(origins, dtype=float)
    if origins.ndim == 2 and origins.shape[1] == 2:
        origins = np.c_[origins, np.zeros(len(origins))]
    origins = np.ascontiguousarray(origins.reshape(-1, 3))
    m = origins.shape[0]
    cth = [sets.vertical_cosines(pad if mode != EXACT else 0.0, mode)
           for mode in ((EXACT, INNER, OUTER) if pad > 0 else (EXACT,))]
    if fast and all(c is not None for c in cth):
        cth = cth * 3 if len(cth) == 1 else cth
        lo, hi = np.zeros((m, 1)), np.zeros((m, 1))
        count = np.zeros(m, dtype=np.int64)
        length = np.empty(m)
        len_in = np.empty(m) if pad > 0 else np.empty(0)
        len_out = np.empty(m) if pad > 0 else np.empty(0)
        if sets.vertical:
            _columns_kernel_z(origins, sets.centres, sets.lmin, sets.lmax, sets.cot_theta,
                              float(pad), lo, hi, count, length, len_in, len_out)
        else:
            iqa = [_inv_qa(sets, c) for c in cth]
            _columns_kernel(origins, sets.centres, sets.lmin, sets.lmax, sets.cone_axes,
                            sets.n_cones, sets.legs_vertical, sets.cot_theta, float(pad),
                            cth[0], cth[1], cth[2], iqa[0], iqa[1], iqa[2], lo, hi, count,
                            length, len_in, len_out)
        flagged = np.flatnonzero(count < 0)
        if len(flagged):  # two-piece lines: the general kernel for those
            g = column_sets(sets, origins[flagged], pad, fast=False)
            lo = np.pad(lo, ((0, 0), (0, MAX_PIECES - 1)))
            hi = np.pad(hi, ((0, 0), (0, MAX_PIECES - 1)))
            lo[flagged], hi[flagged], count[flagged] = g.lo, g.hi, g.count
            length[flagged] = g.length
            if pad > 0:
                len_in[flagged], len_out[flagged] = g.length_inner, g.length_outer
        if pad > 0:
            return ColumnSets(lo, hi, count, length, len_in, len_out)
        return ColumnSets(lo, hi, count, length)
    lo, hi, count = line_sets(sets, origins, fast=fast)
    length = np.empty(m)
    _set_lengths(lo, hi, count, length)
    if not pad > 0:
        return ColumnSets(lo, hi, count, length)
    bounds = []
    for mode in (INNER, OUTER):
        blo, bhi, bn = line_sets(sets, origins, pad=pad, mode=mode, fast=fast)
        bounds.append(np.empty(m))
        _set_lengths(blo, bhi, bn, bounds[-1])
    return ColumnSets(lo, hi, count, length, *bounds)


@numba.njit(cache=True, nogil=True)
def _fill_kernel(xy, lo, hi, count, length, per, u, out):  # pragma: no cover - compiled
    """``per[k]`` points on column k, z = the ``u``-quantiles of its set (u in [0, 1))."""
    m = 0
    for k in range(xy.shape[0]):
        h = length[k]
        for _ in range(per[k]):
            s = u[m] * h
            q = 0
            while q < count[k] - 1 and s > hi[k, q] - lo[k, q]:
                s -= hi[k, q] - lo[k, q]
                q += 1
            out[m, 0] = xy[k, 0]
            out[m, 1] = xy[k, 1]
            out[m, 2] = min(lo[k, q] + s, hi[k, q])
            m += 1


def fill_columns(cols: ColumnSets, xy: np.ndarray, per: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points on columns: ``per[k]`` on column ``xy[k]`` at the quantiles ``u`` (consumed in
    order, ``len(u) == per.sum()``) of its exact set; (per.sum(), 3) mm."""
    per = np.ascontiguousarray(per, dtype=np.int64)
    out = np.empty((int(per.sum()), 3))
    _fill_kernel(np.ascontiguousarray(xy, dtype=float), cols.lo, cols.hi, cols.count,
                 cols.length, per, np.ascontiguousarray(u, dtype=float), out)
    return out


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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _margin_kernel(points, centres, lmin, lmax, stroke, cone_axes, n_cones, theta,
                   out):  # pragma: no cover - compiled
    """Normalised min margin at fixed orientation (same definition as
    hexview.constraints.min_normalized_margin), legs from the precomputed centres.

    The inclination margin ``(θ − angle)/θ`` is smallest for the largest angle, i.e. the
    smallest cosine, so one ``acos`` per point suffices (acos is monotonic)."""
    deg = np.pi / 180.0
    for n in range(points.shape[0]):
        px, py, pz = points[n, 0], points[n, 1], points[n, 2]
        best = np.inf
        cos_min = np.inf
        for i in range(6):
            lx = px + centres[i, 0]
            ly = py + centres[i, 1]
            lz = pz + centres[i, 2]
            length = math.sqrt(lx * lx + ly * ly + lz * lz)
            best = min(best, (length - lmin[i]) / stroke, (lmax[i] - length) / stroke)
            for c in range(n_cones):
                cos_a = (lx * cone_axes[i, c, 0] + ly * cone_axes[i, c, 1]
                         + lz * cone_axes[i, c, 2]) / length
                cos_min = min(cos_min, cos_a)
        ang = math.acos(min(1.0, max(-1.0, cos_min))) / deg
        out[n] = min(best, (theta - ang) / theta)


def margins_at(sets: LegSets, points: np.ndarray, stroke: float) -> np.ndarray:
    """Normalised min margin of translations ``points`` (N, 3) mm at the sets' orientation."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    out = np.empty(pts.shape[0])
    _margin_kernel(pts, sets.centres, sets.lmin, sets.lmax, float(stroke), sets.cone_axes,
                   sets.n_cones, sets.theta_deg, out)
    return out
