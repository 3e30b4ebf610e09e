"""Readout panel: feasibility, binding leg and constraint in words, condition number, and a
per-leg table (length, stroke used, inclinations, margin)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hexview.viewer._scene import PoseFrame
from hexview.viewer._scene_math import readout_markdown
from hexview.viewer._state import Snapshot

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["ReadoutPanel"]


class ReadoutPanel:
    """Markdown readout, refreshed after every drawn frame (so it matches the 3D view)."""

    def __init__(self, app: HexapodViewer) -> None:
        with app.server.gui.add_folder("Readout"):
            self.markdown = app.server.gui.add_markdown("…")
        app.on_frame(self._on_frame)

    def _on_frame(self, frame: PoseFrame, snap: Snapshot) -> None:
        self.markdown.content = readout_markdown(
            snap.geometry, frame.pose, frame.report, frame.condition, frame.fraction)
