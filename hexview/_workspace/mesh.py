"""Boundary surface of a sampled field by marching tetrahedra (no scikit-image needed).

Each grid cube is split into the 6 tetrahedra of the Freudenthal (Kuhn) triangulation, which is
consistent across neighbouring cubes, and every surface vertex is keyed by the grid edge it lies
on, so the surface is closed and edge-manifold wherever the field is negative on the grid border.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import permutations

import numpy as np

__all__ = ["marching_tetrahedra"]

# Freudenthal tetrahedra: walk from corner 000 to 111 adding one unit axis step at a time.
_AXIS_STEP = np.eye(3, dtype=np.int64)
_TETS = np.array([
    [np.zeros(3, int), _AXIS_STEP[p[0]], _AXIS_STEP[p[0]] + _AXIS_STEP[p[1]], np.ones(3, int)]
    for p in permutations(range(3))
])  # (6, 4, 3) corner offsets


def _case_table() -> dict[int, list[tuple[tuple[int, int], ...]]]:
    """mask of inside vertices -> triangles, each as three (vertex, vertex) tet edges."""
    table: dict[int, list[tuple[tuple[int, int], ...]]] = {}
    for mask in range(16):
        inside = [v for v in range(4) if mask >> v & 1]
        outside = [v for v in range(4) if not mask >> v & 1]
        if len(inside) in (1, 3):
            a = inside[0] if len(inside) == 1 else outside[0]
            others = [v for v in range(4) if v != a]
            table[mask] = [tuple((a, b) for b in others)]
        elif len(inside) == 2:
            (a, b), (c, d) = inside, outside
            table[mask] = [((a, c), (a, d), (b, d)), ((a, c), (b, d), (b, c))]
    return table


_CASES = _case_table()


def marching_tetrahedra(
    values: np.ndarray,
    origin: np.ndarray,
    step: float,
    func: Callable[[np.ndarray], np.ndarray] | None = None,
    refine: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the surface ``func = 0`` between grid samples ``values`` (inside: > 0).

    Parameters
    ----------
    values : (nx, ny, nz) array
        Field at the grid points ``origin + step·(i, j, k)``.
    origin : (3,) array, mm
    step : float, mm
    func : callable, optional
        The field itself, ``(M, 3) -> (M,)``; when given, each surface vertex is moved from the
        linear interpolate onto the surface by ``refine`` false-position (Illinois) steps.
    refine : int

    Returns
    -------
    vertices : (V, 3) array, mm
    faces : (F, 3) int array, wound counter-clockwise seen from outside.
    """
    nx, ny, nz = values.shape
    inside = values > 0
    flat = values.reshape(-1)
    # cubes with mixed corners
    c = inside[:-1, :-1, :-1].astype(np.int8)
    tot = np.zeros_like(c)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                tot += inside[dx:nx - 1 + dx, dy:ny - 1 + dy, dz:nz - 1 + dz]
    cubes = np.argwhere((tot > 0) & (tot < 8))
    if cubes.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    corners = cubes[:, None, None, :] + _TETS[None]  # (C, 6, 4, 3)
    ids = ((corners[..., 0] * ny + corners[..., 1]) * nz + corners[..., 2]).reshape(-1, 4)
    bits = inside.reshape(-1)[ids]
    masks = (bits * np.array([1, 2, 4, 8])).sum(axis=1)
    tri_edges = []  # (T, 3, 2) global vertex ids of the grid edges
    tri_inout = []  # (T, 2) a (inside, outside) vertex pair to orient the triangle
    for mask, tris in _CASES.items():
        sel = ids[masks == mask]
        if sel.size == 0:
            continue
        inside_v = next(v for v in range(4) if mask >> v & 1)
        outside_v = next(v for v in range(4) if not mask >> v & 1)
        for tri in tris:
            tri_edges.append(np.stack([sel[:, list(e)] for e in tri], axis=1))
            tri_inout.append(sel[:, [inside_v, outside_v]])
    edges = np.concatenate(tri_edges)
    inout = np.concatenate(tri_inout)
    a, b = edges.min(axis=2), edges.max(axis=2)
    n_tot = nx * ny * nz
    keys, inverse = np.unique((a * n_tot + b).reshape(-1), return_inverse=True)
    faces = inverse.reshape(-1, 3)
    ea, eb = keys // n_tot, keys % n_tot

    def coords(vid: np.ndarray) -> np.ndarray:
        i, rem = np.divmod(vid, ny * nz)
        j, k = np.divmod(rem, nz)
        return np.asarray(origin, float) + step * np.stack([i, j, k], axis=1)

    pa, pb = coords(ea), coords(eb)
    fa, fb = flat[ea], flat[eb]
    verts = _edge_roots(pa, pb, fa, fb, func, refine)
    # orient: the normal must point from the inside vertex to the outside one
    p0, p1, p2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    outward = coords(inout[:, 1]) - coords(inout[:, 0])
    flip = np.einsum("ij,ij->i", normal, outward) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return verts, faces


def _edge_roots(pa, pb, fa, fb, func, refine):
    """Points where the field crosses zero on segments pa→pb (fa, fb of opposite sign)."""
    lo, hi = np.zeros(len(fa)), np.ones(len(fa))
    flo, fhi = fa.copy(), fb.copy()
    t = flo / (flo - fhi)
    if func is None:
        return pa + t[:, None] * (pb - pa)
    side = np.zeros(len(fa), dtype=np.int8)
    for _ in range(refine):
        ft = func(pa + t[:, None] * (pb - pa))
        same_lo = np.sign(ft) == np.sign(flo)
        lo = np.where(same_lo, t, lo)
        flo = np.where(same_lo, ft, flo)
        hi = np.where(same_lo, hi, t)
        fhi = np.where(same_lo, fhi, ft)
        # Illinois: halve the stale end's value so the bracket keeps shrinking from both sides
        fhi = np.where(same_lo & (side == 1), 0.5 * fhi, fhi)
        flo = np.where(~same_lo & (side == -1), 0.5 * flo, flo)
        side = np.where(same_lo, 1, -1).astype(np.int8)
        denom = flo - fhi
        t = np.where(denom != 0, lo + (hi - lo) * flo / np.where(denom != 0, denom, 1), lo)
        t = np.clip(t, lo, hi)
    return pa + t[:, None] * (pb - pa)
