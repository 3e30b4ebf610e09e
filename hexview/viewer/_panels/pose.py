"""Pose panel: six sliders (with number boxes) x, y, z (mm) and rx, ry, rz (deg), a step size
control and reset-to-home."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser

from hexview.limits import AXES, AXIS_UNITS
from hexview.viewer._scene_math import slider_range
from hexview.viewer._state import Snapshot

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["PosePanel"]

#: Offered step sizes, mm for translations and deg for rotations.
STEPS = ("0.001", "0.01", "0.1", "1", "5")
DEFAULT_STEP = "0.1"


def _precision(step: float) -> int:
    return max(0, int(np.ceil(-np.log10(step) - 1e-9)))


class PosePanel:
    """The pose sliders. Their labels are exactly the axis names (``x`` … ``rz``), with the
    unit in the hint, so users (and browser tests) find them by label.

    Slider ranges are the single-axis limits of the geometry (from home), rounded inward to
    the step, so every slider end is a feasible pose on its own.
    """

    def __init__(self, app: HexapodViewer) -> None:
        self.app = app
        gui = app.server.gui
        snap = app.state.snapshot()
        step = float(DEFAULT_STEP)
        self.sliders: dict[str, viser.GuiSliderHandle[float]] = {}
        self.last_client_id: int | None = None
        """The browser client of the latest slider change (None: set from Python)."""
        with gui.add_folder("Pose"):
            for i, (axis, unit) in enumerate(zip(AXES, AXIS_UNITS, strict=True)):
                lim = snap.limits[axis]
                lo, hi = slider_range(lim.min, lim.max, step)
                sl = gui.add_slider(
                    axis, min=lo, max=hi, step=step, initial_value=float(snap.pose[i]),
                    hint=f"{axis} in {unit}; range = single-axis limit from home "
                    f"({lim.min:.2f} … {lim.max:.2f} {unit})",
                )
                sl.on_update(self._make_callback(i, sl))
                self.sliders[axis] = sl
            self.step = gui.add_dropdown("step (mm / °)", STEPS, initial_value=DEFAULT_STEP,
                                         hint="slider and number-box step, mm for x y z, "
                                         "degrees for rx ry rz")
            self.step.on_update(lambda _e: self._set_step(float(self.step.value)))
            self.reset = gui.add_button("Reset to home", hint="pose (0, 0, 0, 0, 0, 0)")
            self.reset.on_click(lambda _e: app.set_pose(np.zeros(6), source=self))
        app.on_pose_set(self._on_pose_set)
        app.on_geometry(self._on_geometry)

    def _make_callback(self, index: int, slider: viser.GuiSliderHandle[float]):
        def cb(_event: viser.GuiEvent) -> None:
            # Echoes of our own programmatic sets land here too; they are no-ops because the
            # state already holds that value.
            self.last_client_id = _event.client_id
            self.app.set_axis(index, float(slider.value), source=self)

        return cb

    def _on_pose_set(self, pose: np.ndarray, source: object) -> None:
        if source is self:
            return
        for i, axis in enumerate(AXES):
            self.sliders[axis].value = float(pose[i])

    def _ranges(self, snap: Snapshot, step: float) -> None:
        for axis, sl in self.sliders.items():
            lim = snap.limits[axis]
            lo, hi = slider_range(lim.min, lim.max, step)
            sl.min, sl.max = lo, hi
            unit = AXIS_UNITS[AXES.index(axis)]
            sl.hint = (f"{axis} in {unit}; range = single-axis limit from home "
                       f"({lim.min:.2f} … {lim.max:.2f} {unit})")

    def _set_step(self, step: float) -> None:
        snap = self.app.state.snapshot()
        for sl in self.sliders.values():
            sl.step = step
            sl.precision = _precision(step)
        self._ranges(snap, step)

    def _on_geometry(self, snap: Snapshot) -> None:
        self._ranges(snap, float(self.step.value))
