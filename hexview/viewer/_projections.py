"""The paper's 2D views of the workspace: XY, XZ and YZ projections at the current orientation.

Each view shows, in pose-translation coordinates (mm, relative to home):

- the **outline** of the whole translational workspace projected onto the plane (its
  silhouette), from the exact method's grid points (:func:`hexview.workspace.
  translational_workspace`, ``method="exact"``) at step Δ: a cell is inside when some grid
  point projects onto it, and the outline is the 0.5 contour of that occupancy (so it lies
  within one step of the exact silhouette);
- the **slice** through the current pose (the plane z = z_pose for XY, y = y_pose for XZ,
  x = x_pose for YZ): the zero contour of the normalised min margin sampled at Δ/2 in that
  plane;
- the current pose as a point, the planned path projected (red where it violates), and the
  single-axis limits as ticks on the top and right axes.

:func:`compute_projections` is pure numpy (no matplotlib); :func:`projection_figure` draws one
plane with matplotlib's Agg canvas (no pyplot, thread-safe per figure).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexview.constraints import min_normalized_margin
from hexview.geometry import Geometry

__all__ = [
    "PLANES",
    "PlaneView",
    "Projections",
    "compute_projections",
    "figure_image",
    "outline_points",
    "ProjectionCanvas",
    "projection_figure",
    "save_figure",
]

#: plane → (horizontal axis, vertical axis, normal axis), indices into (x, y, z).
PLANES: dict[str, tuple[int, int, int]] = {"xy": (0, 1, 2), "xz": (0, 2, 1), "yz": (1, 2, 0)}
#: Default step Δ of the outline grid, mm (the exact map at 1.5 mm takes ≈ 15 ms).
STEP = 1.5


@dataclass
class PlaneView:
    """One 2D view.

    Attributes
    ----------
    plane : str
        ``"xy"``, ``"xz"`` or ``"yz"``.
    axes : (int, int, int)
        Horizontal, vertical and normal axis.
    outline : list of (M, 2) arrays, mm
        Silhouette outline polylines (closed ones repeat their first point).
    slice_lines : list of (M, 2) arrays, mm
        Outline of the slice through the current pose.
    slice_at : float, mm
        The normal coordinate of that slice.
    pose : (2,) array, mm
    path : (P, 2) array or None, mm
    path_bad : (P,) bool array or None
    waypoints : (W, 2) array or None, mm
    limits : ((lo, hi), (lo, hi)) or None
        Single-axis limits of the horizontal and vertical axis, mm.
    occupancy, slice_field : 2D arrays and their axes, for drawing the filled regions.
    """

    plane: str
    axes: tuple[int, int, int]
    outline: list[np.ndarray]
    slice_lines: list[np.ndarray]
    slice_at: float
    pose: np.ndarray
    path: np.ndarray | None = None
    path_bad: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    limits: tuple[tuple[float, float], tuple[float, float]] | None = None
    grid: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass
class Projections:
    """The three views at one orientation, with what went into them."""

    views: dict[str, PlaneView]
    orientation: tuple[float, float, float]
    step: float
    compute_ms: float
    empty: bool = False
    grid_points: np.ndarray | None = field(default=None, repr=False)
    """The exact map's grid points (mm) the outlines came from."""


def _contours(u: np.ndarray, v: np.ndarray, z: np.ndarray, level: float) -> list[np.ndarray]:
    """Polylines where ``z`` (indexed [u, v]) crosses ``level`` (contourpy, marching squares)."""
    import contourpy

    if z.shape[0] < 2 or z.shape[1] < 2:
        return []
    gen = contourpy.contour_generator(u, v, np.ascontiguousarray(z.T), name="serial")
    return [np.asarray(line, float) for line in gen.lines(level) if len(line) > 1]


def _axis(values: np.ndarray, step: float) -> np.ndarray:
    """Grid coordinates (multiples of ``step``) covering ``values`` with one empty cell each
    side, so closed outlines stay closed."""
    k = np.rint(values / step).astype(np.int64)
    return np.arange(k.min() - 1, k.max() + 2) * step


def _silhouette(points: np.ndarray, i: int, j: int, step: float):
    u, v = _axis(points[:, i], step), _axis(points[:, j], step)
    occ = np.zeros((len(u), len(v)))
    iu = np.rint(points[:, i] / step).astype(np.int64) - int(np.rint(u[0] / step))
    iv = np.rint(points[:, j] / step).astype(np.int64) - int(np.rint(v[0] / step))
    occ[iu, iv] = 1.0
    return u, v, occ


def _slice(geom: Geometry, pose: np.ndarray, axes: tuple[int, int, int],
           box: np.ndarray, step: float):
    i, j, k = axes
    u = np.arange(np.floor(box[i, 0] / step) - 1, np.ceil(box[i, 1] / step) + 2) * step
    v = np.arange(np.floor(box[j, 0] / step) - 1, np.ceil(box[j, 1] / step) + 2) * step
    gu, gv = np.meshgrid(u, v, indexing="ij")
    poses = np.empty((gu.size, 6))
    poses[:, i], poses[:, j], poses[:, k] = gu.ravel(), gv.ravel(), pose[k]
    poses[:, 3:] = pose[3:]
    m = min_normalized_margin(geom, poses).reshape(gu.shape)
    return u, v, m


def compute_projections(
    geom: Geometry,
    pose: np.ndarray,
    *,
    step: float = STEP,
    path: np.ndarray | None = None,
    path_bad: np.ndarray | None = None,
    waypoints: np.ndarray | None = None,
    limits: dict[str, Any] | None = None,
    grid_points: np.ndarray | None = None,
) -> Projections:
    """The XY, XZ and YZ views at ``pose``'s orientation (slices through its translation).

    Parameters
    ----------
    geom : Geometry
    pose : (6,) array, mm / deg
    step : float, mm
        Δ of the exact map behind the outlines; the slices are sampled at Δ/2.
    path : (P, 6) or (P, 3) array, optional
        Planned poses (only x, y, z are drawn).
    path_bad : (P,) bool array, optional
        Samples that violate a limit (drawn red).
    waypoints : (W, 6) array, optional
    limits : dict axis → object with ``min`` / ``max``, optional
        Single-axis limits (e.g. :func:`hexview.limits.axis_limits`), drawn as ticks.
    grid_points : (M, 3) array, optional
        The exact map's grid points at this orientation and ``step`` from an earlier call
        (:attr:`Projections.grid_points`): a pure translation changes only the slices.
    """
    from hexview.workspace import translational_workspace

    t0 = time.perf_counter()
    pose = np.asarray(pose, dtype=float).reshape(6)
    orient = tuple(float(a) for a in pose[3:])
    if grid_points is None:
        grid_points = translational_workspace(geom, orient, step, "exact", max_points=None,
                                              error_bound=False, exact_extents=False).points
    pts = np.asarray(grid_points, dtype=float).reshape(-1, 3)
    empty = len(pts) == 0
    box = (np.column_stack([pts.min(axis=0) - step, pts.max(axis=0) + step]) if not empty
           else np.array([[pose[a] - step, pose[a] + step] for a in range(3)]))
    # the slice must cover the pose even when it is outside the workspace
    box = np.column_stack([np.minimum(box[:, 0], pose[:3]), np.maximum(box[:, 1], pose[:3])])
    views = {}
    for name, (i, j, k) in PLANES.items():
        grid: dict[str, Any] = {}
        outline: list[np.ndarray] = []
        if not empty:
            u, v, occ = _silhouette(pts, i, j, step)
            outline = _contours(u, v, occ, 0.5)
            grid["occupancy"] = (u, v, occ)
        su, sv, sm_ = _slice(geom, pose, (i, j, k), box, 0.5 * step)
        grid["slice"] = (su, sv, sm_)
        lim = None
        if limits is not None:
            a, b = limits["xyz"[i]], limits["xyz"[j]]
            lim = ((float(a.min), float(a.max)), (float(b.min), float(b.max)))
        p2 = None if path is None else np.asarray(path, float)[:, [i, j]]
        w2 = None if waypoints is None or not len(waypoints) else np.asarray(waypoints,
                                                                               float)[:, [i, j]]
        views[name] = PlaneView(name, (i, j, k), outline, _contours(su, sv, sm_, 0.0),
                                float(pose[k]), pose[[i, j]].copy(), p2,
                                None if path_bad is None else np.asarray(path_bad, bool),
                                w2, lim, grid)
    return Projections(views, orient, float(step), 1e3 * (time.perf_counter() - t0), empty,
                       pts)


def outline_points(lines: list[np.ndarray], spacing: float) -> np.ndarray:
    """Points along polylines at most ``spacing`` apart, (K, 2) (for distance checks)."""
    out = []
    for line in lines:
        seg = np.diff(line, axis=0)
        n = np.maximum(np.ceil(np.linalg.norm(seg, axis=1) / spacing), 1).astype(int)
        for a, d, m in zip(line[:-1], seg, n, strict=True):
            out.append(a + np.outer(np.arange(m) / m, d))
        out.append(line[-1:])
    return np.concatenate(out) if out else np.zeros((0, 2))


_LABELS = ("x (mm)", "y (mm)", "z (mm)")
OUTLINE_COLOR = "#4d4d4d"
SLICE_COLOR = "#2166ac"
PATH_COLOR = "#1b9e4b"
BAD_COLOR = "#d7301f"
LIMIT_COLOR = "#b2182b"


class ProjectionCanvas:
    """A persistent matplotlib Figure (Agg canvas) for one view, updated in place.

    Re-creating a figure costs most of its draw time in new axes, ticks and texts; the live
    panel keeps one canvas per plane and only swaps the data of its artists.
    """

    def __init__(self, size_px: tuple[int, int] = (330, 300), dpi: int = 100) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import PathPatch
        from matplotlib.path import Path as MplPath

        self._path_cls = MplPath
        fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi, facecolor="white")
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0.19, 0.15, 0.66, 0.66))
        ax.tick_params(labelsize=6.5, length=2.5)
        ax.grid(True, lw=0.3, color="#bbbbbb")
        empty = MplPath(np.zeros((1, 2)))
        self.fill_outline = ax.add_patch(PathPatch(empty, fc="#e6e6e6", ec="none"))
        self.fill_slice = ax.add_patch(PathPatch(empty, fc="#c6dbef", ec="none"))
        (self.outline,) = ax.plot([], [], color=OUTLINE_COLOR, lw=1.0)
        (self.slice,) = ax.plot([], [], color=SLICE_COLOR, lw=1.2)
        (self.path,) = ax.plot([], [], color=PATH_COLOR, lw=1.4)
        (self.bad,) = ax.plot([], [], color=BAD_COLOR, lw=2.6)
        (self.wp,) = ax.plot([], [], ls="none", marker="o", ms=8, mfc="#2c2c8c", mec="none")
        (self.pose,) = ax.plot([], [], marker="o", ms=6, mfc=BAD_COLOR, mec="black", mew=0.8,
                               ls="none", zorder=10)  # over the waypoint marks
        self.wp_labels: list[Any] = []
        top, right = ax.get_xaxis_transform(), ax.get_yaxis_transform()
        self.vlines = [ax.axvline(0, color=LIMIT_COLOR, lw=0.5, ls=":", visible=False)
                       for _ in range(2)]
        self.hlines = [ax.axhline(0, color=LIMIT_COLOR, lw=0.5, ls=":", visible=False)
                       for _ in range(2)]
        # the single-axis limits: red ticks with their values outside the top and right
        # spines (axes-fraction transforms; cheaper to draw than secondary axes)
        self.vticks = [ax.plot([], [], color=LIMIT_COLOR, lw=1.2, transform=top,
                               clip_on=False)[0] for _ in range(2)]
        self.hticks = [ax.plot([], [], color=LIMIT_COLOR, lw=1.2, transform=right,
                               clip_on=False)[0] for _ in range(2)]
        self.vtexts = [ax.text(0, 1.04, "", transform=top, fontsize=6, color=LIMIT_COLOR,
                               ha="center", va="bottom") for _ in range(2)]
        self.htexts = [ax.text(1.04, 0, "", transform=right, fontsize=6, color=LIMIT_COLOR,
                               ha="left", va="center") for _ in range(2)]
        self.title = fig.text(0.5, 0.985, "", fontsize=6.5, ha="center", va="top")
        fig.text(0.5, 0.935, "grey: projection · blue: slice · red ticks: axis limits",
                 fontsize=5.8, ha="center", va="top", color="#555555")
        self.fig, self.ax = fig, ax

    def _compound(self, lines: list[np.ndarray]) -> Any:
        if not lines:
            return self._path_cls(np.zeros((1, 2)))
        return self._path_cls.make_compound_path(*(self._path_cls(ln, closed=True)
                                                   for ln in lines))

    @staticmethod
    def _joined(lines: list[np.ndarray]) -> np.ndarray:
        """Polylines as one array with NaN rows between them (one Line2D draws them all)."""
        if not lines:
            return np.zeros((0, 2))
        gap = np.full((1, 2), np.nan)
        return np.concatenate([part for ln in lines for part in (ln, gap)])

    def update(self, view: PlaneView, orientation: tuple[float, float, float]) -> Any:
        """Show ``view``; returns the Figure."""
        i, j, k = view.axes
        ax = self.ax
        self.fill_outline.set_path(self._compound(view.outline))
        self.fill_slice.set_path(self._compound(view.slice_lines))
        self.outline.set_data(*self._joined(view.outline).T)
        self.slice.set_data(*self._joined(view.slice_lines).T)
        p = view.path if view.path is not None else np.zeros((0, 2))
        self.path.set_data(p[:, 0], p[:, 1])
        bad = (np.where(view.path_bad, p[:, 1], np.nan) if view.path_bad is not None
               and len(p) else np.zeros(0))
        self.bad.set_data(p[:, 0] if len(bad) else [], bad)
        w = view.waypoints if view.waypoints is not None else np.zeros((0, 2))
        self.wp.set_data(w[:, 0], w[:, 1])
        for t in self.wp_labels:
            t.remove()
        self.wp_labels = [ax.text(a, b, str(n), fontsize=5.5, color="white", ha="center",
                                  va="center", zorder=9)
                          for n, (a, b) in enumerate(w, start=1)]
        self.pose.set_data([view.pose[0]], [view.pose[1]])
        pts = [self._joined(view.outline), self._joined(view.slice_lines), p, w,
               view.pose[None]]
        if view.limits is not None:
            (h0, h1), (v0, v1) = view.limits
            pts.append(np.array([[h0, v0], [h1, v1]]))
            for n, h in enumerate((h0, h1)):
                self.vlines[n].set_xdata([h, h])
                self.vticks[n].set_data([h, h], [1.0, 1.03])
                self.vtexts[n].set_position((h, 1.04))
                self.vtexts[n].set_text(f"{h:.1f}")
            for n, v in enumerate((v0, v1)):
                self.hlines[n].set_ydata([v, v])
                self.hticks[n].set_data([1.0, 1.03], [v, v])
                self.htexts[n].set_position((1.04, v))
                self.htexts[n].set_text(f"{v:.1f}")
        for a in (*self.vlines, *self.hlines, *self.vticks, *self.hticks, *self.vtexts,
                  *self.htexts):
            a.set_visible(view.limits is not None)
        allp = np.concatenate([q for q in pts if len(q)])
        allp = allp[np.isfinite(allp).all(axis=1)]
        # equal mm per pixel on both axes: widen the shorter data range to the box's ratio
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * 1.06 + 0.5
        box = ax.get_position()
        ratio = (box.height * self.fig.get_figheight()) / (box.width * self.fig.get_figwidth())
        half = np.maximum(half, [half[1] / ratio, half[0] * ratio])
        ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
        ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
        ax.set_xlabel(_LABELS[i], fontsize=7, labelpad=1)
        ax.set_ylabel(_LABELS[j], fontsize=7, labelpad=1)
        rx, ry, rz = orientation
        self.title.set_text(f"{view.plane.upper()}: slice {'xyz'[k]} = {view.slice_at:.1f} mm "
                            f"at (rx, ry, rz) = ({rx:.1f}, {ry:.1f}, {rz:.1f})°")
        return self.fig


def projection_figure(view: PlaneView, orientation: tuple[float, float, float],
                      size_px: tuple[int, int] = (330, 300), dpi: int = 100) -> Any:
    """A new matplotlib Figure (Agg canvas) of one view; see the module docstring."""
    return ProjectionCanvas(size_px, dpi).update(view, orientation)


def figure_image(fig: Any) -> np.ndarray:
    """Render a Figure → (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def save_figure(fig: Any, path: str | Path) -> Path:
    """Save as PNG or SVG (by suffix)."""
    path = Path(path)
    if path.suffix.lower() not in (".png", ".svg"):
        raise ValueError(f"{path}: projections save as .png or .svg")
    fig.savefig(path, format=path.suffix[1:].lower(), facecolor="white")
    return path
