"""The hexview browser viewer (viser): jog a hexapod, watch legs, limits and workspace.

Public API::

    from hexview.viewer import HexapodViewer, run_viewer
    app = HexapodViewer(geom, port=0)          # starts a viser server, returns at once
    app.set_pose([20, 0, 0, 0, 0, 0])          # mm / deg; drawn asynchronously
    app.wait_idle(); app.stop()

Panels are plain classes built as ``Panel(app)``; add your own with
:meth:`HexapodViewer.add_panel` (see docs/viewer.md).
"""

from __future__ import annotations

from hexview.viewer._app import HexapodViewer, Panel, PanelFactory, is_loopback, run_viewer
from hexview.viewer._scene import HexapodScene, PoseFrame
from hexview.viewer._state import MachineState, Snapshot

__all__ = [
    "HexapodScene",
    "HexapodViewer",
    "MachineState",
    "Panel",
    "PanelFactory",
    "PoseFrame",
    "Snapshot",
    "is_loopback",
    "run_viewer",
]
