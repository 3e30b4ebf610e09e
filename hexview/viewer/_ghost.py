"""A translucent extra platform (plate + leg lines) at some pose: the controller panel's
*measured* ghost and the jog panel's *commanded* one."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser

from hexview.viewer import _scene_math as sm

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["PlatformGhost"]


class PlatformGhost:
    """Scene nodes ``<node>`` (frame with ``plate``) and ``<node>_legs`` (line segments),
    rebuilt when the geometry changes.

    Parameters
    ----------
    app : HexapodViewer
    node : str
        Scene path, e.g. ``"/ghost"``.
    color : RGB tuple
    opacity : float
    """

    def __init__(self, app: HexapodViewer, node: str, color: tuple[int, int, int],
                 opacity: float) -> None:
        self.app = app
        self.node = node
        self.color = color
        self.opacity = opacity
        self.frame: viser.FrameHandle | None = None
        self.plate: viser.MeshHandle | None = None
        self.legs: viser.LineSegmentsHandle | None = None
        self._geometry_version = -1
        self.shown = False

    def draw(self, pose: np.ndarray, visible: bool = True) -> None:
        """Move the ghost to ``pose`` (mm/deg)."""
        snap = self.app.state.snapshot()
        geom = snap.geometry
        scene = self.app.server.scene
        if self.frame is None or self._geometry_version != snap.geometry_version:
            if self.frame is not None:
                self.frame.remove()
            r = max(geom.base_radius, geom.platform_radius)
            rim, thick = max(0.12 * r, 6.0), max(0.06 * r, 4.0)
            plate = sm.plate_mesh(geom.platform_joints, rim=rim, thickness=thick, below=False,
                                  color=self.color)
            self.frame = scene.add_frame(self.node, show_axes=False)
            self.plate = scene.add_mesh_simple(
                f"{self.node}/plate", vertices=plate.vertices * sm.SCALE, faces=plate.faces,
                color=self.color, opacity=self.opacity, side="double", cast_shadow=False,
                receive_shadow=False)
            self.legs = None
            self._geometry_version = snap.geometry_version
        legs = sm.leg_cylinders(geom, pose)
        segs = np.stack([legs.base, legs.top], axis=1).astype(np.float32)
        pos, wxyz = sm.platform_transform(geom, pose)
        with self.app.server.atomic():
            self.frame.position = tuple(pos)
            self.frame.wxyz = tuple(wxyz)
            if self.legs is None:
                self.legs = scene.add_line_segments(
                    f"{self.node}_legs", points=segs, colors=self.color, thickness=2.0,
                    thickness_units="screen")
            else:
                self.legs.points = segs
        self.set_visible(visible)

    def set_visible(self, on: bool) -> None:
        self.shown = bool(on)
        for h in (self.frame, self.legs):
            if h is not None:
                h.visible = self.shown
