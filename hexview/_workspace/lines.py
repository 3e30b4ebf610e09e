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
#: Coordinate order that puts the line direction (axis 0, 1 or 2) last, keeping the others in
#: cyclic order, for the closed-form kernels.
_PERM = ((1, 2, 0), (2, 0, 1), (0, 1, 2))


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
            geom.base_axes if not geom.platform_inclination  # no cone of its own
            else np.tile([0.0, 0.0, 1.0], (6, 1)) if geom.platform_axes is None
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
        self._leg_params: dict[int, np.ndarray] = {}
        self._fast: dict[tuple[float, int, int], tuple[np.ndarray, np.ndarray] | None] = {}

    def vertical_cosines(self, pad: float = 0.0, mode: int = EXACT,
                         axis: int = 2) -> np.ndarray | None:
        """Per-leg cosine of the (tube-adjusted) cone half-angle for the closed-form vertical-line
        path, or None when that path does not apply.

        It applies when θ' (θ ∓ asin(pad/Lmin) for INNER / OUTER, as in the general kernel)
        lies in (0°, 90°) for every leg — each cone is then convex, so a line meets it in one
        interval — and no tilted cone axis is within 1e-6 (in cos²) of the cone surface
        direction (a degenerate quadratic). Lines whose shell and cone sets still leave two
        pieces are solved by the closed-form piecewise kernel. ``axis`` (0, 1, 2) gives the
        same for lines along +x, +y (the x/y extent lines) or +z; "tilted" then means not
        along the line.
        """
        theta = self.theta_deg
        if not 0.0 < theta < 90.0:
            return None
        dl = np.degrees(np.arcsin(np.minimum(1.0, pad / self.lmin))) if mode != EXACT \
            else np.zeros(6)
        th = theta - dl if mode == INNER else theta + dl
        az = self.cone_axes[:, : self.n_cones, axis]
        general = np.abs(az) < 1.0 - 1e-12
        if general.any():
            if not ((th > 0.0) & (th < 90.0)).all():
                return None
            c2 = np.cos(np.radians(th))[:, None] ** 2
            if (general & (np.abs(az * az - c2) < 1e-6)).any():
                return None
        return np.ascontiguousarray(np.cos(np.radians(np.clip(th, 0.0, 90.0))))

    @property
    def leg_params(self) -> np.ndarray:
        """(6, 5) rows ``c_x, c_y, c_z, Lmin², Lmax²`` for the tilted-cone column kernel."""
        return self.leg_params_along(2)

    def leg_params_along(self, axis: int) -> np.ndarray:
        """:attr:`leg_params` with the coordinates permuted so that ``axis`` comes last (the
        line direction of the closed-form kernels)."""
        if axis not in self._leg_params:
            perm = _PERM[axis]
            self._leg_params[axis] = np.ascontiguousarray(
                np.c_[self.centres[:, perm], self.lmin ** 2, self.lmax ** 2])
        return self._leg_params[axis]

    def fast_params(self, pad: float = 0.0, mode: int = EXACT,
                    axis: int = 2) -> tuple[np.ndarray, np.ndarray] | None:
        """``(cos θ' per leg, cone rows)`` for the closed-form kernels on lines along ``axis``,
        or None where they do not apply (:meth:`vertical_cosines`); cached per arguments."""
        key = (float(pad) if mode != EXACT else 0.0, int(mode), int(axis))
        if key not in self._fast:
            cth = self.vertical_cosines(pad, mode, axis)
            self._fast[key] = None if cth is None else (cth, _cone_params(self, cth, axis))
        return self._fast[key]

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
def _tilted_set(ox, oy, oz, legp, conep, n_cones, dp):  # pragma: no cover - compiled
    """Feasible ``(lo, hi, status)`` of t on the line through (ox, oy, oz) along the third
    coordinate, for cones about any axes, when :meth:`LegSets.vertical_cosines` allows it;
    status 1: the interval [lo, hi]; 0: empty; −1: some leg's set has two pieces (solve the
    line with :func:`_pieces_kernel`).

    Per leg, the interval [cl, ch] of ``u`` from the outer sphere and the cones, minus the hole
    ``|u| < bb`` of the inner sphere.

    ``legp`` (6, 5): ``c_x, c_y, c_z, Lmin², Lmax²`` per leg; ``conep`` (6, 2, 7) per cone (see
    :func:`_cone_params`): axis ``a``, ``cc = cos θ'``, ``1/k``, ``k = a_z² − cc²`` and a flag
    for axes ±z. ``dp = 0``: the line itself; ``+pad``: INNER; ``−pad``: OUTER. With
    ``u = t + q_z`` (the leg vector's component along the line), ``ρ`` the line's distance from
    the apex and ``p = q_x a_x + q_y a_y``:

    * shell: ``u ≤ √(Lmax² − ρ'²)`` and ``|u| ≥ √(Lmin² − ρ'²)`` (when ρ' < Lmin), for
      every/some ρ' in [ρ − pad, ρ + pad]: the worst/best ρ';
    * cone: ``p + u·a_z ≥ cc·√(ρ² + u²)``. Squared: ``k·u² + 2p·a_z·u + p² − cc²ρ² ≥ 0``, with
      discriminant/4 ``cc²(p² + kρ²)``. For θ' < 90° each nappe is convex, so the line meets the
      cone (the nappe with ``p + u·a_z ≥ 0``) in one interval:

      - ``k > 0`` (±z inside the cone or its opposite; the discriminant is ≥ 0): a half-line,
        ``u ≥`` the larger root when ``a_z > 0``, ``u ≤`` the smaller one when ``a_z < 0``;
      - ``k < 0`` (the line's direction outside both nappes): the segment between the roots,
        or nothing when the discriminant is negative or the segment lies on the opposite
        nappe (its midpoint has ``p + u·a_z < 0``);
      - ``k ≈ 0`` (the line parallel to a generator) never reaches this kernel
        (:meth:`LegSets.vertical_cosines` declines), nor does θ' ≥ 90° (non-convex cones).

      Roots in cancellation-free form (product of roots ``(p² − cc²ρ²)/k``). Axes ±z use
      ρ' and θ itself instead of the angle tolerance, as the general kernel does; their
      interval is ``±u ≥ ρ'·cot θ``.
    """
    lo = -np.inf
    hi = np.inf
    st = 1
    for i in range(6):
        # (the same per-leg code as _pieces_kernel, written out: numba's inlining of a helper
        # with early exits made this loop about 4x slower)
        qx = ox + legp[i, 0]
        qy = oy + legp[i, 1]
        r2 = qx * qx + qy * qy
        if dp == 0.0:
            ra2 = r2
            rb2 = r2
        else:
            rho = math.sqrt(r2)
            ra = max(0.0, rho + dp)  # for the outer sphere and the cones along the line
            rb = max(0.0, rho - dp)  # for the inner sphere
            ra2 = ra * ra
            rb2 = rb * rb
        a2 = legp[i, 4] - ra2
        if not a2 > 0.0:
            st = 0
            break
        ch = math.sqrt(a2)
        cl = -ch
        for c in range(n_cones):
            az = conep[i, c, 2]
            cc = conep[i, c, 3]
            ik = conep[i, c, 4]
            rc2 = ra2 if conep[i, c, 6] > 0.0 else r2
            p = qx * conep[i, c, 0] + qy * conep[i, c, 1]
            b = p * az
            x = p * p + conep[i, c, 5] * rc2
            if x < 0.0:  # k < 0 only: the line misses the double cone
                st = 0
                break
            sd = cc * math.sqrt(x)
            c0 = p * p - cc * cc * rc2
            if ik > 0.0:  # a half-line
                if az > 0.0:  # u >= the larger root
                    cl = max(cl, (sd - b) * ik if b <= 0.0 else c0 / (-b - sd))
                else:  # u <= the smaller root
                    ch = min(ch, -(b + sd) * ik if b >= 0.0 else c0 / (sd - b))
            else:  # the segment between the roots, on the nappe side
                q = -(b + sd) if b >= 0.0 else sd - b
                if q == 0.0:  # through the apex, the line's direction outside the cone
                    st = 0
                    break
                ra_ = q * ik
                rb_ = c0 / q
                u1 = min(ra_, rb_)
                u2 = max(ra_, rb_)
                if p + 0.5 * (u1 + u2) * az < 0.0:  # on the opposite nappe
                    st = 0
                    break
                cl = max(cl, u1)
                ch = min(ch, u2)
        if st == 0 or not ch > cl:
            st = 0
            break
        b2 = legp[i, 3] - rb2  # hole |u| < bb
        bb = math.sqrt(b2) if b2 > 0.0 else -1.0
        qz = oz + legp[i, 2]
        if bb >= 0.0:
            if ch > bb:
                if cl < -bb:
                    st = -1
                    break
                cl = max(cl, bb)
            elif cl < -bb:
                ch = min(ch, -bb)
            else:
                st = 0
                break
        lo = max(lo, cl - qz)
        hi = min(hi, ch - qz)
        if not hi > lo:
            st = 0
            break
    return lo, hi, st


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pieces_kernel(origins, legp, conep, n_cones, dp, out_lo, out_hi,
                   out_n):  # pragma: no cover - compiled
    """Feasible sets of t on lines along the third coordinate, in closed form like
    :func:`_tilted_set` (same per-leg code) but with each leg's set one or two intervals (the
    hole of the inner sphere may split it) and their intersection kept as a sorted interval
    list (at most 7 pieces for 6 legs)."""
    kmax = out_lo.shape[1]
    cur_lo, cur_hi, tmp_lo, tmp_hi = np.empty(kmax), np.empty(kmax), np.empty(kmax), \
        np.empty(kmax)
    al_lo, al_hi = np.empty(2), np.empty(2)
    for n in range(origins.shape[0]):
        ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
        k = 1
        cur_lo[0] = -np.inf
        cur_hi[0] = np.inf
        st = 1
        for i in range(6):
            qx = ox + legp[i, 0]
            qy = oy + legp[i, 1]
            r2 = qx * qx + qy * qy
            if dp == 0.0:
                ra2 = r2
                rb2 = r2
            else:
                rho = math.sqrt(r2)
                ra = max(0.0, rho + dp)  # for the outer sphere and the cones along the line
                rb = max(0.0, rho - dp)  # for the inner sphere
                ra2 = ra * ra
                rb2 = rb * rb
            a2 = legp[i, 4] - ra2
            if not a2 > 0.0:
                st = 0
                break
            ch = math.sqrt(a2)
            cl = -ch
            for c in range(n_cones):
                az = conep[i, c, 2]
                cc = conep[i, c, 3]
                ik = conep[i, c, 4]
                rc2 = ra2 if conep[i, c, 6] > 0.0 else r2
                p = qx * conep[i, c, 0] + qy * conep[i, c, 1]
                b = p * az
                x = p * p + conep[i, c, 5] * rc2
                if x < 0.0:  # k < 0 only: the line misses the double cone
                    st = 0
                    break
                sd = cc * math.sqrt(x)
                c0 = p * p - cc * cc * rc2
                if ik > 0.0:  # a half-line
                    if az > 0.0:  # u >= the larger root
                        cl = max(cl, (sd - b) * ik if b <= 0.0 else c0 / (-b - sd))
                    else:  # u <= the smaller root
                        ch = min(ch, -(b + sd) * ik if b >= 0.0 else c0 / (sd - b))
                else:  # the segment between the roots, on the nappe side
                    q = -(b + sd) if b >= 0.0 else sd - b
                    if q == 0.0:  # through the apex, the line's direction outside the cone
                        st = 0
                        break
                    ra_ = q * ik
                    rb_ = c0 / q
                    u1 = min(ra_, rb_)
                    u2 = max(ra_, rb_)
                    if p + 0.5 * (u1 + u2) * az < 0.0:  # on the opposite nappe
                        st = 0
                        break
                    cl = max(cl, u1)
                    ch = min(ch, u2)
            if st == 0 or not ch > cl:
                st = 0
                break
            b2 = legp[i, 3] - rb2  # hole |u| < bb
            bb = math.sqrt(b2) if b2 > 0.0 else -1.0
            qz = oz + legp[i, 2]
            m = 0
            if bb < 0.0:
                al_lo[0], al_hi[0] = cl - qz, ch - qz
                m = 1
            else:
                if min(ch, -bb) > cl:
                    al_lo[m], al_hi[m] = cl - qz, min(ch, -bb) - qz
                    m += 1
                if ch > max(cl, bb):
                    al_lo[m], al_hi[m] = max(cl, bb) - qz, ch - qz
                    m += 1
            k = _intersect(cur_lo, cur_hi, k, al_lo, al_hi, m, tmp_lo, tmp_hi) if m else 0
            if k == 0:
                st = 0
                break
        if st == 0:
            k = 0
        out_n[n] = k
        for q in range(k):
            out_lo[n, q] = cur_lo[q]
            out_hi[n, q] = cur_hi[q]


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
def _tilted_kernel(origins, legp, conep, n_cones, dp, lo, hi, count):  # pragma: no cover
    """:func:`_tilted_set` of each line; count −1 flags lines for the general kernel."""
    exact = dp == 0.0
    for n in range(origins.shape[0]):
        if exact:  # a literal 0: the compiler drops the tube branches (about 2× faster)
            a, b, st = _tilted_set(origins[n, 0], origins[n, 1], origins[n, 2], legp, conep,
                                   n_cones, 0.0)
        else:
            a, b, st = _tilted_set(origins[n, 0], origins[n, 1], origins[n, 2], legp, conep,
                                   n_cones, dp)
        if st == 1 and b > a:
            lo[n, 0], hi[n, 0], count[n] = a, b, 1
        else:
            count[n] = -1 if st < 0 else 0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tilted_columns_kernel(origins, legp, cone_ex, cone_in, cone_out, n_cones, pad, lo, hi,
                           count, length, len_in, len_out):  # pragma: no cover - compiled
    """Exact sets and lengths of vertical lines (:func:`_tilted_set`); with ``pad > 0`` also
    the INNER and OUTER set lengths (OUTER first: when it is empty, so are the others). count
    −1 flags lines for the general kernel."""
    bounds = pad > 0.0
    for n in range(origins.shape[0]):
        ox, oy, oz = origins[n, 0], origins[n, 1], origins[n, 2]
        count[n] = 0
        length[n] = 0.0
        if bounds:
            len_in[n] = 0.0
            a, b, st = _tilted_set(ox, oy, oz, legp, cone_out, n_cones, -pad)
            if st < 0:
                count[n] = -1
                continue
            len_out[n] = max(0.0, b - a) if st == 1 else 0.0
            if not (st == 1 and b > a):
                continue
        a, b, st = _tilted_set(ox, oy, oz, legp, cone_ex, n_cones, 0.0)
        if st < 0:
            count[n] = -1
            continue
        if not (st == 1 and b > a):
            continue
        lo[n, 0], hi[n, 0], count[n], length[n] = a, b, 1, b - a
        if bounds:
            a, b, st = _tilted_set(ox, oy, oz, legp, cone_in, n_cones, pad)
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
    axis = next((a for a in range(3) if e[a] == 1.0), None)
    fp = sets.fast_params(pad, mode, axis) if fast and axis is not None else None
    if fp is not None:
        cth, conep = fp
        dp = 0.0 if mode == EXACT else (float(pad) if mode == INNER else -float(pad))
        if axis != 2:  # x / y lines: the hole often splits a leg's set
            return _pieces(sets, origins, conep, dp, axis)
        lo = np.zeros((m, 1))
        hi = np.zeros((m, 1))
        if sets.vertical:
            _vertical_kernel_z(origins, sets.centres, sets.lmin, sets.lmax, sets.cot_theta, dp,
                               lo, hi, count)
        else:
            _tilted_kernel(origins, sets.leg_params, conep, sets.n_cones, dp, lo, hi, count)
        flagged = np.flatnonzero(count < 0)
        if len(flagged) == 0:
            return lo, hi, count
        # lines where a leg's set has two pieces: the piecewise closed-form kernel
        glo, ghi, gn = _pieces(sets, origins[flagged], conep, dp, 2)
        lo = np.pad(lo, ((0, 0), (0, MAX_PIECES - 1)))
        hi = np.pad(hi, ((0, 0), (0, MAX_PIECES - 1)))
        lo[flagged], hi[flagged], count[flagged] = glo, ghi, gn
        return lo, hi, count
    lo = np.zeros((m, MAX_PIECES))
    hi = np.zeros((m, MAX_PIECES))
    _line_sets_kernel(origins, e, sets.centres, sets.lmin, sets.lmax, sets.cone_axes,
                      sets.n_cones, sets.theta_deg, float(pad), int(mode), lo, hi, count)
    return lo, hi, count


def _pieces(sets: LegSets, origins: np.ndarray, conep: np.ndarray, dp: float,
            axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_pieces_kernel` on lines along ``axis`` (coordinates permuted so that it comes
    last); ``(lo, hi, count)`` as :func:`line_sets`."""
    m = origins.shape[0]
    lo, hi = np.zeros((m, MAX_PIECES)), np.zeros((m, MAX_PIECES))
    count = np.zeros(m, dtype=np.int64)
    o = np.ascontiguousarray(origins[:, list(_PERM[axis])])
    _pieces_kernel(o, sets.leg_params_along(axis), conep, sets.n_cones, dp, lo, hi, count)
    return lo, hi, count


def _cone_params(sets: LegSets, cth: np.ndarray, axis: int = 2) -> np.ndarray:
    """(6, 2, 7) cone rows for :func:`_tilted_set`: ``a_x, a_y, a_z, cc, 1/k, k, ±z flag`` with
    ``cc = cos θ'`` (``cth``, tube-adjusted per leg; θ itself for axes ±z) and
    ``k = a_z² − cc²``; coordinates permuted so that ``axis`` is the third (the line's)."""
    out = np.empty((6, 2, 7))
    p = _PERM[axis]
    _cone_rows(sets.cone_axes, p[0], p[1], p[2], np.ascontiguousarray(cth, dtype=float),
               math.cos(math.radians(sets.theta_deg)), out)
    return out


@numba.njit(cache=True, nogil=True)
def _cone_rows(axes, i0, i1, i2, cth, cos_theta, out):  # pragma: no cover - compiled
    """:func:`_cone_params` (compiled: it runs for every tube radius of every map)."""
    for i in range(6):
        for c in range(2):
            ax, ay, az = axes[i, c, i0], axes[i, c, i1], axes[i, c, i2]
            vert = abs(az) >= 1.0 - 1e-12
            if vert:
                ax, ay, az = 0.0, 0.0, (1.0 if az > 0.0 else -1.0)
            cc = cos_theta if vert else cth[i]
            k = az * az - cc * cc
            out[i, c, 0], out[i, c, 1], out[i, c, 2] = ax, ay, az
            out[i, c, 3] = cc
            out[i, c, 4] = 1.0 / k if k != 0.0 else 0.0
            out[i, c, 5] = k
            out[i, c, 6] = 1.0 if vert else 0.0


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
    fp = [sets.fast_params(pad, mode) for mode in ((EXACT, INNER, OUTER) if pad > 0
                                                    else (EXACT,))]
    if fast and all(f is not None for f in fp):
        cone = [f[1] for f in (fp * 3 if len(fp) == 1 else fp)]
        lo, hi = np.zeros((m, 1)), np.zeros((m, 1))
        count = np.zeros(m, dtype=np.int64)
        length = np.empty(m)
        len_in = np.empty(m) if pad > 0 else np.empty(0)
        len_out = np.empty(m) if pad > 0 else np.empty(0)
        if sets.vertical:
            _columns_kernel_z(origins, sets.centres, sets.lmin, sets.lmax, sets.cot_theta,
                              float(pad), lo, hi, count, length, len_in, len_out)
        else:
            _tilted_columns_kernel(origins, sets.leg_params, cone[0], cone[1], cone[2],
                                   sets.n_cones, float(pad), lo, hi, count, length, len_in,
                                   len_out)
        flagged = np.flatnonzero(count < 0)
        if len(flagged):  # two-piece lines: the piecewise closed-form kernel for those
            sub = origins[flagged]
            glo, ghi, gn = _pieces(sets, sub, cone[0], 0.0, 2)
            lo = np.pad(lo, ((0, 0), (0, MAX_PIECES - 1)))
            hi = np.pad(hi, ((0, 0), (0, MAX_PIECES - 1)))
            lo[flagged], hi[flagged], count[flagged] = glo, ghi, gn
            g = np.empty(len(flagged))
            _set_lengths(glo, ghi, gn, g)
            length[flagged] = g
            if pad > 0:
                for out, c, dp in ((len_in, cone[1], float(pad)),
                                   (len_out, cone[2], -float(pad))):
                    _set_lengths(*_pieces(sets, sub, c, dp, 2), g)
                    out[flagged] = g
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
