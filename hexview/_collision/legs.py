"""Leg–leg clearance: the exact distance between the legs' capsules, compiled and batched.

Each leg has up to two capsules: the *rod* on the whole segment base joint → platform joint and
the *body* from the base joint along the leg, ``body_length`` long. The gap between two
capsules is the distance between their axis segments minus both radii (negative when they
overlap); the segment–segment distance is the closed form of Ericson, *Real-Time Collision
Detection* §5.1.9.

Speed comes from skipping capsule pairs that provably cannot be the closest: each pair has a
fixed direction ``w`` (the direction between its closest points at home); projected on ``w``
both capsules are intervals, and the gap between the intervals is a lower bound on their
distance (projection does not lengthen). A pair is measured exactly only when that bound is
below the smallest gap found so far, which is exact pruning: the result is the true minimum.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hexview._kernels import rotation_zyx_deg

#: Names of the capsule kinds, in kernel order.
KINDS = ("rod", "body")


@numba.njit(cache=True, nogil=True, inline="always")
def seg_dist(px, py, pz, ax, ay, az, qx, qy, qz, bx, by, bz):  # pragma: no cover - compiled
    """Distance between segments p + s·a and q + t·b, s, t in [0, 1] (a, b non-zero)."""
    rx, ry, rz = px - qx, py - qy, pz - qz
    aa = ax * ax + ay * ay + az * az
    ee = bx * bx + by * by + bz * bz
    ab = ax * bx + ay * by + az * bz
    c = ax * rx + ay * ry + az * rz
    f = bx * rx + by * ry + bz * rz
    den = aa * ee - ab * ab
    s = 0.0
    if den > 1e-12 * aa * ee:  # not parallel (else any s; s = 0 as in Ericson)
        s = min(max((ab * f - c * ee) / den, 0.0), 1.0)
    t = (ab * s + f) / ee
    if t < 0.0:
        t = 0.0
        s = min(max(-c / aa, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((ab - c) / aa, 0.0), 1.0)
    wx = rx + ax * s - bx * t
    wy = ry + ay * s - by * t
    wz = rz + az * s - bz * t
    return math.sqrt(wx * wx + wy * wy + wz * wz)


@numba.njit(cache=True, nogil=True)
def leg_gap_kernel(poses, base, plat, home_z, body_len, pairs, combos, radii, wdir, wbase,
                   out, out_code):  # pragma: no cover - compiled
    """``out[n]``: smallest capsule gap between two different legs at pose n (mm);
    ``out_code[n] = p * 4 + c``: pair ``pairs[p] = (i, j)`` and combo ``combos[c] =
    (kind_i, kind_j)``. ``wdir[p]`` is pair p's pruning direction, ``wbase[p] = (w·b_i,
    w·b_j)``."""
    lx = np.empty(6)
    ly = np.empty(6)
    lz = np.empty(6)
    frac = np.empty((6, 2))
    n_combo = combos.shape[0]
    rmax2 = 2.0 * max(radii[combos[0, 0]], radii[combos[-1, 1]])
    for n in range(poses.shape[0]):
        x, y, z = poses[n, 0], poses[n, 1], poses[n, 2] + home_z
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_zyx_deg(
            poses[n, 3], poses[n, 4], poses[n, 5])
        for i in range(6):
            px, py, pz = plat[i, 0], plat[i, 1], plat[i, 2]
            lx[i] = x + r00 * px + r01 * py + r02 * pz - base[i, 0]
            ly[i] = y + r10 * px + r11 * py + r12 * pz - base[i, 1]
            lz[i] = z + r20 * px + r21 * py + r22 * pz - base[i, 2]
            frac[i, 0] = 1.0
            if body_len > 0.0:
                frac[i, 1] = body_len / math.sqrt(lx[i] * lx[i] + ly[i] * ly[i] + lz[i] * lz[i])
        best = np.inf
        code = 0
        for p in range(pairs.shape[0]):
            i, j = pairs[p, 0], pairs[p, 1]
            wx, wy, wz = wdir[p, 0], wdir[p, 1], wdir[p, 2]
            wi = wx * lx[i] + wy * ly[i] + wz * lz[i]
            wj = wx * lx[j] + wy * ly[j] + wz * lz[j]
            # one bound for the whole pair: every capsule of a leg lies within its rod's
            # interval (body_length < the shortest leg), widened by the larger radius
            lo_i, hi_i = wbase[p, 0] + min(wi, 0.0), wbase[p, 0] + max(wi, 0.0)
            lo_j, hi_j = wbase[p, 1] + min(wj, 0.0), wbase[p, 1] + max(wj, 0.0)
            if max(lo_j - hi_i, lo_i - hi_j) - rmax2 >= best:
                continue
            for c in range(n_combo):
                ki, kj = combos[c, 0], combos[c, 1]
                rsum = radii[ki] + radii[kj]
                fi, fj = frac[i, ki], frac[j, kj]
                ei, ej = fi * wi, fj * wj
                lo_i, hi_i = wbase[p, 0] + min(ei, 0.0), wbase[p, 0] + max(ei, 0.0)
                lo_j, hi_j = wbase[p, 1] + min(ej, 0.0), wbase[p, 1] + max(ej, 0.0)
                if max(lo_j - hi_i, lo_i - hi_j) - rsum >= best:
                    continue
                g = seg_dist(base[i, 0], base[i, 1], base[i, 2],
                             fi * lx[i], fi * ly[i], fi * lz[i],
                             base[j, 0], base[j, 1], base[j, 2],
                             fj * lx[j], fj * ly[j], fj * lz[j]) - rsum
                if g < best:
                    best = g
                    code = p * 4 + c
        out[n] = best
        out_code[n] = code


def _closest_dir(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Unit vector between the closest points of two segments (any unit vector if they meet)."""
    ss = np.linspace(0.0, 1.0, 201)
    pa = a0 + ss[:, None] * (a1 - a0)
    pb = b0 + ss[:, None] * (b1 - b0)
    d = pa[:, None, :] - pb[None, :, :]
    k = np.unravel_index(np.argmin((d * d).sum(-1)), d.shape[:2])
    v = d[k]
    nv = np.linalg.norm(v)
    if nv < 1e-9:  # touching at home: any direction is a valid (weak) bound
        v = np.cross(a1 - a0, b1 - b0)
        nv = np.linalg.norm(v)
        if nv < 1e-12:
            return np.array([1.0, 0.0, 0.0])
    return v / nv


class LegCapsules:
    """Precomputed pair tables of a geometry's leg capsules (see :func:`leg_gap_kernel`)."""

    def __init__(self, geom, rod_radius: float, body_radius: float, body_length: float):
        kinds = [k for k, r in enumerate((rod_radius, body_radius)) if r > 0]
        self.radii = np.array([rod_radius, body_radius])
        self.body_length = float(body_length) if body_radius > 0 else 0.0
        # body-body first: near the base joints it is usually the binding combo
        self.combos = np.array(sorted(((ki, kj) for ki in kinds for kj in kinds),
                                      key=lambda c: -(c[0] + c[1])), dtype=np.int64)
        base = geom.base_joints
        q = geom.platform_joints + [0.0, 0.0, geom.home_z]
        rows = []
        for i in range(6):
            for j in range(i + 1, 6):
                w = _closest_dir(base[i], q[i], base[j], q[j])
                lo_i = min(w @ base[i], w @ q[i])
                hi_j = max(w @ base[j], w @ q[j])
                rows.append((lo_i - hi_j, i, j, w))
        rows.sort(key=lambda r: r[0])  # closest pairs first: they set `best` early
        self.pairs = np.array([(i, j) for _, i, j, _ in rows], dtype=np.int64)
        self.wdir = np.array([w for *_, w in rows])
        self.wbase = np.array([(w @ base[i], w @ base[j]) for _, i, j, w in rows])
        self.base = np.ascontiguousarray(base)
        self.plat = np.ascontiguousarray(geom.platform_joints)
        self.home_z = float(geom.home_z)

    def gaps(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest gap (mm) and its code for each of the ``(N, 6)`` poses."""
        n = flat.shape[0]
        out = np.empty(n)
        code = np.empty(n, np.int64)
        leg_gap_kernel(flat, self.base, self.plat, self.home_z, self.body_length, self.pairs,
                       self.combos, self.radii, self.wdir, self.wbase, out, code)
        return out, code

    def describe(self, code: int) -> tuple[int, str, int, str]:
        """``(leg i 1..6, its kind, leg j 1..6, its kind)`` of a kernel code."""
        p, c = divmod(int(code), 4)
        i, j = self.pairs[p]
        ki, kj = self.combos[c]
        return int(i) + 1, KINDS[ki], int(j) + 1, KINDS[kj]
