"""The user's bodies (payload, fixtures) in the scene, and the collision readout.

Node names: ``/platform/bodies/<name>`` for platform bodies (children of the moving platform
frame, so they move with it) and ``/bodies/<name>`` for fixed ones; ``/collision/label`` is the
clearance label of the closest pair. A pair that collides (margin < 0) is drawn red; the label
shows the pair in words ("payload is 0.4 mm inside fixture").
"""

from __future__ import annotations

import numpy as np
import viser

from hexview.collision import _model, describe_body_pair
from hexview.geometry import Geometry
from hexview.viewer import _scene_math as sm

PAYLOAD_COLOR = (235, 140, 30)  # platform bodies
FIXTURE_COLOR = (90, 110, 170)  # fixed bodies
COLLIDE_COLOR = (225, 25, 25)


class CollisionNodes:
    """Meshes of a geometry's bodies and the clearance label; rebuilt with the geometry."""

    def __init__(self, scene: viser.SceneApi) -> None:
        self._scene = scene
        self._nodes: dict[str, object] = {}
        self._label = None
        self.show_clearances = True
        self.last: dict | None = None  # for the state file

    def clear(self) -> None:
        """Remove the nodes (before the platform frame, their parent, goes)."""
        for h in self._nodes.values():
            h.remove()
        self._nodes = {}
        if self._label is not None:
            self._label.remove()
            self._label = None
        self.last = None

    def build(self, geom: Geometry) -> None:
        self.clear()
        spec = geom.collision
        if spec is None or not spec.bodies:
            return
        s = sm.SCALE
        for b in spec.bodies:
            m = b.matrix()
            name = (f"/platform/bodies/{b.name}" if b.moving else f"/bodies/{b.name}")
            self._nodes[b.name] = self._scene.add_mesh_simple(
                name, vertices=np.asarray(b.mesh.vertices) * s, faces=np.asarray(b.mesh.faces),
                color=PAYLOAD_COLOR if b.moving else FIXTURE_COLOR, flat_shading=True,
                position=tuple(m[:3, 3] * s), wxyz=tuple(sm.quat_from_matrix(m[:3, :3])))
        self._label = self._scene.add_label("/collision/label", text="", position=(0, 0, 0))

    def update(self, geom: Geometry, pose: np.ndarray, report) -> None:
        """Colour the closest pair when it collides and label its clearance (inside
        ``server.atomic()`` of the caller)."""
        cm = report.collision
        if not self._nodes or cm is None or not np.isfinite(cm.body[0]):
            return
        scene = _model(geom).scene
        p = int(cm.body_pair[0])
        margin = float(cm.body[0])
        pair = scene.pairs[p]
        touching = {scene.name(x) for x in (pair.a, pair.b) if x[0] == "body"}
        for b in geom.collision.bodies:
            h = self._nodes[b.name]
            base = PAYLOAD_COLOR if b.moving else FIXTURE_COLOR
            h.color = COLLIDE_COLOR if (margin < 0 and b.name in touching) else base
        text = describe_body_pair(geom, p, margin)
        self._label.text = text
        self._label.visible = self.show_clearances or margin < 0
        self._label.position = tuple(self._pair_point(geom, scene, pair, pose) * sm.SCALE)
        self.last = {"pair": [scene.name(pair.a), scene.name(pair.b)], "margin_mm": margin,
                     "colliding": margin < 0, "text": text,
                     "bodies": [b.name for b in geom.collision.bodies]}

    @staticmethod
    def _pair_point(geom, scene, pair, pose) -> np.ndarray:
        """Where to put the label: between the pair's bounding-sphere centres (mm)."""
        from hexview.kinematics import rotation_from_angles

        pts = []
        for item in (pair.a, pair.b):
            if item[0] == "body":
                c = scene.sphere_c[item[1]]
                if scene.bodies[item[1]].moving:
                    c = rotation_from_angles(pose[3:]) @ c + [pose[0], pose[1],
                                                               pose[2] + geom.home_z]
                pts.append(np.asarray(c, float))
            else:
                i = item[1]
                q = rotation_from_angles(pose[3:]) @ geom.platform_joints[i] + [
                    pose[0], pose[1], pose[2] + geom.home_z]
                pts.append(0.5 * (geom.base_joints[i] + q))
        return 0.5 * (pts[0] + pts[1])
