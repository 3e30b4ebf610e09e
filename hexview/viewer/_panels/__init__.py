"""GUI panels of the viewer. Each is a class built as ``Panel(app)``; see
:meth:`hexview.viewer.HexapodViewer.add_panel` for adding more."""

from __future__ import annotations

from hexview.viewer._panels.controller import ControllerPanel
from hexview.viewer._panels.export import ExportPanel
from hexview.viewer._panels.geometry import GeometryPanel
from hexview.viewer._panels.jog import JogPanel
from hexview.viewer._panels.pose import PosePanel
from hexview.viewer._panels.readout import ReadoutPanel
from hexview.viewer._panels.trajectory import TrajectoryPanel
from hexview.viewer._panels.workspace import WorkspacePanel

__all__ = [
    "DEFAULT_PANELS",
    "ControllerPanel",
    "ExportPanel",
    "GeometryPanel",
    "JogPanel",
    "PosePanel",
    "ReadoutPanel",
    "TrajectoryPanel",
    "WorkspacePanel",
]

#: Panels a default viewer builds, top to bottom.
DEFAULT_PANELS = (PosePanel, ReadoutPanel, WorkspacePanel, GeometryPanel, ExportPanel,
                  TrajectoryPanel, ControllerPanel, JogPanel)
