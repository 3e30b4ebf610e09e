"""Trajectory panel: waypoints (at the current pose or from a drag gizmo), planning in the
background, the planned path coloured by its margin, playback with a time slider, and waypoint
files.

The planner is :func:`hexview.trajectory.plan` followed by :func:`hexview.trajectory.certify`,
so the panel always holds a :class:`~hexview.trajectory.ValidatedTrajectory` (feasible or not)
for the waypoints it was planned from; the controller panel streams only that object, and only
while it is current (see :meth:`TrajectoryPanel.current`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
import viser.transforms as vtf

from hexview.constraints import evaluate_constraints
from hexview.geometry import Geometry
from hexview.kinematics import angles_from_rotation
from hexview.limits import AXES
from hexview.trajectory import (
    MotionLimits,
    ValidatedTrajectory,
    ValidationReport,
    WaypointError,
    certify,
    load_waypoints_csv,
    plan,
    save_waypoints_csv,
    validate_samples,
)
from hexview.viewer import _scene_math as sm
from hexview.viewer._worker import LatestWorker

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["TrajectoryPanel", "path_indices", "path_segments", "pose_from_transform"]

PATH_NODE = "/trajectory/path"
WAYPOINTS_NODE = "/trajectory/waypoints"
GIZMO_NODE = "/trajectory/gizmo"
#: Most points drawn for the path (the trajectory itself has one sample per controller cycle).
MAX_PATH_POINTS = 3000
#: Playback frames per second (the viewer draws the newest pose and drops stale ones).
PLAYBACK_FPS = 30.0
SPEEDS = ("0.25", "0.5", "1", "2", "5", "10")
WAYPOINT_COLOR = (40, 90, 220)
#: Smallest colour value of a feasible path segment (keeps it visibly off the infeasible red).
FEASIBLE_FLOOR = 0.05


# -- pure helpers (unit-tested) ---------------------------------------------------------------
def path_indices(n: int, max_points: int = MAX_PATH_POINTS,
                 keep: Sequence[int] | np.ndarray = ()) -> np.ndarray:
    """Sample indices of a decimated path: evenly spread, plus every index in ``keep``.

    Parameters
    ----------
    n : int
        Samples in the trajectory.
    max_points : int
        Evenly spread points (the ``keep`` indices come on top).
    keep : sequence of int
        Indices that must be vertices of the path (waypoints, ends of violating intervals).

    Returns
    -------
    (K,) int array, sorted, unique, first 0 and last ``n - 1``.
    """
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    base = np.rint(np.linspace(0, n - 1, min(n, max(2, int(max_points))))).astype(np.int64)
    extra = np.asarray(keep, dtype=np.int64).reshape(-1)
    extra = extra[(extra >= 0) & (extra < n)]
    return np.unique(np.concatenate([base, extra, [0, n - 1]]))


def path_segments(
    geom: Geometry,
    poses: np.ndarray,
    report: ValidationReport,
    home_margin: float,
    keep: Sequence[int] | np.ndarray = (),
    max_points: int = MAX_PATH_POINTS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line segments of the planned pivot path, coloured by the smallest margin along each.

    Parameters
    ----------
    geom : Geometry
    poses : (N, 6) array, mm / deg
    report : ValidationReport
        Its ``worst_margin`` (smallest normalised margin per sample) colours the path.
    home_margin : float
        ``worst_margin`` of the home pose at rest; margins are divided by it, so the path is
        green where it is as safe as home (the colour stops of
        :func:`hexview.viewer._scene_math.margin_colors`).
    keep : sequence of int
        Indices that must be vertices (waypoints).
    max_points : int

    Returns
    -------
    points : (K, 2, 3) float32 array, m
        Segment end points at the platform frame origin ``(x, y, home_z + z)``.
    colors : (K, 2, 3) uint8 array
        Exactly :data:`~hexview.viewer._scene_math.RED` on segments holding an infeasible
        sample, and only there (feasible segments are coloured at least
        :data:`FEASIBLE_FLOOR`).
    fraction : (K,) array
        The colour value of each segment (≤ 0 where infeasible).
    """
    poses = np.asarray(poses, dtype=float)
    n = poses.shape[0]
    bad = report.violating
    edges = []
    for iv in report.intervals:
        edges += [iv.index_start - 1, iv.index_start, iv.index_end, iv.index_end + 1]
    idx = path_indices(n, max_points, np.concatenate([np.asarray(keep, np.int64).reshape(-1),
                                                      np.asarray(edges, np.int64)]))
    if idx.size < 2:  # a single sample: a zero-length segment keeps the arrays well-formed
        idx = np.array([0, 0]) if n else np.zeros(0, np.int64)
    if idx.size == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8), np.zeros(0)
    starts, ends = idx[:-1], idx[1:]
    worst = np.asarray(report.worst_margin, dtype=float)
    seg_min = np.minimum(np.minimum.reduceat(worst, starts), worst[ends])
    seg_bad = np.maximum(np.maximum.reduceat(bad.astype(np.int8), starts), bad[ends]) > 0
    frac = seg_min / max(float(home_margin), 1e-9)
    frac = np.where(seg_bad, np.minimum(frac, -1e-6), np.maximum(frac, 1e-6))
    # Feasible segments never get the exact infeasible red: a feasible path close to a limit
    # is drawn a red-amber, so "red" in the picture (and in tests) means infeasible.
    colors = sm.margin_colors(np.where(seg_bad, frac, np.maximum(frac, FEASIBLE_FLOOR)))
    colors[seg_bad] = sm.RED.astype(np.uint8)
    xyz = np.column_stack([poses[:, 0], poses[:, 1], geom.home_z + poses[:, 2]]) * sm.SCALE
    points = np.stack([xyz[starts], xyz[ends]], axis=1).astype(np.float32)
    return points, np.repeat(colors[:, None, :], 2, axis=1), frac


def pose_from_transform(geom: Geometry, position: Sequence[float],
                        wxyz: Sequence[float]) -> np.ndarray:
    """Pose (mm / deg) of a platform frame drawn at a scene ``position`` (m) and ``wxyz``."""
    p = np.asarray(position, dtype=float) / sm.SCALE
    rot = vtf.SO3(np.asarray(wxyz, dtype=float)).as_matrix()
    angles = angles_from_rotation(rot)
    return np.array([p[0], p[1], p[2] - geom.home_z, *np.asarray(angles).reshape(3)])


def home_margin(geom: Geometry) -> float:
    """Smallest normalised validation margin at home, at rest (the path's colour reference)."""
    rep = validate_samples(geom, np.zeros(1), np.zeros((1, 6)), np.zeros((1, 6)),
                           np.zeros((1, 6)))
    return float(rep.worst_margin[0])


def _fmt(v: float) -> str:
    return f"{v:.3f}".rstrip("0").rstrip(".") if abs(v) < 1e6 else f"{v:g}"


# -- the panel --------------------------------------------------------------------------------
class TrajectoryPanel:
    """Waypoints, planning, path, playback and waypoint files.

    The API works without a browser (tests, scripts): :meth:`add_waypoint`,
    :meth:`delete_waypoint`, :meth:`move_waypoint`, :meth:`set_waypoints`, :meth:`load`,
    :meth:`save`, :meth:`request_plan` (background; :meth:`wait_idle` waits), :meth:`play`,
    :meth:`pause`, :meth:`seek`. Indices in the API are 0-based; the GUI numbers waypoints from
    1.

    Attributes
    ----------
    validated : ValidatedTrajectory or None
        The last plan (feasible or not); :meth:`current` returns it only while the waypoints
        and the geometry are still the ones it was planned for.
    path_points, path_colors, path_fraction : arrays
        What was drawn for the path (see :func:`path_segments`).
    """

    def __init__(self, app: HexapodViewer) -> None:
        self.app = app
        self._lock = threading.RLock()
        self._waypoints: list[np.ndarray] = []
        self._version = 0  # bumped on every waypoint edit
        self._planned_version = -1
        self._planned_geometry = -1
        self.validated: ValidatedTrajectory | None = None
        self.plan_ms: float | None = None
        self.error: str | None = None
        self.planning = False
        self.path_points = np.zeros((0, 2, 3), np.float32)
        self.path_colors = np.zeros((0, 2, 3), np.uint8)
        self.path_fraction = np.zeros(0)
        self.play_time = 0.0
        self.playing = False
        self._play_thread: threading.Thread | None = None
        self._play_stop = threading.Event()
        self._slider_echo: float | None = None
        self._plan_listeners: list[Callable[[TrajectoryPanel], None]] = []
        self._path_node: viser.LineSegmentsHandle | None = None
        self._wp_node: viser.PointCloudHandle | None = None
        self._gizmo: viser.TransformControlsHandle | None = None
        self._home_margin = home_margin(app.geometry)

        gui = app.server.gui
        with gui.add_folder("Trajectory"):
            self.listing = gui.add_markdown("no waypoints")
            self.add_button = gui.add_button("Add waypoint", hint="append the current pose")
            self.gizmo_box = gui.add_checkbox(
                "waypoint gizmo", False,
                hint="drag the gizmo: the platform follows; releasing it appends a waypoint")
            self.selected = gui.add_number("waypoint #", initial_value=1, min=1, step=1,
                                           hint="the waypoint the buttons below act on")
            self.up_button = gui.add_button("Move up")
            self.down_button = gui.add_button("Move down")
            self.goto_button = gui.add_button("Go to waypoint")
            self.delete_button = gui.add_button("Delete waypoint")
            self.clear_button = gui.add_button("Clear waypoints")
            self.speed_scale = gui.add_number(
                "planning speed ×", initial_value=1.0, min=0.05, max=10.0, step=0.05,
                hint="scales the default per-axis velocity limits of the planner")
            self.pass_box = gui.add_checkbox("pass through waypoints", False,
                                             hint="don't stop at inner waypoints")
            self.plan_button = gui.add_button("Plan", color="green")
            self.summary = gui.add_markdown("not planned")
            self.play_button = gui.add_button("Play")
            self.pause_button = gui.add_button("Pause")
            self.speed = gui.add_dropdown("playback speed ×", SPEEDS, initial_value="1")
            self.time_slider = gui.add_slider("playback time (s)", min=0.0, max=1.0, step=0.01,
                                              initial_value=0.0, disabled=True)
            self.file_box = gui.add_text("waypoint file",
                                         initial_value=str(app.out_dir / "waypoints.csv"),
                                         hint="CSV with columns x,y,z,rx,ry,rz (mm, deg)")
            self.load_button = gui.add_button("Load waypoints")
            self.save_button = gui.add_button("Save waypoints")
            self.message = gui.add_markdown("")

        self.add_button.on_click(lambda e: self._guarded(e, self.add_waypoint))
        self.gizmo_box.on_update(lambda _e: self.show_gizmo(bool(self.gizmo_box.value)))
        self.up_button.on_click(lambda e: self._guarded(e, self.move_waypoint, self._sel(), -1))
        self.down_button.on_click(lambda e: self._guarded(e, self.move_waypoint, self._sel(), 1))
        self.goto_button.on_click(lambda e: self._guarded(e, self.go_to_waypoint, self._sel()))
        self.delete_button.on_click(lambda e: self._guarded(e, self.delete_waypoint, self._sel()))
        self.clear_button.on_click(lambda e: self._guarded(e, self.clear_waypoints))
        self.plan_button.on_click(lambda e: self._guarded(e, self.request_plan))
        self.play_button.on_click(lambda e: self._guarded(e, self.play))
        self.pause_button.on_click(lambda _e: self.pause())
        self.time_slider.on_update(self._on_time_slider)
        self.load_button.on_click(lambda e: self._guarded(e, self.load, self.file_box.value))
        self.save_button.on_click(lambda e: self._guarded(e, self.save, self.file_box.value))

        self._worker = LatestWorker(self._plan_job, name="hexview-plan",
                                    on_error=self._on_plan_error)
        app.on_geometry(self._on_geometry)
        app.on_pose_set(self._on_pose_set)
        app.add_state_field("trajectory", self.state_dict)

    # -- plumbing ---------------------------------------------------------------------------
    def on_plan(self, cb: Callable[[TrajectoryPanel], None]) -> Callable[[TrajectoryPanel], None]:
        """Call ``cb(panel)`` after every plan, waypoint edit or geometry change."""
        self._plan_listeners.append(cb)
        return cb

    def _notify(self) -> None:
        for cb in self._plan_listeners:
            cb(self)
        self.app.write_state()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait for a running plan (playback is not waited for)."""
        return self._worker.wait_idle(timeout)

    def stop(self) -> None:
        """Stop playback and the planning thread."""
        self.pause()
        self._worker.stop()

    def _sel(self) -> int:
        return int(self.selected.value) - 1

    def _guarded(self, event: viser.GuiEvent | None, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a GUI action; show a failure in the panel and as a notification."""
        try:
            result = fn(*args)
        except (WaypointError, ValueError, IndexError, OSError) as exc:
            self._fail(str(exc), event)
            return None
        return result

    def _fail(self, text: str, event: viser.GuiEvent | None = None) -> None:
        self.message.content = f"**error:** {text}"
        if event is not None and event.client is not None:
            event.client.add_notification("Trajectory", text, color="red",
                                          auto_close_seconds=8.0)

    # -- waypoints --------------------------------------------------------------------------
    @property
    def waypoints(self) -> np.ndarray:
        """(M, 6) copy of the waypoints, mm / deg."""
        with self._lock:
            return np.array(self._waypoints, dtype=float).reshape(-1, 6)

    def _edited(self, select: int | None = None) -> None:
        with self._lock:
            self._version += 1
            m = len(self._waypoints)
        self.selected.max = max(m, 1)
        if select is not None:
            self.selected.value = select + 1
        elif int(self.selected.value) > max(m, 1):
            self.selected.value = max(m, 1)
        self._draw_waypoints()
        self._refresh_listing()
        self._refresh_summary()
        self._notify()

    def add_waypoint(self, pose: Sequence[float] | np.ndarray | None = None) -> int:
        """Append ``pose`` (default: the current pose); returns its 0-based index."""
        p = self.app.pose if pose is None else np.asarray(pose, dtype=float).reshape(6)
        if not np.isfinite(p).all():
            raise ValueError(f"waypoint must be finite, got {p.tolist()}")
        with self._lock:
            self._waypoints.append(p.copy())
            k = len(self._waypoints) - 1
        self.message.content = f"waypoint {k + 1} added"
        self._edited(select=k)
        return k

    def delete_waypoint(self, index: int) -> None:
        """Remove waypoint ``index`` (0-based)."""
        with self._lock:
            self._check_index(index)
            del self._waypoints[index]
        self.message.content = f"waypoint {index + 1} deleted"
        self._edited()

    def move_waypoint(self, index: int, delta: int) -> int:
        """Move waypoint ``index`` by ``delta`` places (−1 = up); returns its new index."""
        with self._lock:
            self._check_index(index)
            new = int(np.clip(index + delta, 0, len(self._waypoints) - 1))
            wp = self._waypoints.pop(index)
            self._waypoints.insert(new, wp)
        self.message.content = f"waypoint {index + 1} is now {new + 1}"
        self._edited(select=new)
        return new

    def go_to_waypoint(self, index: int) -> None:
        """Move the displayed machine to waypoint ``index``."""
        with self._lock:
            self._check_index(index)
            p = self._waypoints[index].copy()
        self.pause()
        self.app.set_pose(p, source=self)

    def clear_waypoints(self) -> None:
        with self._lock:
            self._waypoints.clear()
        self.message.content = "waypoints cleared"
        self._edited()

    def set_waypoints(self, waypoints: np.ndarray | Sequence[Sequence[float]]) -> None:
        """Replace all waypoints with an (M, 6) array (mm / deg)."""
        w = np.asarray(waypoints, dtype=float)
        if w.size == 0:
            w = w.reshape(0, 6)
        if w.ndim != 2 or w.shape[1] != 6 or not np.isfinite(w).all():
            raise ValueError(f"waypoints must be a finite (M, 6) array, got shape {w.shape}")
        with self._lock:
            self._waypoints = [row.copy() for row in w]
        self._edited()

    def _check_index(self, index: int) -> None:
        m = len(self._waypoints)
        if not 0 <= index < m:
            raise IndexError(f"no waypoint {index + 1} (there are {m})")

    def load(self, path: str | Path) -> int:
        """Replace the waypoints with a waypoint CSV (x,y,z,rx,ry,rz); returns the count.

        Raises
        ------
        WaypointError
            Naming the file, line and column.
        """
        path = Path(path).expanduser()
        w, through = load_waypoints_csv(path)
        self.set_waypoints(w)
        if through[1:-1].any():
            self.pass_box.value = True
        self.message.content = f"loaded {len(w)} waypoints from `{path}`"
        return len(w)

    def save(self, path: str | Path) -> Path:
        """Write the waypoints as a waypoint CSV (folders created); returns the path."""
        w = self.waypoints
        if len(w) == 0:
            raise ValueError("no waypoints to save")
        path = Path(path).expanduser()
        path.parent.mkdir(parents=True, exist_ok=True)
        save_waypoints_csv(path, w, comment="hexview waypoints (mm, deg)")
        self.app.saved.append(str(path))
        self.message.content = f"saved {len(w)} waypoints to `{path}`"
        self.app.write_state()
        return path

    # -- gizmo ------------------------------------------------------------------------------
    def show_gizmo(self, on: bool) -> None:
        """Show (or remove) the drag gizmo at the platform frame."""
        if not on:
            if self._gizmo is not None:
                self._gizmo.remove()
                self._gizmo = None
            return
        if self._gizmo is not None:
            return
        geom = self.app.geometry
        pos, wxyz = sm.platform_transform(geom, self.app.pose)
        r = max(geom.base_radius, geom.platform_radius)
        self._gizmo = self.app.server.scene.add_transform_controls(
            GIZMO_NODE, scale=0.5 * r * sm.SCALE, position=tuple(pos), wxyz=tuple(wxyz),
            depth_test=False)
        self._gizmo.on_update(self._on_gizmo)

    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        pose = pose_from_transform(self.app.geometry, event.target.position, event.target.wxyz)
        self.app.set_pose(pose, source=self)
        if event.phase == "end":
            self.add_waypoint(pose)

    def _on_pose_set(self, pose: np.ndarray, source: object) -> None:
        if source is self or self._gizmo is None:
            return
        pos, wxyz = sm.platform_transform(self.app.geometry, pose)
        self._gizmo.position = tuple(pos)
        self._gizmo.wxyz = tuple(wxyz)

    # -- planning ---------------------------------------------------------------------------
    def motion_limits(self) -> MotionLimits:
        """Planner limits: the defaults with the velocities scaled by *planning speed ×*."""
        s = float(self.speed_scale.value)
        base = MotionLimits()
        return MotionLimits(velocity=tuple(v * s for v in base.velocity),
                            acceleration=base.acceleration, jerk=base.jerk)

    def request_plan(self) -> None:
        """Plan and validate the current waypoints in the background thread."""
        if len(self.waypoints) < 2:
            raise ValueError("need at least 2 waypoints to plan")
        self.pause()
        self.planning = True
        self.summary.content = "planning…"
        self.plan_button.disabled = True
        self.app.write_state()
        self._worker.request()

    def _plan_job(self) -> None:
        with self._lock:
            w = self.waypoints
            version = self._version
        snap = self.app.state.snapshot()
        geom = snap.geometry
        try:
            if len(w) < 2:
                raise ValueError("need at least 2 waypoints to plan")
            t0 = time.perf_counter()
            traj = plan(w, self.motion_limits(), pass_through=bool(self.pass_box.value),
                        source="viewer waypoints")
            vt = certify(geom, traj)
            self.plan_ms = 1e3 * (time.perf_counter() - t0)
            points, colors, frac = path_segments(geom, traj.poses, vt.report,
                                                 self._home_margin, traj.waypoint_indices)
            with self._lock:
                self.validated = vt
                self._planned_version = version
                self._planned_geometry = snap.geometry_version
                self.path_points, self.path_colors, self.path_fraction = points, colors, frac
                self.play_time = 0.0
                self.error = None
            self._draw_path()
            dur = max(traj.duration, 0.01)
            self.time_slider.max = float(np.ceil(dur * 100) / 100)
            self.time_slider.disabled = False
            self._set_slider(0.0)
        finally:
            self.planning = False
            self.plan_button.disabled = False
            self._refresh_summary()
            self._notify()

    def _on_plan_error(self, exc: BaseException) -> None:
        self.error = f"planning failed: {type(exc).__name__}: {exc}"
        self.summary.content = f"**error:** {self.error}"
        self.app.write_state()

    def current(self) -> ValidatedTrajectory | None:
        """The last plan if it still belongs to the current waypoints and geometry."""
        with self._lock:
            vt = self.validated
            if vt is None or self._planned_version != self._version:
                return None
            if self._planned_geometry != self.app.state.snapshot().geometry_version:
                return None
            return vt

    @property
    def stale(self) -> bool:
        """True when there is a plan but the waypoints or the geometry changed since."""
        return self.validated is not None and self.current() is None

    def _on_geometry(self, snap: Any) -> None:
        self._home_margin = home_margin(snap.geometry)
        self._refresh_listing()
        if self.validated is not None and len(self.waypoints) >= 2:
            self.request_plan()  # the old plan was validated for the old geometry
        else:
            self._notify()

    # -- drawing ----------------------------------------------------------------------------
    def _draw_path(self) -> None:
        scene = self.app.server.scene
        if self._path_node is not None:
            self._path_node.remove()
            self._path_node = None
        if len(self.path_points):
            self._path_node = scene.add_line_segments(
                PATH_NODE, points=self.path_points, colors=self.path_colors, thickness=6.0,
                thickness_units="screen")

    def _draw_waypoints(self) -> None:
        w = self.waypoints
        if self._wp_node is not None:
            self._wp_node.remove()
            self._wp_node = None
        if len(w):
            geom = self.app.geometry
            pts = np.column_stack([w[:, 0], w[:, 1], geom.home_z + w[:, 2]]) * sm.SCALE
            r = max(geom.base_radius, geom.platform_radius)
            self._wp_node = self.app.server.scene.add_point_cloud(
                WAYPOINTS_NODE, points=pts.astype(np.float32), colors=WAYPOINT_COLOR,
                point_size=max(0.04 * r, 3.0) * sm.SCALE, point_shape="circle",
                precision="float32")

    def _refresh_listing(self) -> None:
        w = self.waypoints
        if not len(w):
            self.listing.content = "no waypoints: set a pose and press *Add waypoint*"
            return
        ok = evaluate_constraints(self.app.geometry, w).feasible
        rows = ["| # | " + " | ".join(AXES) + " | |", "|---" * 8 + "|"]
        for k, (p, f) in enumerate(zip(w, ok, strict=True)):
            rows.append(f"| {k + 1} | " + " | ".join(_fmt(v) for v in p)
                        + (" | ok |" if f else " | **outside** |"))
        self.listing.content = (f"**{len(w)} waypoints** (mm, °)\n\n" + "\n".join(rows))

    def _refresh_summary(self) -> None:
        vt = self.validated
        if self.error is not None:
            self.summary.content = f"**error:** {self.error}"
            return
        if vt is None:
            self.summary.content = "not planned"
            return
        rep = vt.report
        head = ("**FEASIBLE**" if rep.feasible else "**INFEASIBLE**") + (
            f": {rep.duration_s:.2f} s, {rep.samples:,} samples at "
            f"{vt.trajectory.rate_hz:g} Hz")
        lines = [head]
        if rep.first_violation is not None:
            v = rep.first_violation
            lines.append(f"first violation at t = {v.t:.3f} s: leg {v.leg} "
                         f"{v.constraint.replace('_', ' ')}, margin {v.margin:.3g} {v.unit}; "
                         f"{len(rep.intervals)} violating interval(s), drawn red")
        else:
            name, c = min(rep.closest.items(), key=lambda kv: kv[1].margin
                          / max(self._scale(kv[0]), 1e-9))
            lines.append(f"tightest: leg {c.leg} {name.replace('_', ' ')}, margin "
                         f"{c.margin:.3g} {c.unit} at t = {c.t:.3f} s")
        if self.stale:
            lines.append("*stale: waypoints or geometry changed since; press Plan*")
        self.summary.content = "\n\n".join(lines)

    def _scale(self, constraint: str) -> float:
        geom = self.app.geometry
        if constraint.startswith("stroke"):
            return geom.stroke
        if constraint.endswith("inclination"):
            return geom.max_inclination
        vt = self.validated
        lim = vt.report.limits if vt is not None else None
        if lim is not None and constraint == "leg_velocity":
            return float(min(lim.leg_velocity))
        if lim is not None and constraint == "leg_acceleration":
            return float(min(lim.leg_acceleration))
        return 1.0

    # -- playback ---------------------------------------------------------------------------
    def pose_at(self, t: float) -> np.ndarray:
        """Pose of the planned trajectory at time ``t`` (s, clamped; linear between samples)."""
        vt = self.validated
        if vt is None:
            raise ValueError("nothing planned")
        traj = vt.trajectory
        tt = float(np.clip(t, traj.t[0], traj.t[-1]))
        return np.array([np.interp(tt, traj.t, traj.poses[:, k]) for k in range(6)])

    def seek(self, t: float) -> None:
        """Show the planned pose at time ``t`` (s)."""
        vt = self.validated
        if vt is None:
            raise ValueError("nothing planned")
        self.play_time = float(np.clip(t, 0.0, vt.trajectory.duration))
        self.app.set_pose(self.pose_at(self.play_time), source=self)
        self._set_slider(self.play_time)

    def play(self) -> None:
        """Play the planned trajectory from the slider time at *playback speed ×* (restarts
        from 0 at the end)."""
        vt = self.validated
        if vt is None:
            raise ValueError("nothing planned: press Plan first")
        if self.playing:
            return
        if self.play_time >= vt.trajectory.duration - 1e-9:
            self.play_time = 0.0
        self._play_stop.clear()
        self.playing = True
        self._play_thread = threading.Thread(target=self._play_loop, args=(vt,),
                                             name="hexview-playback", daemon=True)
        self._play_thread.start()
        self.app.write_state()

    def pause(self) -> None:
        """Stop playback where it is."""
        self._play_stop.set()
        th = self._play_thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout=2.0)
        self._play_thread = None
        if self.playing:
            self.playing = False
            self.app.write_state()

    def _play_loop(self, vt: ValidatedTrajectory) -> None:
        duration = vt.trajectory.duration
        period = 1.0 / PLAYBACK_FPS
        last = time.monotonic()
        try:
            while not self._play_stop.wait(period):
                now = time.monotonic()
                self.play_time = min(self.play_time + (now - last) * float(self.speed.value),
                                     duration)
                last = now
                self.app.set_pose(self.pose_at(self.play_time), source=self)
                self._set_slider(self.play_time)
                if self.play_time >= duration:
                    break
        finally:
            self.playing = False
            self.app.write_state()

    def _set_slider(self, t: float) -> None:
        v = float(min(t, self.time_slider.max))
        self._slider_echo = v
        self.time_slider.value = v

    def _on_time_slider(self, _event: viser.GuiEvent) -> None:
        v = float(self.time_slider.value)
        if self._slider_echo is not None and abs(v - self._slider_echo) < 1e-9:
            return  # our own update
        if self.validated is None:
            return
        self.pause()
        self.seek(v)

    # -- state file -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        vt = self.validated
        rep = vt.report if vt is not None else None
        fv = rep.first_violation if rep is not None else None
        return {
            "waypoints": len(self._waypoints),
            "waypoint_list": self.waypoints.tolist(),
            "planning": self.planning,
            "planned": vt is not None,
            "stale": self.stale,
            "duration_s": None if rep is None else rep.duration_s,
            "feasible": None if rep is None else bool(rep.feasible),
            "first_violation": None if fv is None else fv.describe(),
            "plan_ms": self.plan_ms,
            "path_segments": int(len(self.path_points)),
            "path_red_segments": int((self.path_fraction <= 0).sum()),
            "playing": self.playing,
            "playback_time": self.play_time,
            "playback_speed": float(self.speed.value),
            "error": self.error,
        }
