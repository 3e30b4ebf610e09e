"""Planning: chained jerk-limited ruckig segments through waypoints, sampled at the rate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hexview.trajectory.types import AXES, DEFAULT_RATE_HZ, MotionLimits, Trajectory, WaypointError
from hexview.trajectory.validation import _check_times, _finite_difference


def _waypoint_array(waypoints: Any) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim == 1 and w.shape == (6,):
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != 6 or w.shape[0] < 1:
        raise WaypointError(f"waypoints must have shape (M, 6) with M ≥ 1, got {w.shape}")
    if not np.isfinite(w).all():
        r, c = np.argwhere(~np.isfinite(w))[0]
        raise WaypointError(f"waypoint {r + 1}, {AXES[c]}: not finite ({w[r, c]!r})")
    return w


def plan(
    waypoints: Any,
    limits: MotionLimits | None = None,
    *,
    rate_hz: float = DEFAULT_RATE_HZ,
    pass_through: bool | Any = False,
    pass_fraction: float = 0.5,
    dwell_s: float = 0.0,
    segment_scales: Any = None,
    source: str = "<plan>",
) -> Trajectory:
    """Plan a jerk-limited trajectory through waypoints and sample it at the controller rate.

    Parameters
    ----------
    waypoints : (M, 6) array, mm / deg
        The trajectory starts at rest at the first and ends at rest at the last.
    limits : MotionLimits, optional
        Per-axis velocity, acceleration and jerk (default: the paper's maximum design profile
        for x, y, z and :data:`DEFAULT_VELOCITY` etc. for the rotations).
    rate_hz : float
        Sample rate (default 2000 Hz, the paper's 0.5 ms cycle). Segment durations are rounded
        up to whole cycles so each waypoint is one sample, hit exactly.
    pass_through : bool or (M,) bool array
        Waypoints to pass without stopping (the first and last always stop). Between two stop
        waypoints a segment is a straight line in pose space; next to a pass-through waypoint
        the path bends to keep the velocity continuous.
    pass_fraction : float in (0, 1]
        At a pass-through waypoint every axis could still stop within this fraction of the
        shorter adjacent segment, which bounds the speed there and avoids overshoot.
    dwell_s : float, s
        Hold still this long after arriving at every stop waypoint (rounded to whole cycles),
        e.g. to measure settling as in the paper's Table 3. Default 0: leave at once.
    segment_scales : (M - 1,) array in (0, 1], optional
        Time scale per segment: segment k is planned with velocity ``s_k·v``, acceleration
        ``s_k²·a`` and jerk ``s_k³·j`` (a segment from rest to rest then takes ``1/s_k`` times
        as long along the same path); a pass-through waypoint's speed is scaled by the
        smaller scale of its two segments. See :func:`hexview.trajectory.plan_within_leg_limits`.
    source : str

    Returns
    -------
    Trajectory
        Not validated: use :func:`validate` or :func:`certify`.
    """
    chain = plan_chain(waypoints, limits, rate_hz=rate_hz, pass_through=pass_through,
                       pass_fraction=pass_fraction, dwell_s=dwell_s,
                       segment_scales=segment_scales)
    w, limits = chain.waypoints, chain.limits
    t = np.arange(chain.samples) / rate_hz
    pos, vel, acc, jerk = chain.evaluate(0, chain.samples)
    idx = chain.waypoint_indices
    return Trajectory(t=t, poses=pos, velocities=vel, accelerations=acc, jerks=jerk,
                      waypoint_indices=idx, rate_hz=rate_hz, waypoints=w, limits=limits,
                      derivatives="analytic", source=source)


@dataclass(frozen=True, eq=False)
class PlannedChain:
    """A planned trajectory before sampling: evaluate any sample range on demand.

    What :func:`plan` samples all at once; :func:`hexview.trajectory.plan_to_file` samples it
    chunk by chunk, so an hour at 2 kHz never sits in memory.

    Attributes
    ----------
    waypoints : (M, 6) array, mm / deg
    waypoint_indices : (M,) int array
    samples : int
        Number of samples (``t = n / rate_hz``, n = 0 … samples − 1).
    rate_hz : float
    limits : MotionLimits
    """

    tables: list
    waypoints: np.ndarray
    waypoint_indices: np.ndarray
    samples: int
    rate_hz: float
    limits: MotionLimits

    @property
    def duration(self) -> float:
        return (self.samples - 1) / self.rate_hz

    def evaluate(self, lo: int, hi: int) -> tuple[np.ndarray, ...]:
        """Poses, velocities, accelerations, jerks ``(hi - lo, 6)`` of samples lo … hi − 1
        (the waypoint samples exactly on their waypoints)."""
        from hexview._trajectory.sample import evaluate_sorted

        t = np.arange(lo, hi) / self.rate_hz
        pos, vel, acc, jerk = evaluate_sorted(self.tables, t)
        idx = self.waypoint_indices
        inside = (idx >= lo) & (idx < hi)
        if inside.any():
            w = self.waypoints[inside]
            err = np.abs(pos[idx[inside] - lo] - w).max()
            if err > 1e-9 * max(1.0, float(np.abs(self.waypoints).max())):
                raise RuntimeError(f"internal error: sampled trajectory misses a waypoint by "
                                   f"{err:g}")
            pos[idx[inside] - lo] = w  # exact (the profile's end state differs by rounding)
        return pos, vel, acc, jerk


def plan_chain(
    waypoints: Any,
    limits: MotionLimits | None = None,
    *,
    rate_hz: float = DEFAULT_RATE_HZ,
    pass_through: bool | Any = False,
    pass_fraction: float = 0.5,
    dwell_s: float = 0.0,
    segment_scales: Any = None,
) -> PlannedChain:
    """Plan as :func:`plan` (same parameters) without sampling: a :class:`PlannedChain`."""
    from hexview._trajectory.profile import chain_segments, pass_through_velocities

    w = _waypoint_array(waypoints)
    limits = limits or MotionLimits()
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if not 0 < pass_fraction <= 1:
        raise ValueError(f"pass_fraction must be in (0, 1], got {pass_fraction!r}")
    if not (math.isfinite(dwell_s) and dwell_s >= 0):
        raise ValueError(f"dwell_s must be a number ≥ 0, got {dwell_s!r}")
    m = w.shape[0]
    through = np.broadcast_to(np.asarray(pass_through, dtype=bool), (m,)).copy()
    through[[0, -1]] = False
    vmax, amax, jmax = (np.array(x) for x in (limits.velocity, limits.acceleration,
                                              limits.jerk))
    wv = pass_through_velocities(w, through, vmax, amax, jmax, pass_fraction)
    if segment_scales is not None:
        sc = np.asarray(segment_scales, dtype=float).reshape(-1)
        if sc.shape != (max(m - 1, 0),) or not np.all((sc > 0) & (sc <= 1)):
            raise ValueError(f"segment_scales must be {m - 1} numbers in (0, 1], got {sc!r}")
        if m > 1:
            at_wp = np.minimum(np.r_[sc[:1], sc], np.r_[sc, sc[-1:]])
            wv = wv * at_wp[:, None]
            vmax, amax, jmax = (vmax * sc[:, None], amax * sc[:, None] ** 2,
                                jmax * sc[:, None] ** 3)
    chain = chain_segments(w, wv, vmax, amax, jmax, rate_hz,
                           dwell_samples=int(round(dwell_s * rate_hz)))
    return PlannedChain(tables=chain.tables, waypoints=w,
                        waypoint_indices=np.asarray(chain.waypoint_samples, dtype=np.int64),
                        samples=int(chain.end_sample) + 1, rate_hz=float(rate_hz),
                        limits=limits)


def trajectory_from_samples(t: np.ndarray, poses: np.ndarray, *, rate_hz: float | None = None,
                            cmd_legs: np.ndarray | None = None,
                            source: str = "<samples>") -> Trajectory:
    """A :class:`Trajectory` from raw samples; pose derivatives by central differences."""
    t = np.asarray(t, dtype=float)
    poses = np.asarray(poses, dtype=float)
    _check_times(t)
    if poses.shape != (t.shape[0], 6):
        raise ValueError(f"poses: expected shape ({t.shape[0]}, 6), got {poses.shape}")
    vel, acc = _finite_difference(t, poses)
    if rate_hz is None:
        rate_hz = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else DEFAULT_RATE_HZ
    return Trajectory(t=t, poses=poses, velocities=vel, accelerations=acc, rate_hz=rate_hz,
                      cmd_legs=cmd_legs, derivatives="finite-difference", source=source)


