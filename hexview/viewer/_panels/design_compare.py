"""Compare part of the Design panel: pin the current geometry as A, keep editing B, and see
both workspaces (two colours) or their difference (A only / B only / both) in the scene, with a
side-by-side table (:func:`hexview.compare.table_rows`, the same as ``hexview compare``).

Runs inside the Design panel's metrics worker (:meth:`CompareView.update`), never on a GUI
thread. Clouds are drawn in the base frame: both hexapods stand on the same base.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from hexview.compare import Difference, Summary, difference, summarize, table_rows
from hexview.geometry import Geometry
from hexview.limits import AXES, AXIS_UNITS, AxisLimit
from hexview.viewer._scene_math import SCALE
from hexview.viewer._state import Snapshot

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["COLORS", "MODES", "CompareView", "summary_markdown"]

#: Scene modes: the live cloud only; A's and B's clouds; the difference.
MODES = ("current", "A and B", "difference")
#: Colours (RGB) of A (or A only), B (or B only) and both; named in the legend.
COLORS = {"A": (235, 140, 20), "B": (30, 110, 230), "both": (120, 120, 120)}
COLOR_WORDS = {"A": "orange", "B": "blue", "both": "grey"}
NODE = "/design/compare"


def summary_markdown(geom: Geometry, limits: dict[str, AxisLimit], summary: Summary | None,
                     orientation: tuple[float, float, float]) -> str:
    """Limits (mm/deg, 4 decimals as ``hexview limits``), volume and condition range."""
    lines = [f"**{geom.name}**: axis limits from home", "",
             "| axis | min | max |", "|:--|--:|--:|"]
    for axis, unit in zip(AXES, AXIS_UNITS, strict=True):
        lim = limits[axis]
        lines.append(f"| {axis} ({unit}) | {lim.min:.4f} | {lim.max:.4f} |")
    lines.append("")
    rx, ry, rz = orientation
    if summary is None:
        lines.append(f"no workspace at (rx, ry, rz) = ({rx:g}, {ry:g}, {rz:g})°")
    else:
        lines.append(
            f"workspace at (rx, ry, rz) = ({rx:g}, {ry:g}, {rz:g})°: volume "
            f"{summary.volume_mm3 / 1e3:.1f} cm³ (±{summary.volume_error_mm3 / 1e3:.1f}); "
            f"condition number {summary.condition_min:.3f} … {summary.condition_max:.3f} "
            f"over {summary.n_points:,} points")
    return "\n".join(lines)


def _table(sa: Summary, sb: Summary, diff: Difference, mode: str) -> str:
    lines = [f"A = **{sa.name}** (pinned), B = **{sb.name}** (current); scene: **{mode}**", "",
             "| | A | B | B − A |", "|:--|--:|--:|--:|"]
    lines += [f"| {q} | {a} | {b} | {d} |" for q, a, b, d in table_rows(sa, sb)]
    lines += ["", f"same base frame: A only **{diff.a_only_mm3 / 1e3:.1f} cm³** "
              f"({COLOR_WORDS['A']}), B only **{diff.b_only_mm3 / 1e3:.1f} cm³** "
              f"({COLOR_WORDS['B']}), both **{diff.both_mm3 / 1e3:.1f} cm³** "
              f"({COLOR_WORDS['both']})"]
    return "\n".join(lines)


class CompareView:
    """Pin / unpin buttons, the scene mode and the table (see the module docstring)."""

    def __init__(self, app: HexapodViewer, panel: Any) -> None:
        self.app = app
        self.panel = panel
        self.pinned: Geometry | None = None
        self.mode = MODES[0]
        self.summary_a: Summary | None = None
        self.diff: Difference | None = None
        self._key_a: tuple | None = None
        self._key_diff: tuple | None = None
        self._key_draw: tuple | None = None
        self._nodes: list[viser.PointCloudHandle] = []
        self._hid_live: bool = False
        self._counts: dict[str, int] = {}
        gui = app.server.gui
        with gui.add_folder("Compare"):
            self.pin = gui.add_button("Pin current as A",
                                      hint="keep this geometry as A; further edits make B")
            self.unpin = gui.add_button("Unpin A", disabled=True)
            self.view = gui.add_button_group("compare view", MODES,
                                             hint="scene: live cloud only; A and B clouds; or "
                                             "A only / B only / both")
            self.table = gui.add_markdown("pin a geometry as A, then edit B")
        self.pin.on_click(lambda _e: self.pin_current())
        self.unpin.on_click(lambda _e: self.set_pinned(None))
        self.view.on_click(lambda e: self.set_mode(str(e.target.value)))

    # -- GUI actions ---------------------------------------------------------------------------
    def pin_current(self) -> None:
        self.set_pinned(self.app.geometry)

    def set_pinned(self, geom: Geometry | None) -> None:
        self.pinned = geom
        self.unpin.disabled = geom is None
        self.panel.request_metrics()

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.panel.request_metrics()

    # -- worker side ---------------------------------------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Recompute what changed (A's summary, the difference, the clouds) and redraw."""
        a, b = self.pinned, snap.geometry
        orient = tuple(float(v) for v in snap.pose[3:])
        if a is None:
            self.summary_a = self.diff = None
            self._key_a = self._key_diff = None
            self._draw(None, ())
            self.table.content = "pin a geometry as A, then edit B"
            return
        if self._key_a != (id(a), orient):
            self.summary_a = summarize(a, orient)
            self._key_a = (id(a), orient)
        key = (id(a), snap.geometry_version, orient)
        if self._key_diff != key:
            self.diff = difference(a, b, orient)
            self._key_diff = key
        sb = self.panel.summary
        if sb is not None and self.summary_a is not None:
            self.table.content = _table(self.summary_a, sb, self.diff, self.mode)
        self._draw((*key, self.mode), (a, b, orient))

    def _draw(self, key: tuple | None, what: tuple) -> None:
        if key is not None and key[-1] == MODES[0]:
            key = None
        if key == self._key_draw:
            return
        self._key_draw = key
        for node in self._nodes:
            node.remove()
        self._nodes = []
        self._counts = {}
        self._live_cloud(visible=key is None)
        if key is None:
            return
        a, b, orient = what
        n = max(1000, self.app.cloud_points)
        if self.mode == "difference":
            d = difference(a, b, orient, n_points=n)
            groups = [(d.points[d.labels == k], name) for k, name in
                      enumerate(("A", "B", "both"))]
        else:
            from hexview.workspace import sample_columns_stratified

            groups = []
            for g, name in ((a, "A"), (b, "B")):
                pts, _ = sample_columns_stratified(g, orient, n // 2, seed=0)
                groups.append((pts + [0.0, 0.0, g.home_z], name))
        size = self._point_size()
        scene = self.app.server.scene
        for pts, name in groups:
            self._counts[name] = len(pts)
            self._nodes.append(scene.add_point_cloud(
                f"{NODE}/{name.replace(' ', '_')}",
                points=(np.asarray(pts) * SCALE).astype(np.float32), colors=COLORS[name],
                point_size=size, point_shape="circle", precision="float32"))

    def _point_size(self) -> float:
        ws = self.app.panels.get("WorkspacePanel")
        mm = float(ws.point_size.value) if ws is not None and hasattr(ws, "point_size") else 2.5
        return mm * SCALE

    def _live_cloud(self, visible: bool) -> None:
        """Hide the Workspace panel's live cloud while A and B are drawn (and restore it)."""
        ws = self.app.panels.get("WorkspacePanel")
        box = getattr(ws, "show_cloud", None)
        if box is None:
            return
        if not visible and box.value:
            box.value, self._hid_live = False, True
        elif visible and self._hid_live:
            box.value, self._hid_live = True, False

    def state_dict(self) -> dict[str, Any]:
        sa, d = self.summary_a, self.diff
        sb = self.panel.summary
        out: dict[str, Any] = {"pinned": None if self.pinned is None else self.pinned.name,
                               "mode": self.mode, "drawn": self._key_draw is not None,
                               "points": dict(self._counts)}
        if sa is not None and sb is not None and d is not None:
            from hexview.compare import compare_to_json

            out.update(compare_to_json(sa, sb, d))
        return out
