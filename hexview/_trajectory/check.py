"""The validation kernel: one pass over the samples, exact leg lengths, velocities and
accelerations, every constraint margin, and the per-sample worst margin and violation mask."""

from __future__ import annotations

import numba
import numpy as np

#: Constraint order of the validation (bit ``c * 6 + leg`` of the violation mask).
N_CONSTRAINTS = 7  # stroke_low, stroke_high, base_incl, platform_incl, leg_vel, leg_acc, cmd_legs


# no nnan/ninf fast-math flags: margins start at +inf
@numba.njit(cache=True, nogil=True, fastmath={"contract", "arcp", "afn", "nsz"})
def _check_range(lo, hi, poses, vel, acc, base, plat, home_z, lmin, lmax, base_axes, plat_axes,
                 plat_moving, incl_max_deg, vlim, alim, scales, store, legs_out, ldot_out,
                 lddot_out, worst_norm, worst_code, worst_raw, mask, closest_val, closest_idx,
                 closest_leg):  # pragma: no cover - compiled
    """Samples ``lo <= n < hi``; per sample n (poses, vel, acc in mm, deg, s):

    - ``legs_out, ldot_out, lddot_out[n, i]`` (only when ``store``): L, dL/dt, d²L/dt²
      (exact for the given pose derivatives: l̇ = ṫ + ω×r, l̈ = ẗ + α×r + ω×(ω×r),
      L̈ = u·l̈ + (|l̇|² − L̇²)/L).
    - ``worst_norm[n]``: smallest normalised margin (margin / scales[c]); ``worst_code[n]`` =
      c * 6 + leg (0-based), ``worst_raw[n]`` that margin in its own unit.
    - ``mask[n]``: bit c * 6 + leg set where that margin is negative.
    - ``closest_*[c]``: smallest raw margin of constraint c over these samples, its sample,
      leg.

    Inclination margins need an arccos only where they can matter: the comparison is done on
    cosines (arccos is decreasing), and one arccos per sample gives the worst inclination.
    """
    deg = np.pi / 180.0
    cos_max = np.cos(incl_max_deg * deg)
    closest_cos = np.full(2, 2.0)
    closest_cos_idx = np.zeros(2, np.int64)
    closest_cos_leg = np.zeros(2, np.int64)
    for c in range(6):
        closest_val[c] = np.inf
    m = np.empty(4)
    for n in range(lo, hi):
        x, y, z = poses[n, 0], poses[n, 1], poses[n, 2] + home_z
        a, b, c_ = poses[n, 3] * deg, poses[n, 4] * deg, poses[n, 5] * deg
        ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c_), np.sin(c_)
        r00, r01, r02 = cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa
        r10, r11, r12 = sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa
        r20, r21, r22 = -sb, cb * sa, cb * ca
        # angular velocity ω = ṙz e_z + ṙy Rz e_y + ṙx Rz Ry e_x (rad/s), base frame
        dx, dy, dz = vel[n, 3] * deg, vel[n, 4] * deg, vel[n, 5] * deg
        ex0, ex1, ex2 = r00, r10, r20  # Rz Ry e_x = first column of R
        ey0, ey1 = -sc, cc  # Rz e_y (z component 0)
        wx = dx * ex0 + dy * ey0
        wy = dx * ex1 + dy * ey1
        wz = dx * ex2 + dz
        # angular acceleration α = E θ̈ + θ̇y θ̇z (e_z × Rz e_y) + θ̇x (ω_zy × Rz Ry e_x)
        ddx, ddy, ddz = acc[n, 3] * deg, acc[n, 4] * deg, acc[n, 5] * deg
        qx, qy, qz = dy * ey0, dy * ey1, dz  # ω_zy = θ̇z e_z + θ̇y Rz e_y
        cx = qy * ex2 - qz * ex1
        cy = qz * ex0 - qx * ex2
        cz = qx * ex1 - qy * ex0
        alx = ddx * ex0 + ddy * ey0 + dy * dz * (-ey1) + dx * cx
        aly = ddx * ex1 + ddy * ey1 + dy * dz * ey0 + dx * cy
        alz = ddx * ex2 + ddz + dx * cz
        tvx, tvy, tvz = vel[n, 0], vel[n, 1], vel[n, 2]
        tax, tay, taz = acc[n, 0], acc[n, 1], acc[n, 2]
        best = np.inf
        best_code = 0
        best_raw = 0.0
        bits = np.int64(0)
        min_cos = 2.0
        min_cos_code = 0
        for i in range(6):
            px, py, pz = plat[i, 0], plat[i, 1], plat[i, 2]
            rx = r00 * px + r01 * py + r02 * pz
            ry = r10 * px + r11 * py + r12 * pz
            rz = r20 * px + r21 * py + r22 * pz
            lx = x + rx - base[i, 0]
            ly = y + ry - base[i, 1]
            lz = z + rz - base[i, 2]
            length = np.sqrt(lx * lx + ly * ly + lz * lz)
            ux, uy, uz = lx / length, ly / length, lz / length
            # velocity of the leg vector
            vx = tvx + wy * rz - wz * ry
            vy = tvy + wz * rx - wx * rz
            vz = tvz + wx * ry - wy * rx
            ld = ux * vx + uy * vy + uz * vz
            # ω × r, then ω × (ω × r)
            wrx, wry, wrz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            ax_ = tax + aly * rz - alz * ry + wy * wrz - wz * wry
            ay_ = tay + alz * rx - alx * rz + wz * wrx - wx * wrz
            az_ = taz + alx * ry - aly * rx + wx * wry - wy * wrx
            ldd = ux * ax_ + uy * ay_ + uz * az_ + (vx * vx + vy * vy + vz * vz - ld * ld) / length
            if store:
                legs_out[n, i] = length
                ldot_out[n, i] = ld
                lddot_out[n, i] = ldd
            m[0] = length - lmin[i]
            m[1] = lmax[i] - length
            m[2] = vlim[i] - abs(ld)
            m[3] = alim[i] - abs(ldd)
            for k in range(4):
                cidx = k if k < 2 else k + 2  # 0, 1, 4, 5
                val = m[k]
                if val < 0.0:
                    bits |= np.int64(1) << np.int64(cidx * 6 + i)
                if k < 2:
                    nv = val / scales[cidx]
                elif k == 2:
                    nv = val / vlim[i]
                else:
                    nv = val / alim[i]
                if nv < best:
                    best, best_code, best_raw = nv, cidx * 6 + i, val
                if val < closest_val[cidx]:
                    closest_val[cidx] = val
                    closest_idx[cidx] = n
                    closest_leg[cidx] = i
            cos_b = (lx * base_axes[i, 0] + ly * base_axes[i, 1] + lz * base_axes[i, 2]) / length
            if plat_moving:
                ax, ay, az = plat_axes[i, 0], plat_axes[i, 1], plat_axes[i, 2]
                wpx = r00 * ax + r01 * ay + r02 * az
                wpy = r10 * ax + r11 * ay + r12 * az
                wpz = r20 * ax + r21 * ay + r22 * az
            else:
                wpx, wpy, wpz = 0.0, 0.0, 1.0
            cos_p = (lx * wpx + ly * wpy + lz * wpz) / length
            if cos_b < cos_max:
                bits |= np.int64(1) << np.int64(2 * 6 + i)
            if cos_p < cos_max:
                bits |= np.int64(1) << np.int64(3 * 6 + i)
            if cos_b < min_cos:
                min_cos, min_cos_code = cos_b, 2 * 6 + i
            if cos_p < min_cos:
                min_cos, min_cos_code = cos_p, 3 * 6 + i
            if cos_b < closest_cos[0]:
                closest_cos[0], closest_cos_idx[0], closest_cos_leg[0] = cos_b, n, i
            if cos_p < closest_cos[1]:
                closest_cos[1], closest_cos_idx[1], closest_cos_leg[1] = cos_p, n, i
        incl = incl_max_deg - np.arccos(min(1.0, max(-1.0, min_cos))) / deg
        nv = incl / scales[2]
        if nv < best:
            best, best_code, best_raw = nv, min_cos_code, incl
        worst_norm[n] = best
        worst_code[n] = best_code
        worst_raw[n] = best_raw
        mask[n] = bits
    for k in range(2):
        if hi > lo:
            closest_val[2 + k] = incl_max_deg - np.arccos(
                min(1.0, max(-1.0, closest_cos[k]))) / deg
        closest_idx[2 + k] = closest_cos_idx[k]
        closest_leg[2 + k] = closest_cos_leg[k]


@numba.njit(cache=True, nogil=True, parallel=True)
def check_kernel(poses, vel, acc, base, plat, home_z, lmin, lmax, base_axes, plat_axes,
                 plat_moving, incl_max_deg, vlim, alim, scales, store, legs_out, ldot_out,
                 lddot_out, worst_norm, worst_code, worst_raw, mask, closest_val, closest_idx,
                 closest_leg):  # pragma: no cover - compiled
    """:func:`_check_range` over all samples in chunks, the chunks in parallel threads (each
    writes only its own samples and its own row of ``closest_*``, which are ``(n_chunks, 7)``
    arrays reduced afterwards). On two idle cores this halves the wall time; on a loaded
    machine the threads mostly add CPU time."""
    n = poses.shape[0]
    n_chunks = closest_val.shape[0]
    size = (n + n_chunks - 1) // n_chunks
    for k in numba.prange(n_chunks):
        lo = min(n, k * size)
        hi = min(n, lo + size)
        _check_range(lo, hi, poses, vel, acc, base, plat, home_z, lmin, lmax, base_axes,
                     plat_axes, plat_moving, incl_max_deg, vlim, alim, scales, store, legs_out,
                     ldot_out, lddot_out, worst_norm, worst_code, worst_raw, mask,
                     closest_val[k], closest_idx[k], closest_leg[k])
