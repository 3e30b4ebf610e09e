"""Orientation workspace at fixed positions: how far the platform can tilt along (rx, ry) rays.

A *tilt ray* from ``(rx, ry) = (0, 0)`` in direction φ is ``(rx, ry) = τ·(cos φ, sin φ)`` at a
fixed ``rz``. Its limit is the first infeasible τ found by stepping outward (``coarse`` deg
steps, so infeasible gaps narrower than a step can be skipped), refined by bisection to ``tol``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from hexview._kernels import rotation_zyx_deg
from hexview.geometry import Geometry

__all__ = ["ray_limits"]


@numba.njit(cache=True, nogil=True, inline="always")
def _feasible(x, y, z, rx, ry, rz, base, plat, lmin, lmax, base_axes, plat_axes, moving,
              cos_t):  # pragma: no cover - compiled
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_zyx_deg(rx, ry, rz)
    for i in range(6):
        px, py, pz = plat[i, 0], plat[i, 1], plat[i, 2]
        lx = x + r00 * px + r01 * py + r02 * pz - base[i, 0]
        ly = y + r10 * px + r11 * py + r12 * pz - base[i, 1]
        lz = z + r20 * px + r21 * py + r22 * pz - base[i, 2]
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        if length < lmin[i] or length > lmax[i]:
            return False
        if lx * base_axes[i, 0] + ly * base_axes[i, 1] + lz * base_axes[i, 2] < length * cos_t:
            return False
        if moving == 1:
            ax, ay, az = plat_axes[i, 0], plat_axes[i, 1], plat_axes[i, 2]
            wx = r00 * ax + r01 * ay + r02 * az
            wy = r10 * ax + r11 * ay + r12 * az
            wz = r20 * ax + r21 * ay + r22 * az
            if lx * wx + ly * wy + lz * wz < length * cos_t:
                return False
        elif moving == 0 and lz < length * cos_t:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _ray_kernel(pos, dirs, rz, base, plat, lmin, lmax, base_axes, plat_axes, moving, cos_t,
                coarse, top, n_bisect, out):  # pragma: no cover - compiled
    n_steps = int(math.ceil(top / coarse))
    for n in range(pos.shape[0]):
        x, y, z = pos[n, 0], pos[n, 1], pos[n, 2]
        if not _feasible(x, y, z, 0.0, 0.0, rz, base, plat, lmin, lmax, base_axes, plat_axes,
                         moving, cos_t):
            for d in range(dirs.shape[0]):
                out[n, d] = np.nan
            continue
        for d in range(dirs.shape[0]):
            cx, cy = dirs[d, 0], dirs[d, 1]
            lo = 0.0
            hi = -1.0
            for k in range(1, n_steps + 1):
                t = min(k * coarse, top)
                if _feasible(x, y, z, t * cx, t * cy, rz, base, plat, lmin, lmax, base_axes,
                             plat_axes, moving, cos_t):
                    lo = t
                else:
                    hi = t
                    break
            if hi < 0.0:
                out[n, d] = top
                continue
            for _ in range(n_bisect):
                mid = 0.5 * (lo + hi)
                if _feasible(x, y, z, mid * cx, mid * cy, rz, base, plat, lmin, lmax,
                             base_axes, plat_axes, moving, cos_t):
                    lo = mid
                else:
                    hi = mid
            out[n, d] = lo


def ray_limits(
    geom: Geometry,
    positions: np.ndarray,
    directions_deg: np.ndarray,
    rz: float = 0.0,
    coarse: float = 1.0,
    top: float = 90.0,
    tol: float = 1e-3,
) -> np.ndarray:
    """Largest feasible tilt τ (deg) along each ray, ``(N, D)``; NaN where (0, 0, rz) is infeasible.

    Parameters
    ----------
    geom : Geometry
    positions : (N, 3) array, mm
        Pose translations (x, y, z) relative to home.
    directions_deg : (D,) array, deg
        Ray directions φ in the (rx, ry) plane.
    rz : float, deg
    coarse : float, deg
        Outward step of the bracketing stage.
    top : float, deg
        Largest tilt searched; rays still feasible there report ``top``.
    tol : float, deg
        Bisection tolerance.
    """
    pos = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, 3))
    phi = np.radians(np.asarray(directions_deg, dtype=float).reshape(-1))
    dirs = np.ascontiguousarray(np.stack([np.cos(phi), np.sin(phi)], axis=1))
    # 0: platform joints against global +z; 1: moving platform axes; 2: no platform cone
    moving = 2 if not geom.platform_inclination else int(geom.platform_axes is not None)
    plat_axes = geom.platform_axes if moving == 1 else np.zeros((6, 3))
    n_bisect = max(0, int(math.ceil(math.log2(coarse / tol))))
    out = np.empty((pos.shape[0], dirs.shape[0]))
    pos_abs = pos + np.array([0.0, 0.0, geom.home_z])
    _ray_kernel(pos_abs, dirs, float(rz), geom.base_joints, geom.platform_joints,
                np.ascontiguousarray(geom.length_min), np.ascontiguousarray(geom.length_max),
                geom.base_axes, plat_axes, moving, math.cos(math.radians(geom.max_inclination)),
                float(coarse), float(top), n_bisect, out)
    return out
