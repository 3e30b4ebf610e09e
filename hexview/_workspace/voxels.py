"""Voxel-stratified sample selection and near-nearest-neighbour lookup, in O(N) compiled passes.

Used to colour a large cloud by an expensive per-point value (the max tilt): evaluate it at one
point per occupied voxel and give every other point the value of the nearest of the samples in
its own and the 26 neighbouring voxels.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["nearest_sample_values", "voxel_samples"]


@numba.njit(cache=True, nogil=True)
def _reps_kernel(points, lo, size, dims, key, rep, vid):  # pragma: no cover - compiled
    """``vid[n]`` = voxel of point n; ``rep[v]`` = the point of voxel v with the smallest key
    (a uniform random choice when the keys are i.i.d. uniform); returns the occupied count."""
    best = np.full(rep.shape[0], np.inf)
    rep[:] = -1
    occupied = 0
    for n in range(points.shape[0]):
        v = 0
        for a in range(3):
            i = int((points[n, a] - lo[a]) / size)
            i = min(max(i, 0), dims[a] - 1)
            v = v * dims[a] + i
        vid[n] = v
        if rep[v] < 0:
            occupied += 1
        if key[n] < best[v]:
            best[v] = key[n]
            rep[v] = n
    return occupied


@numba.njit(cache=True, nogil=True)
def _nearest_kernel(points, samples, values, slot, vid, dims, lo, size,
                    out):  # pragma: no cover - compiled
    """``out[n]`` = value of the nearest sample among the voxels adjacent to point n's; a
    neighbour voxel is skipped when its cube is no nearer than the best sample so far."""
    ny, nz = dims[1], dims[2]
    for n in range(points.shape[0]):
        v = vid[n]
        k = v % nz
        j = (v // nz) % ny
        i = v // (ny * nz)
        px, py, pz = points[n, 0], points[n, 1], points[n, 2]
        # distances to the low / high faces of the own voxel, per axis
        fx0 = px - (lo[0] + i * size)
        fy0 = py - (lo[1] + j * size)
        fz0 = pz - (lo[2] + k * size)
        fx1, fy1, fz1 = size - fx0, size - fy0, size - fz0
        s = slot[v]  # the own voxel always holds a sample
        dx, dy, dz = px - samples[s, 0], py - samples[s, 1], pz - samples[s, 2]
        best = dx * dx + dy * dy + dz * dz
        val = values[s]
        for di in range(-1, 2):
            ii = i + di
            if ii < 0 or ii >= dims[0]:
                continue
            gx = 0.0 if di == 0 else (fx0 if di < 0 else fx1)
            gx *= gx
            for dj in range(-1, 2):
                jj = j + dj
                if jj < 0 or jj >= ny:
                    continue
                gy = 0.0 if dj == 0 else (fy0 if dj < 0 else fy1)
                gxy = gx + gy * gy
                if gxy >= best:
                    continue
                for dk in range(-1, 2):
                    kk = k + dk
                    if kk < 0 or kk >= nz or (di == 0 and dj == 0 and dk == 0):
                        continue
                    gz = 0.0 if dk == 0 else (fz0 if dk < 0 else fz1)
                    if gxy + gz * gz >= best:
                        continue
                    s = slot[(ii * ny + jj) * nz + kk]
                    if s < 0:
                        continue
                    dx = px - samples[s, 0]
                    dy = py - samples[s, 1]
                    dz = pz - samples[s, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < best:
                        best = d2
                        val = values[s]
        out[n] = val


class VoxelSamples:
    """One sample point per occupied voxel of a cubic grid.

    Attributes
    ----------
    index : (S,) int array
        Indices into the input points of the samples, one per occupied voxel.
    slot : (V,) int array
        Per voxel of the dense grid, the sample's position in ``index`` (−1 when empty).
    vid : (N,) int array
        Voxel of each input point.
    dims : (3,) int array
        Grid size; voxel ``(i, j, k)`` has id ``(i·dims[1] + j)·dims[2] + k``.
    size : float
        Voxel edge, in the points' unit.

    origin : (3,) array
        Low corner of voxel (0, 0, 0).
    """

    def __init__(self, index, slot, vid, dims, size, origin) -> None:
        self.index, self.slot, self.vid, self.dims, self.size = index, slot, vid, dims, size
        self.origin = origin


def voxel_samples(points: np.ndarray, n: int, volume: float | None = None,
                  seed: int = 0) -> VoxelSamples:
    """About ``n`` well-spread samples of ``points`` (N, 3): one random point per voxel.

    The voxel edge starts at ``(volume / n)^(1/3)`` (``volume`` defaults to the bounding box's)
    and is rescaled up to four times until the occupied count is within 5 % of ``n``.
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    rng = np.random.default_rng(seed)
    key = rng.random(len(pts))
    lo = pts.min(axis=0)
    span = np.maximum(pts.max(axis=0) - lo, 1e-12)
    vol = float(volume) if volume and volume > 0 else float(np.prod(span))
    size = (vol / max(n, 1)) ** (1.0 / 3.0)
    vid = np.empty(len(pts), dtype=np.int64)
    for _ in range(5):
        size = max(size, float(span.max()) / 512.0)
        dims = np.minimum(np.floor(span / size).astype(np.int64) + 1, 512)
        rep = np.empty(int(np.prod(dims)), dtype=np.int64)
        k = _reps_kernel(pts, lo, size, dims, key, rep, vid)
        if abs(k - n) <= 0.05 * n:
            break
        size *= (k / n) ** (1.0 / 3.0)
    occupied = rep >= 0
    slot = np.full(rep.shape[0], -1, dtype=np.int64)
    slot[occupied] = np.arange(int(occupied.sum()))
    return VoxelSamples(rep[occupied], slot, vid, dims, size, lo)


def nearest_sample_values(points: np.ndarray, vs: VoxelSamples, values: np.ndarray) -> np.ndarray:
    """Every point gets the value of the nearest sample among its own and the 26 neighbouring
    voxels (the true nearest sample unless a nearer one sits two voxels away, which needs the
    point near a corner of a voxel whose sample is far); (N,) array."""
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    out = np.empty(len(pts))
    _nearest_kernel(pts, np.ascontiguousarray(pts[vs.index]),
                    np.ascontiguousarray(values, dtype=float), vs.slot, vs.vid, vs.dims, vs.origin,
                    float(vs.size), out)
    return out

