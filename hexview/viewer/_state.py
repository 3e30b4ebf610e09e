"""The machine state the viewer shows: one geometry and one pose, shared by every browser tab."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from hexview.constraints import ConstraintReport, evaluate_constraints
from hexview.geometry import Geometry
from hexview.limits import AxisLimit, axis_limits

__all__ = ["MachineState", "Snapshot"]


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the state (geometry, pose and derived data) at one instant.

    Attributes
    ----------
    geometry : Geometry
    pose : (6,) array, mm/deg
    limits : dict of AxisLimit
        Single-axis limits of ``geometry`` from home.
    home_report : ConstraintReport
        Constraints at home (reference for the leg colours).
    pose_version, geometry_version : int
        Increase on every change; lets a worker tell whether what it drew is still current.
    """

    geometry: Geometry
    pose: np.ndarray
    limits: dict[str, AxisLimit]
    home_report: ConstraintReport
    pose_version: int
    geometry_version: int


class MachineState:
    """Thread-safe holder of the current geometry and pose (mm, deg).

    GUI callbacks (from viser's thread pool), API callers and the render workers all go through
    here; everything returned is a copy, so nobody sees a half-written pose.
    """

    def __init__(self, geometry: Geometry) -> None:
        self._lock = threading.Lock()
        self._pose = np.zeros(6)
        self._pose_version = 0
        self._geometry_version = 0
        self._set_geometry_locked(geometry)

    def _set_geometry_locked(self, geometry: Geometry) -> None:
        # axis_limits is ~15 ms; fine to hold the lock, geometry changes are rare.
        self._geometry = geometry
        self._limits = axis_limits(geometry)
        self._home = evaluate_constraints(geometry, np.zeros((1, 6)))
        self._geometry_version += 1

    @property
    def geometry(self) -> Geometry:
        with self._lock:
            return self._geometry

    @property
    def pose(self) -> np.ndarray:
        """Current pose ``(x, y, z, rx, ry, rz)``, mm/deg (a copy)."""
        with self._lock:
            return self._pose.copy()

    @property
    def limits(self) -> dict[str, AxisLimit]:
        with self._lock:
            return dict(self._limits)

    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot(self._geometry, self._pose.copy(), dict(self._limits), self._home,
                            self._pose_version, self._geometry_version)

    def set_pose(self, pose: np.ndarray) -> tuple[bool, bool]:
        """Set the pose. Returns ``(changed, orientation_changed)``."""
        new = np.asarray(pose, dtype=float).reshape(6)
        with self._lock:
            return self._apply_locked(new)

    def set_axis(self, index: int, value: float) -> tuple[bool, bool]:
        """Set one pose coordinate (0..5). Returns ``(changed, orientation_changed)``.

        Read-modify-write under one lock: two sliders moved at once (two tabs) both stick.
        """
        with self._lock:
            new = self._pose.copy()
            new[index] = float(value)
            return self._apply_locked(new)

    def _apply_locked(self, new: np.ndarray) -> tuple[bool, bool]:
        if not np.all(np.isfinite(new)):
            raise ValueError(f"pose must be finite, got {new.tolist()}")
        changed = not np.array_equal(new, self._pose)
        rot_changed = not np.array_equal(new[3:], self._pose[3:])
        if changed:
            self._pose = new.copy()
            self._pose_version += 1
        return changed, rot_changed

    def set_geometry(self, geometry: Geometry) -> None:
        """Replace the geometry (and its limits); the pose is kept."""
        with self._lock:
            self._set_geometry_locked(geometry)
