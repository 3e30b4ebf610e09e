"""Comparing two geometries: axis limits, workspace volume and worst condition number side by
side, and the workspace difference (reachable by A only, by B only, by both).

Units: mm, mm³, degrees. Workspaces are translational, at one orientation (default home).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hexview._workspace.lines import column_sets, leg_sets
from hexview.constraints import raw_margins
from hexview.geometry import Geometry
from hexview.kinematics import condition_number
from hexview.limits import AXES, AxisLimit, axis_limits

__all__ = [
    "ALIGNS",
    "Difference",
    "Summary",
    "compare",
    "compare_to_json",
    "condition_range",
    "difference",
    "summarize",
    "table_rows",
]

#: ``"base"``: both hexapods on the same base frame (a point is the same place in the room);
#: ``"home"``: their home poses on top of each other (pose translations compared).
ALIGNS = ("base", "home")


@dataclass(frozen=True)
class Summary:
    """What one geometry can do.

    Attributes
    ----------
    name : str
    limits : dict of AxisLimit
        Single-axis limits from home (:func:`hexview.limits.axis_limits`), mm / deg.
    volume_mm3, volume_error_mm3 : float
        Translational workspace volume at ``orientation`` (exact method) and its rigorous
        error bound, mm³.
    condition_min, condition_max : float
        Range of the Jacobian condition number (:func:`hexview.kinematics.condition_number`)
        over ``n_points`` uniform points of that workspace; ``condition_max`` is the worst.
    """

    name: str
    limits: dict[str, AxisLimit]
    volume_mm3: float
    volume_error_mm3: float
    condition_min: float
    condition_max: float
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    n_points: int = 0

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "limits": {a: {"min": lim.min, "max": lim.max, "unit": lim.unit}
                       for a, lim in self.limits.items()},
            "volume_mm3": self.volume_mm3,
            "volume_error_mm3": self.volume_error_mm3,
            "condition_min": self.condition_min,
            "condition_max": self.condition_max,
            "orientation_deg": list(self.orientation),
            "condition_points": self.n_points,
        }


def condition_range(geom: Geometry, points: np.ndarray,
                    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
                    ) -> tuple[float, float]:
    """(min, max) condition number over translations ``points`` (N, 3) mm at ``orientation``
    (NaN, NaN for no points)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return (math.nan, math.nan)
    poses = np.concatenate([pts, np.broadcast_to(np.asarray(orientation, float),
                                                 (len(pts), 3))], axis=1)
    cond = condition_number(geom, poses)
    return (float(cond.min()), float(cond.max()))


def summarize(geom: Geometry, orientation: tuple[float, float, float] = (0.0, 0.0, 0.0),
              step: float = 0.5, n_points: int = 20_000, seed: int = 0) -> Summary:
    """Limits, volume (exact method, column spacing ``step`` mm) and condition-number range
    (over ``n_points`` stratified uniform workspace points) of one geometry."""
    from hexview.workspace import sample_columns_stratified, translational_workspace

    orientation = tuple(float(a) for a in orientation)
    ws = translational_workspace(geom, orientation, step=step, max_points=1,
                                 exact_extents=False)
    pts, _ = sample_columns_stratified(geom, orientation, n_points, seed=seed)
    cmin, cmax = condition_range(geom, pts, orientation)
    return Summary(geom.name, axis_limits(geom), float(ws.volume_mm3),
                   float(ws.volume_error_mm3 or 0.0), cmin, cmax, orientation, len(pts))


# -- difference ----------------------------------------------------------------------------
@dataclass
class Difference:
    """Workspace of A and B split into A only, B only and both, mm³.

    Volumes integrate exact column sets over a shared ``step`` × ``step`` grid of (x, y) cells
    (midpoint rule). Every column's A and B intervals are cut at all their ends; each piece is
    classified by testing its midpoint against both sets, so ``a_only + both`` and
    ``b_only + both`` are A's and B's volumes measured independently of how the pieces were
    assigned. Coordinates (``points``) are in the aligned frame: translations from B's home
    for ``align="home"``; base-frame positions of the pivot for ``align="base"``.

    ``points`` (N, 3) mm and ``labels`` (N,) int (0 A only, 1 B only, 2 both) are a display
    cloud, uniform in the union (points of A are drawn from A's workspace, of B only from B's),
    when asked for.
    """

    a_only_mm3: float
    b_only_mm3: float
    both_mm3: float
    step: float
    align: str
    orientation: tuple[float, float, float]
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))

    @property
    def a_mm3(self) -> float:
        return self.a_only_mm3 + self.both_mm3

    @property
    def b_mm3(self) -> float:
        return self.b_only_mm3 + self.both_mm3

    def to_json(self) -> dict:
        return {"a_only_mm3": self.a_only_mm3, "b_only_mm3": self.b_only_mm3,
                "both_mm3": self.both_mm3, "align": self.align, "step_mm": self.step,
                "orientation_deg": list(self.orientation)}


def _z_shift(a: Geometry, b: Geometry, align: str) -> tuple[float, float]:
    if align not in ALIGNS:
        raise ValueError(f"align must be one of {ALIGNS}, got {align!r}")
    return (a.home_z, b.home_z) if align == "base" else (0.0, 0.0)


def _pieces(lo_a, hi_a, n_a, lo_b, hi_b, n_b):
    """Per column, the lengths in A only, B only and both of the union of interval sets."""
    m = len(n_a)

    def valid(lo, n):
        return np.arange(lo.shape[1])[None, :] < n[:, None]

    va, vb = valid(lo_a, n_a), valid(lo_b, n_b)
    ends = np.concatenate([np.where(va, lo_a, np.nan), np.where(va, hi_a, np.nan),
                           np.where(vb, lo_b, np.nan), np.where(vb, hi_b, np.nan)], axis=1)
    ends = np.sort(ends, axis=1)  # NaNs last
    seg = np.diff(ends, axis=1)
    mid = 0.5 * (ends[:, 1:] + ends[:, :-1])
    ok = np.isfinite(seg) & (seg > 0)
    mid = np.where(ok, mid, 0.0)

    def inside(lo, hi, v):
        return ((lo[:, None, :] < mid[:, :, None]) & (mid[:, :, None] < hi[:, None, :])
                & v[:, None, :]).any(axis=2)

    in_a, in_b = inside(lo_a, hi_a, va), inside(lo_b, hi_b, vb)
    seg = np.where(ok, seg, 0.0)
    out = np.zeros((m, 3))
    out[:, 0] = (seg * (in_a & ~in_b)).sum(axis=1)
    out[:, 1] = (seg * (~in_a & in_b)).sum(axis=1)
    out[:, 2] = (seg * (in_a & in_b)).sum(axis=1)
    return out


def _inside(geom: Geometry, pts: np.ndarray, orientation) -> np.ndarray:
    poses = np.concatenate([pts, np.broadcast_to(np.asarray(orientation, float),
                                                 (len(pts), 3))], axis=1)
    return raw_margins(geom, poses).min(axis=(-1, -2)) >= 0.0


def difference(a: Geometry, b: Geometry,
               orientation: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
               step: float = 0.5, align: str = "base", n_points: int = 0,
               seed: int = 0) -> Difference:
    """Split the translational workspaces of ``a`` and ``b`` at ``orientation`` (deg) into
    A only / B only / both (see :class:`Difference`), with an ``n_points`` display cloud."""
    from hexview.workspace import bounding_box, sample_columns_stratified

    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    orientation = tuple(float(v) for v in orientation)
    za, zb = _z_shift(a, b, align)
    boxes = [box + np.array([[0.0], [0.0], [z]]) for box, z in
             ((bounding_box(a, orientation), za), (bounding_box(b, orientation), zb))
             if box is not None]
    vols = np.zeros(3)
    if boxes:
        lo = np.min([bx[:2, 0] for bx in boxes], axis=0)
        hi = np.max([bx[:2, 1] for bx in boxes], axis=0)
        x = (np.arange(math.floor(lo[0] / step), math.ceil(hi[0] / step) + 1) + 0.5) * step
        y = (np.arange(math.floor(lo[1] / step), math.ceil(hi[1] / step) + 1) + 0.5) * step
        gx, gy = np.meshgrid(x, y, indexing="ij")
        cols = np.stack([gx.ravel(), gy.ravel()], axis=1)
        ca = column_sets(leg_sets(a, orientation), cols)
        cb = column_sets(leg_sets(b, orientation), cols)
        vols = _pieces(ca.lo + za, ca.hi + za, ca.count, cb.lo + zb, cb.hi + zb,
                       cb.count).sum(axis=0) * step * step
    out = Difference(float(vols[0]), float(vols[1]), float(vols[2]), step, align, orientation)
    total = vols.sum()
    if n_points > 0 and total > 0:
        # the same density in both samples (points ∝ volume); B's points inside A are then
        # dropped, leaving about n_points spread uniformly over the union
        n_a = int(round(n_points * (vols[0] + vols[2]) / total))
        n_b = int(round(n_points * (vols[1] + vols[2]) / total))
        pa, _ = sample_columns_stratified(a, orientation, n_a, seed=seed)
        pb, _ = sample_columns_stratified(b, orientation, n_b, seed=seed + 1)
        pa = pa + [0.0, 0.0, za - zb]  # into B's pose frame, to test against B
        pb_in_a = _inside(a, pb + [0.0, 0.0, zb - za], orientation)
        a_in_b = _inside(b, pa, orientation)
        pb = pb[~pb_in_a]  # B's points inside A are already covered by A's points
        out.points = np.concatenate([pa, pb]) + [0.0, 0.0, zb]
        out.labels = np.concatenate([np.where(a_in_b, 2, 0),
                                     np.ones(len(pb), dtype=int)]).astype(np.int8)
    return out


# -- both ----------------------------------------------------------------------------------
def compare(a: Geometry, b: Geometry,
            orientation: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
            step: float = 0.5, align: str = "base", n_points: int = 20_000
            ) -> tuple[Summary, Summary, Difference]:
    """:func:`summarize` both geometries and their :func:`difference` (no display cloud)."""
    return (summarize(a, orientation, step, n_points), summarize(b, orientation, step, n_points),
            difference(a, b, orientation, step=step, align=align))


def compare_to_json(sa: Summary, sb: Summary, diff: Difference | None = None) -> dict:
    """``{"a": {"name", "limits": {"x": {"min", "max", …}, …}, "volume_mm3",
    "condition_max", …}, "b": {…}, "difference": {…}}``."""
    out = {"a": sa.to_json(), "b": sb.to_json()}
    if diff is not None:
        out["difference"] = diff.to_json()
    return out


def table_rows(sa: Summary, sb: Summary) -> list[tuple[str, str, str, str]]:
    """(quantity, A, B, B − A) rows for a side-by-side table (text)."""
    rows = []
    for axis in AXES:
        la, lb = sa.limits[axis], sb.limits[axis]
        unit = la.unit
        for end in ("min", "max"):
            va, vb = getattr(la, end), getattr(lb, end)
            rows.append((f"{axis} {end} ({unit})", f"{va:.3f}", f"{vb:.3f}", f"{vb - va:+.3f}"))
    rows.append(("volume (cm³)", f"{sa.volume_mm3 / 1e3:.1f}", f"{sb.volume_mm3 / 1e3:.1f}",
                 f"{(sb.volume_mm3 - sa.volume_mm3) / 1e3:+.1f}"))
    rows.append(("worst condition number", f"{sa.condition_max:.3f}",
                 f"{sb.condition_max:.3f}", f"{sb.condition_max - sa.condition_max:+.3f}"))
    return rows
