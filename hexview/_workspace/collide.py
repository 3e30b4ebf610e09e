"""Collisions in translation space at a fixed orientation (workspace maps and the live cloud).

At a fixed orientation a platform body only translates, so for a convex platform body P and a
convex fixed body F the poses where they overlap are exactly the convex obstacle
``C = conv{f − (R·p + home)}`` (Minkowski difference of their vertices). For a translation T,
``s(T) = max_k (n_k·T + d_k)`` over C's facet planes is the exact signed gap when T is inside
C (a point's depth in a convex polytope is its distance to the nearest facet) and a lower bound
of the gap outside (each plane separates). Only translations in the thin band
``0 ≤ s < clearance`` — and pairs without such a bound (legs against bodies, non-convex
meshes), where the broad-phase bound does not clear them — need an fcl query.

Columns of the exact map are restricted by *marching* along their centre lines with the
Lipschitz bound of the margin in z (:func:`restrict_columns`).
"""

from __future__ import annotations

import numba
import numpy as np

from hexview.geometry import Geometry

#: Step (mm) below which the march along a column stops refining a boundary.
MARCH_TOL = 0.02
#: Obstacle bounds are evaluated up to this many strokes (beyond, the pose is far clear: the
#: cloud's colour is the normalised geometric margin there, ≤ 1 stroke).
_CAP_STROKES = 1.0


def _obstacles(geom: Geometry, orientation) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Pair index → (normals (K, 3), offsets (K,)) of C for convex moving–fixed body pairs."""
    from scipy.spatial import ConvexHull

    from hexview.collision import _model
    from hexview.kinematics import rotation_from_angles

    scene = _model(geom).scene
    rot = rotation_from_angles(np.asarray(orientation, float))
    out = {}
    for p, pair in enumerate(scene.pairs):
        if pair.a[0] != "body" or pair.b[0] != "body":
            continue
        ka, kb = pair.a[1], pair.b[1]
        if not (scene.convex[ka] and scene.convex[kb]):
            continue
        mov, fix = (ka, kb) if scene.bodies[ka].moving else (kb, ka)
        lm, lf = scene.local[mov], scene.local[fix]
        vm = np.asarray(scene.bodies[mov].mesh.vertices) @ lm[:3, :3].T + lm[:3, 3]
        vm = vm @ rot.T + [0.0, 0.0, geom.home_z]
        vf = np.asarray(scene.bodies[fix].mesh.vertices) @ lf[:3, :3].T + lf[:3, 3]
        hull = ConvexHull((vf[:, None, :] - vm[None, :, :]).reshape(-1, 3))
        out[p] = (hull.equations[:, :3].copy(), hull.equations[:, 3].copy())
    return out


@numba.njit(cache=True, nogil=True)
def _max_plane_kernel(pts, normals, offsets, out):  # pragma: no cover - compiled
    """out[n] = max_k (normals[k]·pts[n] + offsets[k]) (single-threaded: no BLAS threads)."""
    for n in range(pts.shape[0]):
        x, y, z = pts[n, 0], pts[n, 1], pts[n, 2]
        best = -np.inf
        for k in range(normals.shape[0]):
            v = normals[k, 0] * x + normals[k, 1] * y + normals[k, 2] * z + offsets[k]
            if v > best:
                best = v
        out[n] = best


def max_plane(pts: np.ndarray, planes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Signed distance bound of points to a convex polytope given by its facet planes."""
    out = np.empty(len(pts))
    _max_plane_kernel(np.ascontiguousarray(pts, dtype=float), planes[0], planes[1], out)
    return out


def _fixed_hulls(scene) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Body index → facet planes (base frame) of each convex fixed body."""
    from scipy.spatial import ConvexHull

    out = {}
    for k, b in enumerate(scene.bodies):
        if not b.moving and scene.convex[k]:
            m = scene.local[k]
            v = np.asarray(b.mesh.vertices) @ m[:3, :3].T + m[:3, 3]
            eq = ConvexHull(v).equations
            out[k] = (eq[:, :3].copy(), eq[:, 3].copy())
    return out


@numba.njit(cache=True, nogil=True)
def _plane_max(planes, count, x, y, z, cap):  # pragma: no cover - compiled
    """(max_k plane_k(x, y, z), its k); stops early once a value reaches ``cap`` (then the
    result is only known to be ≥ cap, which is all the callers need there)."""
    best = -np.inf
    arg = 0
    for k in range(count):
        v = planes[k, 0] * x + planes[k, 1] * y + planes[k, 2] * z + planes[k, 3]
        if v > best:
            best, arg = v, k
            if v >= cap:
                break
    return best, arg


@numba.njit(cache=True, nogil=True)
def _on_facet(planes, count, k, x, y, z, sd):  # pragma: no cover - compiled
    """True when the foot of (x, y, z) on facet k lies on the polytope: then sd is its exact
    distance to it (the nearest point is inside that facet)."""
    fx = x - sd * planes[k, 0]
    fy = y - sd * planes[k, 1]
    fz = z - sd * planes[k, 2]
    for j in range(count):
        if planes[j, 0] * fx + planes[j, 1] * fy + planes[j, 2] * fz + planes[j, 3] > 1e-9:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _decide_kernel(pts, lb, rot, base, plat, home_z, body_len, clear, cap, exact_bound,
                   pair_radius, radii, obs_pair, obs_planes, obs_count, hull_pair, hull_leg,
                   hull_kind, hull_planes, hull_count, body, need):  # pragma: no cover - compiled
    """Per translation: decide every pair from its bounds where possible (see
    :func:`collision_margin_at`); ``lb`` is overwritten with the per-pair values to hand to the
    branch and bound where ``need``."""
    n_pairs = lb.shape[1]
    ub = np.empty(n_pairs)
    for n in range(pts.shape[0]):
        x, y, z = pts[n, 0], pts[n, 1], pts[n, 2]
        for p in range(n_pairs):
            lb[n, p] -= clear[p]
            ub[p] = np.inf
        for o in range(obs_pair.shape[0]):
            p = obs_pair[o]
            sd, k = _plane_max(obs_planes[o], obs_count[o], x, y, z, cap)
            lb[n, p] = max(lb[n, p], sd - clear[p])  # both are lower bounds
            if sd < 0.0:  # inside the convex obstacle: sd is the exact gap
                ub[p] = sd - clear[p]
            elif sd < clear[p] and _on_facet(obs_planes[o], obs_count[o], k, x, y, z, sd):
                ub[p] = sd - clear[p]  # nearest point inside facet k: sd is exact, too close
        for h in range(hull_pair.shape[0]):
            p, i, kd = hull_pair[h], hull_leg[h], hull_kind[h]
            px, py, pz = plat[i, 0], plat[i, 1], plat[i, 2]
            lx = x + rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz - base[i, 0]
            ly = y + rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz - base[i, 1]
            lz = z + home_z + rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz - base[i, 2]
            f = 1.0 if kd == 0 else body_len / np.sqrt(lx * lx + ly * ly + lz * lz)
            sd, _ = _plane_max(hull_planes[h], hull_count[h], base[i, 0] + f * lx,
                               base[i, 1] + f * ly, base[i, 2] + f * lz, 0.0)
            if sd < 0.0:  # the capsule's far end is inside the convex fixed body
                ub[p] = min(ub[p], sd - radii[kd] - clear[p])
        best = np.inf
        all_decided = True
        for p in range(n_pairs):
            v = lb[n, p]
            decided = (v >= 0.0 or ub[p] < 0.0
                       or (exact_bound[p] and v + clear[p] + pair_radius[p] > 0.0))
            if ub[p] < 0.0:
                v = ub[p]
            if decided:
                best = min(best, v)
                lb[n, p] = v
            else:
                all_decided = False
        if best < 0.0 or all_decided:
            body[n] = best
            need[n] = False
        else:
            need[n] = True


def _decide_tables(geom: Geometry, scene, obstacles) -> tuple:
    """Padded plane tables for :func:`_decide_kernel` (cached on the scene per orientation)."""
    hulls = getattr(scene, "_fixed_hulls", None)
    if hulls is None:
        hulls = scene._fixed_hulls = _fixed_hulls(scene)
    hull_rows = [(p, pair.a[1], pair.a[2], hulls[pair.b[1]])
                 for p, pair in enumerate(scene.pairs)
                 if pair.a[0] == "leg" and pair.b[1] in hulls]

    def pad(planes: list) -> tuple[np.ndarray, np.ndarray]:
        k = max([len(n) for n, _ in planes] + [1])
        out = np.zeros((len(planes), k, 4))
        for j, (nrm, off) in enumerate(planes):
            out[j, :len(nrm), :3], out[j, :len(nrm), 3] = nrm, off
        return out, np.array([len(nrm) for nrm, _ in planes], np.int64)

    obs_planes, obs_count = pad(list(obstacles.values()))
    hull_planes, hull_count = pad([h[3] for h in hull_rows])
    i64 = np.int64
    return (np.array(list(obstacles), i64), obs_planes, obs_count,
            np.array([h[0] for h in hull_rows], i64), np.array([h[1] for h in hull_rows], i64),
            np.array([h[2] for h in hull_rows], i64), hull_planes, hull_count)


def collision_margin_at(geom: Geometry, orientation, pts: np.ndarray,
                        obstacles=None) -> np.ndarray:
    """Collision margin (mm, the smaller of ``leg_collision`` and ``body_collision``) of the
    translations ``pts`` (N, 3) at ``orientation``.

    Where ≥ 0, a lower bound of the true margin (the pose is certainly clear); where < 0, an
    upper bound of it (the pose certainly collides): the exact value where an fcl query or a
    convex obstacle gave it, otherwise the depth of a leg's end inside a convex fixed body.
    Both are what a feasibility test and the Lipschitz march need. A pair is decided without
    a query where its bound clears it, where it certainly collides, or where its bound is its
    exact gap (a leg capsule against a fixed box, its axis outside the box)."""
    from hexview.collision import _model
    from hexview.kinematics import rotation_from_angles

    pts = np.ascontiguousarray(np.asarray(pts, float).reshape(-1, 3))
    n = len(pts)
    orientation = tuple(float(a) for a in orientation)
    poses = np.c_[pts, np.broadcast_to(np.asarray(orientation, float), (n, 3))]
    model = _model(geom)
    out = np.full(n, np.inf)
    if model.legs is not None:
        out = model.legs.gaps(poses)[0] - geom.collision.leg_clearance
    scene = model.scene
    if scene is None or n == 0:
        return out
    cache = getattr(scene, "_decide_cache", None)
    if cache is None or cache[0] != orientation:
        obs = obstacles if obstacles is not None else _obstacles(geom, orientation)
        cache = scene._decide_cache = (orientation, _decide_tables(geom, scene, obs))
    spec = geom.collision
    lb = scene.lower_bounds(poses)
    body = np.empty(n)
    need = np.empty(n, dtype=np.bool_)
    _decide_kernel(pts, lb, rotation_from_angles(np.asarray(orientation, float)),
                   geom.base_joints, geom.platform_joints, geom.home_z,
                   spec.body_length if spec.body_radius > 0 else 0.0, scene.clearances,
                   _CAP_STROKES * geom.stroke + float(scene.clearances.max()), scene.exact_bound,
                   scene.pair_radius, np.array(scene.leg_radii, float),
                   *cache[1], body, need)
    if need.any():
        idx = np.flatnonzero(need)
        body[idx] = scene.gaps(poses[idx], feasible_only=True, lb=lb[idx])[0]
    return np.minimum(out, body)


def lipschitz_z(geom: Geometry) -> float:
    """Bound on |d margin / dz| at a fixed orientation: a body moves by |Δz|, a leg's points by
    at most |Δz| times the body capsule's lever ``2·body_length / Lmin`` (≥ 1); a pair of two
    moving things changes by at most the sum."""
    spec = geom.collision
    lever = 1.0
    if spec.body_radius > 0:
        lever = max(1.0, 2.0 * spec.body_length / float(geom.length_min.min()))
    return 2.0 * lever


def restrict_columns(geom: Geometry, orientation, cols: np.ndarray, lo: np.ndarray,
                     hi: np.ndarray, count: np.ndarray, tol: float = MARCH_TOL):
    """Collision-free length of each column's feasible set, by marching up its centre line.

    From z with margin m, the margin keeps its sign over ``|m| / K`` (K = :func:`lipschitz_z`),
    so that stretch is certified (feasible or not) in one step; steps never go below ``tol``,
    so each boundary is placed within ``tol``. Returns ``(length (M,), zmin, zmax, uncertain
    (M,))``: the collision-free length per column, the lowest and highest collision-free z
    reached, and the summed length of ``tol`` steps whose sign was taken from one sample.
    """
    obstacles = _obstacles(geom, orientation) if geom.collision.bodies else {}
    k = lipschitz_z(geom)
    seg_col, seg_a, seg_b = [], [], []
    for j in range(lo.shape[1]):
        on = count > j
        seg_col.append(np.flatnonzero(on))
        seg_a.append(lo[on, j])
        seg_b.append(hi[on, j])
    col = np.concatenate(seg_col)
    z = np.concatenate(seg_a).astype(float)
    end = np.concatenate(seg_b).astype(float)
    length = np.zeros(len(cols))
    uncertain = np.zeros(len(cols))
    zmin, zmax = np.inf, -np.inf
    active = np.flatnonzero(end > z)
    while active.size:
        pts = np.c_[cols[col[active], :2], z[active]]
        m = collision_margin_at(geom, orientation, pts, obstacles)
        step = np.maximum(np.abs(m) / k, tol)
        step = np.minimum(step, end[active] - z[active])
        ok = m >= 0
        np.add.at(length, col[active[ok]], step[ok])
        np.add.at(uncertain, col[active], np.where(np.abs(m) / k < tol, step, 0.0))
        if ok.any():
            zmin = min(zmin, float(z[active[ok]].min()))
            zmax = max(zmax, float((z[active[ok]] + step[ok]).max()))
        z[active] += step
        active = active[end[active] - z[active] > 1e-12]
    return length, zmin, zmax, uncertain
