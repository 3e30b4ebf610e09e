"""Geometry panel: load a geometry TOML, edit stroke and inclination limit, show the limits."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import viser

from hexview.geometry import GeometryError, load_geometry
from hexview.limits import AXES, AXIS_UNITS
from hexview.viewer._state import Snapshot

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["GeometryPanel", "limits_markdown"]


def limits_markdown(snap: Snapshot) -> str:
    """Geometry summary and its single-axis limits as markdown."""
    g = snap.geometry
    lines = [
        f"**{g.name}** — `{g.source}`",
        "",
        f"home z {g.home_z:g} mm, stroke ±{g.stroke:g} mm, inclination ≤ "
        f"{g.max_inclination:g}°, home leg length {g.home_lengths.mean():.2f} mm",
        "",
        "| axis | min | max | binds at max |",
        "|:--|--:|--:|:--|",
    ]
    for axis, unit in zip(AXES, AXIS_UNITS, strict=True):
        lim = snap.limits[axis]
        lines.append(f"| {axis} ({unit}) | {lim.min:.3f} | {lim.max:.3f} | "
                     f"{lim.binds('max')} |")
    return "\n".join(lines)


class GeometryPanel:
    """Load / edit the geometry; errors are shown in the panel, the old geometry stays."""

    def __init__(self, app: HexapodViewer) -> None:
        self.app = app
        self._syncing = False  # True while we copy the geometry into the number boxes
        gui = app.server.gui
        g = app.geometry
        with gui.add_folder("Geometry", expand_by_default=False):
            self.path = gui.add_text("geometry file", initial_value="",
                                     hint="path of a geometry TOML on the server machine")
            self.load = gui.add_button("Load geometry")
            self.stroke = gui.add_number("stroke ±mm", initial_value=g.stroke, min=0.001,
                                         step=0.5, hint="leg stroke about the home length, mm")
            self.inclination = gui.add_number("max inclination °", initial_value=g.max_inclination,
                                              min=0.1, max=179.0, step=0.5,
                                              hint="joint inclination limit, deg")
            self.message = gui.add_markdown("")
            self.info = gui.add_markdown(limits_markdown(app.state.snapshot()))
            with gui.add_folder("Collision bodies", expand_by_default=False):
                self.show_clearances = gui.add_checkbox(
                    "show clearances", True, hint="label the closest pair's clearance")
                self.body_name = gui.add_text("body name", initial_value="",
                                              hint="an existing body to replace, or a new one")
                self.body_mesh = gui.add_text("mesh file", initial_value="",
                                              hint="STL/GLB/OBJ/PLY on the server machine, mm")
                self.body_frame = gui.add_dropdown("frame", ("platform", "world", "base"))
                self.body_load = gui.add_button("Load body mesh")
        self.load.on_click(self._on_load)
        self.show_clearances.on_update(self._on_show_clearances)
        self.body_load.on_click(self._on_body_load)
        self.stroke.on_update(self._on_limits)
        self.inclination.on_update(self._on_limits)
        app.on_geometry(self._on_geometry)

    def _notify(self, text: str, event: viser.GuiEvent | None, error: bool) -> None:
        self.message.content = ("**error:** " if error else "") + text
        if event is not None and event.client is not None and error:
            event.client.add_notification("Geometry not changed", text, color="red",
                                          auto_close_seconds=8.0)

    def _switch(self, make, done: str, event: viser.GuiEvent | None) -> bool:
        """Switch to the geometry ``make()`` builds; False (and the error shown) if it fails."""
        try:
            self.app.set_geometry(make())
        except GeometryError as exc:
            self._notify(str(exc), event, error=True)
            return False
        self._notify(done, event, error=False)
        return True

    def load_path(self, path: str | Path, event: viser.GuiEvent | None = None) -> bool:
        """Load a geometry file into the viewer; False (and a message) on error."""
        path = Path(path).expanduser()
        return self._switch(lambda: load_geometry(path), f"loaded `{path}`", event)

    def _on_load(self, event: viser.GuiEvent) -> None:
        if not self.path.value.strip():
            self._notify("type the path of a geometry TOML first", event, error=True)
            return
        self.load_path(self.path.value.strip(), event)

    def _on_limits(self, event: viser.GuiEvent) -> None:
        if self._syncing:
            return  # echo of our own sync in _on_geometry
        g = self.app.geometry
        stroke, incl = float(self.stroke.value), float(self.inclination.value)
        if stroke == g.stroke and incl == g.max_inclination:
            return
        try:
            self.app.set_geometry(g.replace(stroke=stroke, max_inclination=incl))
        except GeometryError as exc:
            self._notify(str(exc), event, error=True)
            self._show(g)
            return
        self._notify(f"stroke ±{stroke:g} mm, inclination ≤ {incl:g}°", event, error=False)

    def _show(self, g) -> None:
        self._syncing = True
        try:
            self.stroke.value = g.stroke
            self.inclination.value = g.max_inclination
        finally:
            self._syncing = False

    def _on_show_clearances(self, _event: viser.GuiEvent) -> None:
        self.app.scene.collision.show_clearances = bool(self.show_clearances.value)
        self.app.request_redraw()

    def load_body(self, name: str, mesh_path: str | Path, frame: str = "platform",
                  event: viser.GuiEvent | None = None) -> bool:
        """Load or replace body ``name``'s mesh (a new body goes into ``frame`` at its origin);
        False (and a message) on error."""
        from hexview._collision.spec import replace_body_mesh

        path = Path(mesh_path).expanduser()
        return self._switch(lambda: replace_body_mesh(self.app.geometry, name, path, frame),
                            f"body `{name}`: mesh `{mesh_path}`", event)

    def _on_body_load(self, event: viser.GuiEvent) -> None:
        name, path = self.body_name.value.strip(), self.body_mesh.value.strip()
        if not name or not path:
            self._notify("type a body name and a mesh file first", event, error=True)
            return
        self.load_body(name, path, str(self.body_frame.value), event)

    def _on_geometry(self, snap: Snapshot) -> None:
        self._show(snap.geometry)
        self.info.content = limits_markdown(snap)
