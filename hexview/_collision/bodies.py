"""Mesh clearances through python-fcl: bodies against bodies and legs against bodies.

Convex meshes become ``fcl.Convex`` (GJK/EPA: a signed distance, negative = penetration depth);
other meshes become ``fcl.BVHModel`` (OBB-RSS tree), whose distance is unsigned, so for them a
penetration is measured with trimesh's signed distance (the deepest vertex, or the deepest
point on a leg's axis, inside the other mesh). Legs are ``fcl.Capsule``.

Broad phase (conservative, so results stay exact): every pair gets a cheap lower bound on its
gap per pose (a moving body's bounding sphere against a fixed body's box, spheres against leg
segments, leg segments' coordinate intervals against boxes). Exact queries then run in the
order of those bounds and stop once the next bound cannot beat the smallest gap found
(branch and bound); a feasibility check stops at the first pair proven closer than allowed,
and skips every pair whose bound already clears it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexview._collision.spec import Body, CollisionSpec

_AXIS_SAMPLES = 33


def _fcl():
    try:
        import fcl
    except ImportError:
        raise ImportError(
            "mesh collisions ([[body]] in the geometry file) need python-fcl: "
            "pip install 'hexview[collision]'") from None
    return fcl


@dataclass(frozen=True)
class Pair:
    """Two things that can touch: ``a`` / ``b`` are ``("body", k)`` or ``("leg", i, kind)``
    with kind 0 = rod, 1 = body; ``clearance`` the larger of their clearances (mm)."""

    a: tuple
    b: tuple
    clearance: float


def _rot_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z to the unit vector d (Rodrigues; scalar code: it runs per query)."""
    x, y, z = float(d[0]), float(d[1]), float(d[2])
    if z < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = 1.0 / (1.0 + z)  # axis (−y, x, 0)/s, angle with cos z: R = I + K + K²/(1 + z)
    return np.array([[1.0 - k * x * x, -k * x * y, x],
                     [-k * x * y, 1.0 - k * y * y, y],
                     [-x, -y, z]])


class BodyScene:
    """The fcl objects, pairs and broad-phase data of a geometry's bodies and leg capsules."""

    def __init__(self, geom, spec: CollisionSpec):
        fcl = _fcl()
        from trimesh.collision import mesh_to_BVH, mesh_to_convex

        self.fcl = fcl
        self.geom = geom
        self.spec = spec
        self.bodies: tuple[Body, ...] = spec.bodies
        self.convex = [bool(b.mesh.is_convex) for b in self.bodies]
        self.objects = []
        self.local = []  # 4x4 mesh -> frame
        self.sphere_c = []  # bounding sphere centre in the frame (not the mesh) coordinates
        self.sphere_r = []
        for b, cvx in zip(self.bodies, self.convex, strict=True):
            geom_ = mesh_to_convex(b.mesh) if cvx else mesh_to_BVH(b.mesh)
            self.objects.append(fcl.CollisionObject(geom_, fcl.Transform()))
            m = b.matrix()
            self.local.append(m)
            v = np.asarray(b.mesh.vertices)
            c = 0.5 * (v.min(0) + v.max(0))
            self.sphere_c.append(m[:3, :3] @ c + m[:3, 3])
            self.sphere_r.append(float(np.linalg.norm(v - c, axis=1).max()))
        self.box = {}  # fixed bodies: axis-aligned box in the base frame
        for k, b in enumerate(self.bodies):
            if not b.moving:
                v = np.asarray(b.mesh.vertices) @ self.local[k][:3, :3].T + self.local[k][:3, 3]
                self.box[k] = (v.min(0), v.max(0))
                self.objects[k].setTransform(self._tf(self.local[k]))
        self.leg_radii = (spec.rod_radius, spec.body_radius)
        pairs: list[Pair] = []
        for a, ba in enumerate(self.bodies):
            for b in range(a + 1, len(self.bodies)):
                if ba.moving != self.bodies[b].moving:
                    pairs.append(Pair(("body", a), ("body", b),
                                      max(ba.clearance, self.bodies[b].clearance)))
        for i in range(6):
            for kind, r in enumerate(self.leg_radii):
                if r <= 0:
                    continue
                for b, bb in enumerate(self.bodies):
                    pairs.append(Pair(("leg", i, kind), ("body", b),
                                      max(spec.leg_clearance, bb.clearance)))
        self.pairs = tuple(pairs)

    # -- naming ---------------------------------------------------------------------------
    def name(self, item: tuple) -> str:
        if item[0] == "body":
            return self.bodies[item[1]].name
        return f"leg {item[1] + 1} {('rod', 'body')[item[2]]}"

    # -- transforms -----------------------------------------------------------------------
    def _tf(self, m: np.ndarray):
        return self.fcl.Transform(m[:3, :3], m[:3, 3])

    def _pose_matrix(self, pose: np.ndarray) -> np.ndarray:
        from hexview.kinematics import rotation_from_angles

        m = np.eye(4)
        m[:3, :3] = rotation_from_angles(pose[3:])
        m[:3, 3] = [pose[0], pose[1], pose[2] + self.geom.home_z]
        return m

    def _leg_segments(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base joints (6, 3) and the leg vectors (N, 6, 3) of the poses, mm."""
        from hexview.kinematics import leg_vectors

        return self.geom.base_joints, leg_vectors(self.geom, flat)

    # -- broad phase ----------------------------------------------------------------------
    def lower_bounds(self, flat: np.ndarray) -> np.ndarray:
        """(N, P) lower bounds on each pair's gap (mm), before clearances."""
        from hexview.kinematics import rotation_from_angles

        n = flat.shape[0]
        rot = rotation_from_angles(flat[:, 3:])
        trans = flat[:, :3] + [0.0, 0.0, self.geom.home_z]
        base, legs = self._leg_segments(flat)
        centres = {}
        for k, b in enumerate(self.bodies):
            if b.moving:
                centres[k] = rot @ self.sphere_c[k] + trans
            else:
                centres[k] = np.broadcast_to(self.sphere_c[k], (n, 3))
        out = np.empty((n, len(self.pairs)))
        for p, pair in enumerate(self.pairs):
            kb = pair.b[1]
            if pair.a[0] == "body":
                ka = pair.a[1]
                mov, fix = (ka, kb) if self.bodies[ka].moving else (kb, ka)
                lo, hi = self.box[fix]
                d = np.linalg.norm(np.maximum(0.0, np.maximum(lo - centres[mov],
                                                              centres[mov] - hi)), axis=1)
                out[:, p] = d - self.sphere_r[mov]
                continue
            i, kind = pair.a[1], pair.a[2]
            r = self.leg_radii[kind]
            vec = legs[:, i]
            if kind == 1:
                vec = vec * (self.spec.body_length / np.linalg.norm(vec, axis=1))[:, None]
            a0 = base[i]
            if self.bodies[kb].moving:  # segment to sphere centre
                c = centres[kb]
                s = np.clip(((c - a0) * vec).sum(1) / (vec * vec).sum(1), 0.0, 1.0)
                d = np.linalg.norm(a0 + s[:, None] * vec - c, axis=1)
                out[:, p] = d - r - self.sphere_r[kb]
            else:  # coordinate intervals of the segment against the box
                lo, hi = self.box[kb]
                seg_lo = np.minimum(a0, a0 + vec)
                seg_hi = np.maximum(a0, a0 + vec)
                gap = np.maximum(lo - seg_hi, seg_lo - hi).max(axis=1)
                out[:, p] = gap - r
        return out

    # -- narrow phase ---------------------------------------------------------------------
    def _place(self, item: tuple, pose_m: np.ndarray, base: np.ndarray, vec: np.ndarray):
        """The fcl object of ``item`` at the pose (legs: a fresh capsule of the leg's length)."""
        fcl = self.fcl
        if item[0] == "body":
            k = item[1]
            if self.bodies[k].moving:
                self.objects[k].setTransform(self._tf(pose_m @ self.local[k]))
            return self.objects[k]
        i, kind = item[1], item[2]
        v = vec[i]
        length = float(np.linalg.norm(v))
        if kind == 1:
            v = v * (self.spec.body_length / length)
            length = self.spec.body_length
        return fcl.CollisionObject(fcl.Capsule(self.leg_radii[kind], length),
                                   fcl.Transform(_rot_to(v / length), base[i] + 0.5 * v))

    def _placed(self, pose: np.ndarray):
        """Pose matrix, base joints and leg vectors of one pose (shared by its pairs)."""
        base, vec = self._leg_segments(pose[None])
        return self._pose_matrix(pose), base, vec[0]

    def pair_gap(self, p: int, pose: np.ndarray, placed=None) -> float:
        """Exact gap of pair p at one pose, mm (negative: penetration depth)."""
        pair = self.pairs[p]
        pose_m, base, vec = placed if placed is not None else self._placed(pose)
        oa = self._place(pair.a, pose_m, base, vec)
        ob = self._place(pair.b, pose_m, base, vec)
        fcl = self.fcl
        cvx = (pair.a[0] == "leg" or self.convex[pair.a[1]]) and self.convex[pair.b[1]]
        req = fcl.DistanceRequest(enable_signed_distance=cvx)
        d = float(fcl.distance(oa, ob, req, fcl.DistanceResult()))
        if cvx or d > 0:
            if not cvx and d > 0 and self._contained(pair, pose_m, base, vec):
                return -self._depth(pair, pose_m, base, vec)
            return d
        return -self._depth(pair, pose_m, base, vec)

    # -- penetration for non-convex meshes ------------------------------------------------
    def _points(self, item: tuple, pose_m: np.ndarray, base: np.ndarray, vec: np.ndarray):
        """Points (world) whose depth inside another mesh measures a penetration, and the
        radius to add."""
        if item[0] == "body":
            k = item[1]
            m = pose_m @ self.local[k] if self.bodies[k].moving else self.local[k]
            return np.asarray(self.bodies[k].mesh.vertices) @ m[:3, :3].T + m[:3, 3], 0.0
        i, kind = item[1], item[2]
        v = vec[i] if kind == 0 else vec[i] * self.spec.body_length / np.linalg.norm(vec[i])
        s = np.linspace(0.0, 1.0, _AXIS_SAMPLES)[:, None]
        return base[i] + s * v, self.leg_radii[kind]

    def _signed(self, k: int, pts: np.ndarray, pose_m: np.ndarray) -> np.ndarray:
        """trimesh signed distance of world points to body k's mesh (positive inside)."""
        import trimesh

        m = pose_m @ self.local[k] if self.bodies[k].moving else self.local[k]
        local = (pts - m[:3, 3]) @ m[:3, :3]
        return trimesh.proximity.signed_distance(self.bodies[k].mesh, local)

    def _depth(self, pair: Pair, pose_m, base, vec) -> float:
        depth = 1e-9  # they intersect: never report a touching gap of exactly 0
        items = [(pair.a, pair.b), (pair.b, pair.a)]
        for src, dst in items:
            if dst[0] != "body":
                continue
            pts, rad = self._points(src, pose_m, base, vec)
            sd = self._signed(dst[1], pts, pose_m) + rad
            depth = max(depth, float(sd.max()))
        return depth

    def _contained(self, pair: Pair, pose_m, base, vec) -> bool:
        """One thing wholly inside a (non-convex) mesh: fcl's unsigned distance misses it."""
        for src, dst in ((pair.a, pair.b), (pair.b, pair.a)):
            if dst[0] != "body" or self.convex[dst[1]]:
                continue
            pts, _ = self._points(src, pose_m, base, vec)
            if self._signed(dst[1], pts[:1], pose_m)[0] > 0:
                return True
        return False

    # -- batches --------------------------------------------------------------------------
    @property
    def clearances(self) -> np.ndarray:
        return np.array([p.clearance for p in self.pairs])

    def gaps(self, flat: np.ndarray, feasible_only: bool = False,
             lb: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Smallest margin (gap minus the pair's clearance, mm) and its pair per pose.

        With ``feasible_only`` the margin is exact where it is negative and otherwise only a
        non-negative lower bound (pairs whose bound clears them are not measured). ``lb``:
        :meth:`lower_bounds` minus the clearances, if already computed."""
        n = flat.shape[0]
        margin = np.full(n, np.inf)
        which = np.zeros(n, np.int64)
        if not self.pairs or n == 0:
            return margin, which
        clear = self.clearances
        if lb is None:
            lb = self.lower_bounds(flat) - clear
        todo = np.arange(n)
        if feasible_only:  # poses every bound clears are decided without a query
            clear_rows = lb.min(axis=1) >= 0.0
            margin[clear_rows] = lb[clear_rows].min(axis=1)
            which[clear_rows] = lb[clear_rows].argmin(axis=1)
            todo = np.flatnonzero(~clear_rows)
        order = np.argsort(lb[todo], axis=1)
        if todo.size:  # the poses' transforms and legs in one batch, not per query
            from hexview.kinematics import rotation_from_angles

            rot = rotation_from_angles(flat[todo, 3:])
            base, vecs = self._leg_segments(flat[todo])
        for row, k in enumerate(todo):
            best, arg = np.inf, 0
            lbk = lb[k]
            placed = None
            for p in order[row]:
                bound = lbk[p]
                if bound >= best or (feasible_only and bound >= 0.0):
                    if feasible_only and best == np.inf:
                        best, arg = bound, p  # proven clear: report the bound
                    break
                if placed is None:
                    pose_m = np.eye(4)
                    pose_m[:3, :3] = rot[row]
                    pose_m[:3, 3] = flat[k, :3] + [0.0, 0.0, self.geom.home_z]
                    placed = (pose_m, base, vecs[row])
                m = self.pair_gap(int(p), flat[k], placed) - clear[p]
                if m < best:
                    best, arg = m, int(p)
                if feasible_only and best < 0:
                    break
            margin[k], which[k] = best, arg
        return margin, which

    def describe(self, p: int, margin: float) -> str:
        """E.g. ``payload is 0.4 mm inside fixture`` or ``leg 2 rod is 3.1 mm from fixture``."""
        pair = self.pairs[p]
        gap = margin + pair.clearance
        a, b = self.name(pair.a), self.name(pair.b)
        if gap < 0:
            text = f"{a} is {-gap:.3g} mm inside {b}"
        else:
            text = f"{a} is {gap:.3g} mm from {b}"
        if pair.clearance > 0:
            text += f" (clearance {pair.clearance:g} mm)"
        return text
