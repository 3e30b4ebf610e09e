"""Trajectories: jerk-limited planning through waypoints, sampling at the controller rate, and
validation of every sample.

Pipeline (one direction, DESIGN.md §5)::

    waypoints (M, 6) ──plan()──▶ Trajectory ──validate()──▶ ValidationReport
                                    │                              │
                                    └──────── certify() ───────────┴──▶ ValidatedTrajectory
                                                                        (the only thing a
                                                                         controller streams)

Units: mm, degrees, seconds (DESIGN.md §1); poses ``(x, y, z, rx, ry, rz)``.

Planning
    One ruckig segment per pair of consecutive waypoints (the community edition has no
    intermediate waypoints), phase-synchronised so that a segment that starts and ends at rest
    is a straight line in pose space, with its duration rounded up to a whole number of
    controller cycles so every waypoint lands exactly on a sample. Each segment starts at its
    waypoint with the velocity and acceleration of the previous segment's end state. By
    default the platform stops at every waypoint; pass-through waypoints keep a velocity along
    the local tangent (see :func:`hexview._trajectory.profile.pass_through_velocities`), and
    the path then bends near them instead of having corners.

Validation
    For every sample: inverse kinematics, stroke and inclination margins, and leg velocity and
    acceleration against explicit limits. Leg velocity and acceleration are computed
    *analytically* from the sampled pose, pose velocity and pose acceleration
    (``L̇ = u·l̇``, ``L̈ = u·l̈ + (|l̇|² − L̇²)/L``), not by differencing; for a trajectory read
    from a CSV the pose velocity and acceleration are second-order central differences of the
    poses (``numpy.gradient``) on the sample times.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexview.constraints import CONSTRAINTS
from hexview.geometry import Geometry

__all__ = [
    "DEFAULT_ACCELERATION",
    "DEFAULT_JERK",
    "DEFAULT_LEG_ACCELERATION",
    "DEFAULT_LEG_VELOCITY",
    "DEFAULT_RATE_HZ",
    "DEFAULT_VELOCITY",
    "InfeasibleTrajectoryError",
    "MotionLimits",
    "Trajectory",
    "VALIDATION_CONSTRAINTS",
    "ValidatedTrajectory",
    "ValidationLimits",
    "ValidationReport",
    "Violation",
    "ViolationInterval",
    "WaypointError",
    "certify",
    "geometry_fingerprint",
    "load_trajectory_csv",
    "load_waypoints_csv",
    "plan",
    "save_trajectory_csv",
    "save_waypoints_csv",
    "trajectory_from_samples",
    "validate",
    "validate_samples",
]

AXES = ("x", "y", "z", "rx", "ry", "rz")
#: The paper's maximum design motion profile for x, y, z (mm/s, mm/s², mm/s³) and rotational
#: defaults (deg/s, deg/s², deg/s³) chosen so that a platform joint at the 8HEX280's joint
#: radius (~107 mm; 1° ≈ 1.87 mm of arc) moves about as fast as under the linear limits.
DEFAULT_VELOCITY = (5.25, 5.25, 5.25, 3.0, 3.0, 3.0)
DEFAULT_ACCELERATION = (250.0, 250.0, 250.0, 150.0, 150.0, 150.0)
DEFAULT_JERK = (1250.0, 1250.0, 1250.0, 750.0, 750.0, 750.0)
#: The paper's controller cycle, 0.5 ms.
DEFAULT_RATE_HZ = 2000.0
#: Leg (actuator) limits checked by validation, mm/s and mm/s² (see docs/trajectories.md).
DEFAULT_LEG_VELOCITY = 10.0
DEFAULT_LEG_ACCELERATION = 500.0

#: Constraints checked by :func:`validate`, in the order of the per-sample codes.
VALIDATION_CONSTRAINTS = (*CONSTRAINTS, "leg_velocity", "leg_acceleration", "cmd_legs")
VALIDATION_UNITS = ("mm", "mm", "deg", "deg", "mm/s", "mm/s^2", "mm")
_NC = len(VALIDATION_CONSTRAINTS)


class WaypointError(ValueError):
    """A waypoint file or array is invalid; the message names the file, line and field."""


class InfeasibleTrajectoryError(ValueError):
    """Raised by :meth:`ValidatedTrajectory.require_feasible` for a trajectory that fails."""


def _six(value: Any, what: str, positive: bool = True) -> tuple[float, ...]:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (6,)) if np.ndim(value) == 0 else (
        np.asarray(value, dtype=float))
    if arr.shape != (6,):
        raise ValueError(f"{what}: need 6 values (x, y, z, rx, ry, rz), got shape {arr.shape}")
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else False)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"{what}: {AXES[k]} must be a positive finite number, got {arr[k]!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class MotionLimits:
    """Per-axis pose limits for planning.

    Parameters
    ----------
    velocity : 6 floats, mm/s (x, y, z) and deg/s (rx, ry, rz)
    acceleration : 6 floats, mm/s² and deg/s²
    jerk : 6 floats, mm/s³ and deg/s³

    A scalar is repeated on all six axes.
    """

    velocity: tuple[float, ...] = DEFAULT_VELOCITY
    acceleration: tuple[float, ...] = DEFAULT_ACCELERATION
    jerk: tuple[float, ...] = DEFAULT_JERK

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "jerk"):
            object.__setattr__(self, name, _six(getattr(self, name), f"max {name}"))

    def to_json(self) -> dict[str, list[float]]:
        return {"max_velocity": list(self.velocity), "max_acceleration": list(self.acceleration),
                "max_jerk": list(self.jerk)}


@dataclass(frozen=True)
class ValidationLimits:
    """What :func:`validate` checks besides the geometry's stroke and inclination limits.

    Parameters
    ----------
    leg_velocity : float or 6 floats, mm/s
        Largest allowed |dL/dt| per leg.
    leg_acceleration : float or 6 floats, mm/s²
        Largest allowed |d²L/dt²| per leg.
    stroke_margin : float, mm
        Extra distance to keep from both stroke ends (0: the geometry's stroke exactly).
    inclination_margin : float, deg
        Extra angle to keep from the inclination limit.
    cmd_legs_tolerance : float, mm
        For a trajectory that carries commanded leg lengths (``cmd_L1..6`` of a CSV): largest
        allowed difference from the inverse kinematics of its poses with this geometry.
    """

    leg_velocity: float | tuple[float, ...] = DEFAULT_LEG_VELOCITY
    leg_acceleration: float | tuple[float, ...] = DEFAULT_LEG_ACCELERATION
    stroke_margin: float = 0.0
    inclination_margin: float = 0.0
    cmd_legs_tolerance: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("leg_velocity", "leg_acceleration"):
            object.__setattr__(self, name, _six(getattr(self, name), name))
        for name in ("stroke_margin", "inclination_margin", "cmd_legs_tolerance"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0 or (name == "cmd_legs_tolerance" and v == 0):
                raise ValueError(f"{name} must be a finite number ≥ 0, got {v!r}")
            object.__setattr__(self, name, v)

    def to_json(self) -> dict[str, Any]:
        return {"leg_velocity": list(self.leg_velocity),
                "leg_acceleration": list(self.leg_acceleration),
                "stroke_margin": self.stroke_margin,
                "inclination_margin": self.inclination_margin,
                "cmd_legs_tolerance": self.cmd_legs_tolerance}


def _readonly(a: np.ndarray | None, dtype: Any = float) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.array(a, dtype=dtype)  # always a private copy
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled trajectory (arrays are read-only copies).

    Attributes
    ----------
    t : (N,) array, s
        Sample times, strictly increasing (``n / rate_hz`` for planned trajectories).
    poses : (N, 6) array, mm / deg
    velocities : (N, 6) array, mm/s / deg/s
    accelerations : (N, 6) array, mm/s² / deg/s²
    jerks : (N, 6) array or None, mm/s³ / deg/s³
        Piecewise constant for planned trajectories; ``None`` when read from a file.
    waypoint_indices : (M,) int array
        Sample index of every waypoint (``poses[waypoint_indices] == waypoints`` exactly).
    rate_hz : float
    waypoints : (M, 6) array or None
    cmd_legs : (N, 6) array or None, mm
        Commanded leg lengths carried along from a file (checked by :func:`validate`).
    derivatives : str
        ``"analytic"`` (planned) or ``"finite-difference"`` (from samples).
    limits : MotionLimits or None
        The planning limits, when planned.
    source : str
    """

    t: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    jerks: np.ndarray | None = None
    waypoint_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rate_hz: float = DEFAULT_RATE_HZ
    waypoints: np.ndarray | None = None
    cmd_legs: np.ndarray | None = None
    derivatives: str = "analytic"
    limits: MotionLimits | None = None
    source: str = "<memory>"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "t", _readonly(self.t))
        n = self.t.shape[0]
        for name in ("poses", "velocities", "accelerations", "jerks", "cmd_legs"):
            arr = _readonly(getattr(self, name))
            if arr is not None and arr.shape != (n, 6):
                raise ValueError(f"Trajectory.{name}: expected shape ({n}, 6), got {arr.shape}")
            set_(self, name, arr)
        set_(self, "waypoint_indices", _readonly(self.waypoint_indices, np.int64))
        set_(self, "waypoints", _readonly(self.waypoints))
        set_(self, "rate_hz", float(self.rate_hz))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Last sample time minus the first, s."""
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    @property
    def waypoint_times(self) -> np.ndarray:
        return self.t[self.waypoint_indices]

    def __repr__(self) -> str:
        return (f"Trajectory({len(self)} samples, {self.duration:.4g} s at {self.rate_hz:g} Hz, "
                f"{len(self.waypoint_indices)} waypoints, source={self.source!r})")


@dataclass(frozen=True)
class Violation:
    """One violated (or closest) constraint at one sample.

    ``margin`` is in the constraint's own unit (negative = violated): mm for stroke and
    ``cmd_legs``, deg for inclination, mm/s and mm/s² for leg velocity and acceleration.
    """

    t: float
    index: int
    leg: int
    constraint: str
    margin: float

    @property
    def unit(self) -> str:
        return VALIDATION_UNITS[VALIDATION_CONSTRAINTS.index(self.constraint)]

    def to_json(self) -> dict[str, Any]:
        return {"t": self.t, "index": self.index, "leg": self.leg,
                "constraint": self.constraint, "margin": self.margin, "unit": self.unit}

    def describe(self) -> str:
        return (f"t = {self.t:.4f} s (sample {self.index}): leg {self.leg} {self.constraint} "
                f"margin {self.margin:.4g} {self.unit}")


@dataclass(frozen=True)
class ViolationInterval:
    """A maximal run of consecutive infeasible samples ``index_start..index_end`` (inclusive).

    ``legs`` and ``constraints`` list everything violated anywhere in the run; ``worst`` is the
    sample, leg and constraint with the smallest normalised margin in it.
    """

    t_start: float
    t_end: float
    index_start: int
    index_end: int
    legs: tuple[int, ...]
    constraints: tuple[str, ...]
    worst: Violation

    def to_json(self) -> dict[str, Any]:
        return {"t_start": self.t_start, "t_end": self.t_end, "index_start": self.index_start,
                "index_end": self.index_end, "legs": list(self.legs),
                "constraints": list(self.constraints), "worst": self.worst.to_json()}


@dataclass(frozen=True, eq=False)
class ValidationReport:
    """Result of :func:`validate` / :func:`validate_samples`.

    Attributes
    ----------
    feasible : bool
        True when no sample violates anything.
    samples : int
    duration_s : float
    first_violation : Violation or None
        The first infeasible sample and, of what it violates, the worst (smallest normalised)
        margin.
    intervals : tuple of ViolationInterval
        Every run of infeasible samples, in time order.
    closest : dict[str, Violation]
        Per constraint, the sample and leg with the smallest margin over the whole trajectory.
    limits : ValidationLimits
    leg_lengths, leg_velocities, leg_accelerations : (N, 6) arrays, mm, mm/s, mm/s²
        Properties; computed on first access unless the validation kept them.
    peak_leg_velocity, peak_leg_acceleration : float, mm/s, mm/s²
        Largest |dL/dt| and |d²L/dt²| over all samples and legs.
    worst_margin : (N,) array
        Smallest normalised margin per sample (stroke margins / stroke, inclination margins /
        limit, leg velocity and acceleration margins / their limits); < 0 where infeasible.
    worst_code : (N,) int array
        ``constraint_index * 6 + (leg - 1)`` of that margin (constraint index into
        :data:`VALIDATION_CONSTRAINTS`).
    violation_mask : (N,) int64 array
        Bit ``constraint_index * 6 + (leg - 1)`` set where that margin is negative.
    derivatives : str
        How the pose derivatives that gave the leg velocities were obtained.
    """

    feasible: bool
    samples: int
    duration_s: float
    first_violation: Violation | None
    intervals: tuple[ViolationInterval, ...]
    closest: dict[str, Violation]
    limits: ValidationLimits
    _leg_arrays: tuple | None
    worst_margin: np.ndarray
    worst_code: np.ndarray
    violation_mask: np.ndarray
    t: np.ndarray
    derivatives: str = "analytic"
    peak_leg_velocity: float = 0.0
    peak_leg_acceleration: float = 0.0
    _legs_source: Any = field(default=None, repr=False)

    def _legs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._leg_arrays is None:
            object.__setattr__(self, "_leg_arrays", self._legs_source())
        return self._leg_arrays  # type: ignore[return-value]

    @property
    def leg_lengths(self) -> np.ndarray:
        """(N, 6) leg lengths, mm (computed on first access for large validations)."""
        return self._legs()[0]

    @property
    def leg_velocities(self) -> np.ndarray:
        """(N, 6) dL/dt, mm/s."""
        return self._legs()[1]

    @property
    def leg_accelerations(self) -> np.ndarray:
        """(N, 6) d²L/dt², mm/s²."""
        return self._legs()[2]

    @property
    def violating(self) -> np.ndarray:
        """(N,) bool, True at infeasible samples."""
        return self.violation_mask != 0

    def summary(self) -> str:
        head = (f"{self.samples} samples, {self.duration_s:.4f} s: "
                + ("feasible" if self.feasible else f"INFEASIBLE, {len(self.intervals)} "
                   "violating interval(s)"))
        if self.first_violation is not None:
            head += "; first violation " + self.first_violation.describe()
        return head

    def to_json(self, max_intervals: int | None = None) -> dict[str, Any]:
        """JSON-ready dict: ``feasible, duration_s, samples, first_violation, intervals, ...``."""
        iv = self.intervals if max_intervals is None else self.intervals[:max_intervals]
        return {
            "feasible": self.feasible,
            "duration_s": self.duration_s,
            "samples": self.samples,
            "first_violation": None if self.first_violation is None
            else self.first_violation.to_json(),
            "n_intervals": len(self.intervals),
            "intervals": [i.to_json() for i in iv],
            "closest": {k: v.to_json() for k, v in self.closest.items()},
            "peak_leg_velocity": self.peak_leg_velocity,
            "peak_leg_acceleration": self.peak_leg_acceleration,
            "limits": self.limits.to_json(),
            "derivatives": self.derivatives,
        }


# -- validation ------------------------------------------------------------------------------
def _check_times(t: np.ndarray) -> None:
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D, got shape {t.shape}")
    if not np.isfinite(t).all():
        raise ValueError(f"t: sample {int(np.argmax(~np.isfinite(t)))} is not finite")
    dt = np.diff(t)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0))
        raise ValueError(f"t must increase strictly: sample {k + 1} at {t[k + 1]!r} s follows "
                         f"{t[k]!r} s")


def _finite_difference(t: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if len(t) < 2:
        return np.zeros_like(poses), np.zeros_like(poses)
    order = 2 if len(t) >= 3 else 1
    vel = np.gradient(poses, t, axis=0, edge_order=order)
    acc = np.gradient(vel, t, axis=0, edge_order=order)
    return vel, acc


def validate_samples(
    geom: Geometry,
    t: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray | None = None,
    accelerations: np.ndarray | None = None,
    *,
    leg_velocity_limit: float | tuple[float, ...] = DEFAULT_LEG_VELOCITY,
    leg_acceleration_limit: float | tuple[float, ...] = DEFAULT_LEG_ACCELERATION,
    stroke_margin: float = 0.0,
    inclination_margin: float = 0.0,
    cmd_legs: np.ndarray | None = None,
    cmd_legs_tolerance: float = 1e-4,
) -> ValidationReport:
    """Validate raw samples: IK, stroke and inclination margins, leg velocity and acceleration.

    Parameters
    ----------
    geom : Geometry
    t : (N,) array, s, strictly increasing
    poses : (N, 6) array, mm / deg
    velocities, accelerations : (N, 6) arrays, mm/s, deg/s, mm/s², deg/s², optional
        Pose derivatives. When omitted they are central finite differences of ``poses`` on
        ``t`` (``numpy.gradient``, second order), and the report says so.
    leg_velocity_limit, leg_acceleration_limit : float or 6 floats, mm/s, mm/s²
    stroke_margin : float, mm
    inclination_margin : float, deg
    cmd_legs : (N, 6) array, mm, optional
        Commanded leg lengths to compare with the IK of ``poses``.
    cmd_legs_tolerance : float, mm

    Returns
    -------
    ValidationReport

    Raises
    ------
    ValueError
        For wrong shapes, non-finite values or non-increasing times (naming the sample).
    """
    limits = ValidationLimits(leg_velocity_limit, leg_acceleration_limit, stroke_margin,
                              inclination_margin, cmd_legs_tolerance)
    return _validate_arrays(geom, t, poses, velocities, accelerations, cmd_legs, limits)


def _validate_arrays(geom, t, poses, velocities, accelerations, cmd_legs,
                     limits: ValidationLimits, store_legs: bool = False) -> ValidationReport:
    from hexview._trajectory.check import check_kernel

    t = np.ascontiguousarray(t, dtype=float)
    _check_times(t)
    n = t.shape[0]
    arrays = {"poses": poses, "velocities": velocities, "accelerations": accelerations,
              "cmd_legs": cmd_legs}
    for name, arr in arrays.items():
        if arr is None:
            continue
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (n, 6):
            raise ValueError(f"{name}: expected shape ({n}, 6), got {arr.shape}")
        if not np.isfinite(arr).all():
            k = int(np.argmax(~np.isfinite(arr).all(axis=1)))
            raise ValueError(f"{name}: sample {k} (t = {t[k]:g} s) is not finite")
        arrays[name] = np.ascontiguousarray(arr)
    poses = arrays["poses"]
    if poses is None:
        raise ValueError("poses are required")
    store_legs = store_legs or arrays["cmd_legs"] is not None
    derivatives = "analytic"
    if arrays["velocities"] is None or arrays["accelerations"] is None:
        fv, fa = _finite_difference(t, poses)
        derivatives = "finite-difference"
        arrays["velocities"] = fv if arrays["velocities"] is None else arrays["velocities"]
        arrays["accelerations"] = fa if arrays["accelerations"] is None else arrays[
            "accelerations"]
    vel, acc = arrays["velocities"], arrays["accelerations"]

    lmin = geom.length_min + limits.stroke_margin
    lmax = geom.length_max - limits.stroke_margin
    incl = geom.max_inclination - limits.inclination_margin
    vlim = np.array(limits.leg_velocity)
    alim = np.array(limits.leg_acceleration)
    moving = geom.platform_axes is not None
    plat_axes = geom.platform_axes if moving else np.zeros((6, 3))
    shape = (n, 6) if store_legs else (1, 6)
    legs = np.empty(shape)
    ldot = np.empty(shape)
    lddot = np.empty(shape)
    worst = np.empty(n)
    code = np.empty(n, dtype=np.int64)
    raw = np.empty(n)
    mask = np.empty(n, dtype=np.int64)
    n_chunks = max(1, min(64, n // 50_000))
    cval = np.full((n_chunks, _NC), np.inf)
    cidx = np.zeros((n_chunks, _NC), dtype=np.int64)
    cleg = np.zeros((n_chunks, _NC), dtype=np.int64)
    # normalisation: stroke margins / stroke, inclination margins / limit; the kernel divides
    # leg velocity and acceleration margins by each leg's own limit
    scales = np.array([geom.stroke, geom.stroke, geom.max_inclination, geom.max_inclination,
                       1.0, 1.0, 1.0])
    check_kernel(poses, vel, acc, geom.base_joints, geom.platform_joints, geom.home_z, lmin,
                 lmax, geom.base_axes, plat_axes, moving, incl, vlim, alim, scales, store_legs,
                 legs, ldot, lddot, worst, code, raw, mask, cval, cidx, cleg)
    best_chunk = np.argmin(cval, axis=0)  # per constraint, the chunk holding the smallest
    cols = np.arange(_NC)
    cval, cidx, cleg = cval[best_chunk, cols], cidx[best_chunk, cols], cleg[best_chunk, cols]
    if arrays["cmd_legs"] is not None:
        err = np.abs(arrays["cmd_legs"] - legs)
        m_cmd = limits.cmd_legs_tolerance - err
        norm = m_cmd / limits.cmd_legs_tolerance
        k = np.argmin(norm, axis=1)
        best = norm[np.arange(n), k]
        upd = best < worst
        worst[upd] = best[upd]
        code[upd] = 6 * 6 + k[upd]
        raw[upd] = m_cmd[np.arange(n), k][upd]
        bits = ((m_cmd < 0) << np.arange(36, 42, dtype=np.int64)).sum(axis=1)
        mask |= bits.astype(np.int64)
        flat = int(np.argmin(m_cmd))
        cval[6], cidx[6], cleg[6] = m_cmd.flat[flat], flat // 6, flat % 6
    rep = _build_report(t, limits, legs, ldot, lddot, worst, code, raw, mask, cval, cidx, cleg,
                        derivatives, has_cmd=arrays["cmd_legs"] is not None)
    if not store_legs:  # computed again on first access (keeps one-hour validations lean)
        def recompute() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            full = _validate_arrays(geom, t, poses, vel, acc, None, limits, store_legs=True)
            return full.leg_lengths, full.leg_velocities, full.leg_accelerations

        object.__setattr__(rep, "_legs_source", recompute)
    return rep


def _violation(t: np.ndarray, idx: int, c: int, leg0: int, margin: float) -> Violation:
    return Violation(t=float(t[idx]), index=int(idx), leg=int(leg0) + 1,
                     constraint=VALIDATION_CONSTRAINTS[c], margin=float(margin))


def _build_report(t, limits, legs, ldot, lddot, worst, code, raw, mask, cval, cidx, cleg,
                  derivatives, has_cmd) -> ValidationReport:
    n = t.shape[0]
    bad = mask != 0
    first = None
    intervals: list[ViolationInterval] = []
    if bad.any():
        i0 = int(np.argmax(bad))
        first = _violation(t, i0, int(code[i0]) // 6, int(code[i0]) % 6, raw[i0])
        edges = np.diff(np.concatenate([[0], bad.view(np.int8), [0]]))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1) - 1
        unions = np.bitwise_or.reduceat(mask, starts)
        run_id = np.cumsum(edges[:-1] == 1) - 1  # run index of each sample (valid where bad)
        bad_idx = np.flatnonzero(bad)
        order = np.lexsort((worst[bad_idx], run_id[bad_idx]))
        sorted_runs = run_id[bad_idx][order]
        first_of_run = np.flatnonzero(np.r_[True, sorted_runs[1:] != sorted_runs[:-1]])
        worst_idx = bad_idx[order[first_of_run]]
        bitpos = np.arange(_NC * 6, dtype=np.int64)
        for r in range(len(starts)):
            u = int(unions[r])
            set_bits = bitpos[((u >> bitpos) & 1) == 1]
            wi = int(worst_idx[r])
            intervals.append(ViolationInterval(
                t_start=float(t[starts[r]]), t_end=float(t[ends[r]]),
                index_start=int(starts[r]), index_end=int(ends[r]),
                legs=tuple(sorted({int(b % 6) + 1 for b in set_bits})),
                constraints=tuple(VALIDATION_CONSTRAINTS[c]
                                  for c in sorted({int(b // 6) for b in set_bits})),
                worst=_violation(t, wi, int(code[wi]) // 6, int(code[wi]) % 6, raw[wi]),
            ))
    closest = {}
    if n:
        for c in range(_NC):
            if c == 6 and not has_cmd:
                continue
            closest[VALIDATION_CONSTRAINTS[c]] = _violation(t, int(cidx[c]), c, int(cleg[c]),
                                                            cval[c])
    for a in (legs, ldot, lddot, worst, code, mask):
        a.setflags(write=False)
    vlim, alim = np.array(limits.leg_velocity), np.array(limits.leg_acceleration)
    peak_v = float(vlim[cleg[4]] - cval[4]) if n else 0.0
    peak_a = float(alim[cleg[5]] - cval[5]) if n else 0.0
    leg_arrays = (legs, ldot, lddot) if legs.shape[0] == n else None
    return ValidationReport(
        feasible=not bad.any(), samples=n, duration_s=float(t[-1] - t[0]) if n else 0.0,
        first_violation=first, intervals=tuple(intervals), closest=closest, limits=limits,
        _leg_arrays=leg_arrays, worst_margin=worst, worst_code=code, violation_mask=mask, t=t,
        derivatives=derivatives, peak_leg_velocity=peak_v, peak_leg_acceleration=peak_a,
    )


def validate(geom: Geometry, traj: Trajectory,
             limits: ValidationLimits | None = None) -> ValidationReport:
    """Validate every sample of a trajectory (see :func:`validate_samples`).

    Uses the trajectory's own pose velocities and accelerations (analytic for a planned
    trajectory, finite differences for one read from a file) and its ``cmd_legs`` if present.
    """
    limits = limits or ValidationLimits()
    rep = _validate_arrays(geom, traj.t, traj.poses, traj.velocities, traj.accelerations,
                           traj.cmd_legs, limits, store_legs=len(traj) <= 2_000_000)
    if rep.derivatives != traj.derivatives:
        object.__setattr__(rep, "derivatives", traj.derivatives)
    return rep


def geometry_fingerprint(geom: Geometry) -> str:
    """SHA-256 (hex, 16 digits) of everything in a geometry that the validation depends on."""
    h = hashlib.sha256()
    for a in (geom.base_joints, geom.platform_joints, geom.home_offset, geom.base_axes,
              geom.platform_axes if geom.platform_axes is not None else np.zeros(0),
              np.array([geom.home_z, geom.stroke, geom.max_inclination])):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(b"|")
    return h.hexdigest()[:16]


_TOKEN = object()


@dataclass(frozen=True, eq=False)
class ValidatedTrajectory:
    """A trajectory together with the geometry it was validated for and the report.

    The only way to make one is :func:`certify` (or :meth:`check` / :meth:`from_csv`), which
    runs :func:`validate`; constructing it directly raises ``TypeError``. Controller adapters
    accept only this type and must call :meth:`require_feasible` (and :meth:`matches` with
    their own geometry) before streaming. The trajectory's arrays are read-only, so what was
    validated is what is streamed.

    Attributes
    ----------
    trajectory : Trajectory
    geometry : Geometry
    geometry_fingerprint : str
    report : ValidationReport
    """

    trajectory: Trajectory
    geometry: Geometry
    geometry_fingerprint: str
    report: ValidationReport
    _token: object = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self._token is not _TOKEN:
            raise TypeError("a ValidatedTrajectory is made by hexview.trajectory.certify(geom, "
                            "traj), which validates it")

    @property
    def feasible(self) -> bool:
        return self.report.feasible

    @property
    def legs(self) -> np.ndarray:
        """(N, 6) commanded leg lengths, mm (IK of the poses with the validated geometry)."""
        return self.report.leg_lengths

    def matches(self, geom: Geometry) -> bool:
        """True when ``geom`` is (numerically) the geometry this was validated for."""
        return geom is self.geometry or geometry_fingerprint(geom) == self.geometry_fingerprint

    def require_feasible(self, geom: Geometry | None = None) -> ValidatedTrajectory:
        """Return self if feasible (and validated for ``geom`` when given), else raise.

        Raises
        ------
        InfeasibleTrajectoryError
        """
        if geom is not None and not self.matches(geom):
            raise InfeasibleTrajectoryError(
                f"trajectory was validated for geometry {self.geometry.name!r} "
                f"({self.geometry_fingerprint}), not {geom.name!r} ({geometry_fingerprint(geom)})")
        if not self.report.feasible:
            raise InfeasibleTrajectoryError(
                f"trajectory {self.trajectory.source!r} is infeasible: "
                f"{self.report.first_violation.describe()}")  # type: ignore[union-attr]
        return self

    @classmethod
    def check(cls, geom: Geometry, traj: Trajectory,
              limits: ValidationLimits | None = None) -> ValidatedTrajectory:
        """Validate ``traj`` for ``geom``; same as :func:`certify`."""
        return certify(geom, traj, limits)

    @classmethod
    def from_csv(cls, geom: Geometry, path: str | Path,
                 limits: ValidationLimits | None = None) -> ValidatedTrajectory:
        """Read a recording CSV (:func:`load_trajectory_csv`) and validate it."""
        return certify(geom, load_trajectory_csv(path), limits)


def certify(geom: Geometry, traj: Trajectory,
            limits: ValidationLimits | None = None) -> ValidatedTrajectory:
    """Validate a trajectory and wrap it with its geometry and report (feasible or not)."""
    report = validate(geom, traj, limits)
    return ValidatedTrajectory(traj, geom, geometry_fingerprint(geom), report, _TOKEN)


# -- planning --------------------------------------------------------------------------------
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
    source : str

    Returns
    -------
    Trajectory
        Not validated: use :func:`validate` or :func:`certify`.
    """
    from hexview._trajectory.profile import (
        chain_segments,
        evaluate_tables,
        pass_through_velocities,
    )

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
    chain = chain_segments(w, wv, vmax, amax, jmax, rate_hz,
                           dwell_samples=int(round(dwell_s * rate_hz)))
    n = int(chain.end_sample) + 1
    t = np.arange(n) / rate_hz
    pos, vel, acc, jerk = evaluate_tables(chain.tables, t)
    idx = chain.waypoint_samples
    err = np.abs(pos[idx] - w).max()
    if err > 1e-9 * max(1.0, float(np.abs(w).max())):
        raise RuntimeError(f"internal error: sampled trajectory misses a waypoint by {err:g}")
    pos[idx] = w  # exact (the profile's end state differs by rounding only)
    return Trajectory(t=t, poses=pos, velocities=vel, accelerations=acc, jerks=jerk,
                      waypoint_indices=idx, rate_hz=rate_hz, waypoints=w, limits=limits,
                      derivatives="analytic", source=source)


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


# -- files -------------------------------------------------------------------------------
_TRUE = {"1", "true", "yes", "y", "pass", "t"}
_FALSE = {"0", "false", "no", "n", "stop", "f", ""}


def load_waypoints_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a waypoint CSV: header with columns ``x,y,z,rx,ry,rz`` (any order), one waypoint a
    row; ``#`` lines and blank lines are skipped. An optional column ``pass_through``
    (1/0, true/false) marks waypoints passed without stopping.

    Returns
    -------
    waypoints : (M, 6) array, mm / deg
    pass_through : (M,) bool array

    Raises
    ------
    WaypointError
        Naming the file, line and column.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise WaypointError(f"{path}: cannot read waypoint file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise WaypointError(f"{path}: not a text file") from None
    header: list[str] | None = None
    rows: list[list[float]] = []
    through: list[bool] = []
    for lineno, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if header is None:
            header = cells
            missing = [a for a in AXES if a not in header]
            if missing:
                raise WaypointError(f"{path}: line {lineno}: header lacks column(s) "
                                    f"{', '.join(missing)} (need x,y,z,rx,ry,rz)")
            col = [header.index(a) for a in AXES]
            pcol = header.index("pass_through") if "pass_through" in header else None
            continue
        if len(cells) != len(header):
            raise WaypointError(f"{path}: line {lineno}: {len(cells)} fields, the header has "
                                f"{len(header)}")
        row = []
        for a, k in zip(AXES, col, strict=True):
            try:
                v = float(cells[k])
            except ValueError:
                raise WaypointError(f"{path}: line {lineno}, column '{a}': not a number: "
                                    f"{cells[k]!r}") from None
            if not math.isfinite(v):
                raise WaypointError(f"{path}: line {lineno}, column '{a}': not finite: "
                                    f"{cells[k]!r}")
            row.append(v)
        rows.append(row)
        if pcol is not None:
            cell = cells[pcol].lower()
            if cell not in _TRUE | _FALSE:
                raise WaypointError(f"{path}: line {lineno}, column 'pass_through': expected "
                                    f"1/0 or true/false, got {cells[pcol]!r}")
            through.append(cell in _TRUE)
        else:
            through.append(False)
    if header is None:
        raise WaypointError(f"{path}: no header row (need x,y,z,rx,ry,rz)")
    if not rows:
        raise WaypointError(f"{path}: no waypoints after the header")
    return np.array(rows), np.array(through, dtype=bool)


def save_waypoints_csv(path: str | Path, waypoints: Any,
                       pass_through: Any = None, comment: str = "") -> Path:
    """Write waypoints (M, 6) as a waypoint CSV (full float precision)."""
    w = _waypoint_array(waypoints)
    path = Path(path)
    cols = list(AXES)
    pt = None
    if pass_through is not None:
        pt = np.broadcast_to(np.asarray(pass_through, dtype=bool), (w.shape[0],))
        cols.append("pass_through")
    out = [f"# {line}" for line in comment.splitlines()] if comment else []
    out.append(",".join(cols))
    for r in range(w.shape[0]):
        cells = [repr(float(v)) for v in w[r]]
        if pt is not None:
            cells.append("1" if pt[r] else "0")
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")
    return path


def load_trajectory_csv(path: str | Path) -> Trajectory:
    """Read a sampled trajectory from a recording CSV (DESIGN.md §3: ``t``, ``cmd_x..cmd_rz``,
    optional ``cmd_L1..6``; an extra ``waypoint`` column marks waypoint samples).

    Pose velocities and accelerations are central finite differences on the sample times;
    ``cmd_L1..6`` are kept and compared with the IK by :func:`validate`.

    Raises
    ------
    hexview.recording.RecordingError
        For a malformed file or repeated sample times (naming the file and row).
    """
    from hexview.recording import RecordingError, read_recording

    rec = read_recording(path)
    if rec.kind == "limits":
        raise RecordingError(f"{path}: a limits recording is not a trajectory")
    t = rec.t
    if len(t) == 0:
        raise RecordingError(f"{path}: no samples")
    same = np.flatnonzero(np.diff(t) <= 0)
    if same.size:
        r = int(same[0]) + 2
        raise RecordingError(f"{path}: data row {r}: time {t[r - 1]:g} s repeats the previous "
                             "sample (a trajectory needs strictly increasing t)")
    poses = rec.cmd_pose
    wp = np.zeros(0, dtype=np.int64)
    if "waypoint" in rec.data:
        wp = np.flatnonzero(np.isfinite(rec.data["waypoint"]))
    rate = rec.rate_hz
    traj = trajectory_from_samples(t, poses, rate_hz=rate, cmd_legs=rec.cmd_legs,
                                   source=str(path))
    object.__setattr__(traj, "waypoint_indices", _readonly(wp, np.int64))
    if wp.size:
        object.__setattr__(traj, "waypoints", _readonly(poses[wp]))
    return traj


def save_trajectory_csv(path: str | Path, vt: ValidatedTrajectory,
                        metadata: dict[str, Any] | None = None) -> Path:
    """Write a validated trajectory as a recording CSV (DESIGN.md §3).

    Columns ``t, cmd_x..cmd_rz, cmd_L1..cmd_L6, waypoint`` (the waypoint number 1..M at
    waypoint samples, empty elsewhere). Metadata: ``kind: trajectory``, ``rate_hz``,
    ``geometry`` (relative path when the geometry came from a file), ``feasible``,
    ``first_violation`` and the planning limits. Infeasible trajectories are written too, so
    the user can see where they fail; the ``feasible`` line says which it is.
    """
    from hexview.recording import CMD_LEGS, CMD_POSE, write_recording

    if not isinstance(vt, ValidatedTrajectory):
        raise TypeError("save_trajectory_csv needs a ValidatedTrajectory (see certify())")
    path = Path(path)
    traj, rep = vt.trajectory, vt.report
    meta: dict[str, Any] = {"kind": "trajectory", "rate_hz": f"{traj.rate_hz:g}"}
    src = Path(vt.geometry.source)
    if src.suffix == ".toml" and src.exists():
        meta["geometry"] = os.path.relpath(src.resolve(), path.resolve().parent)
    meta["geometry_name"] = vt.geometry.name
    meta["geometry_fingerprint"] = vt.geometry_fingerprint
    meta["feasible"] = "true" if rep.feasible else "false"
    if rep.first_violation is not None:
        meta["first_violation"] = rep.first_violation.describe()
    if traj.limits is not None:
        for k, v in traj.limits.to_json().items():
            meta[k] = ",".join(f"{x:g}" for x in v)
    meta.update(metadata or {})
    data: dict[str, np.ndarray] = {"t": traj.t}
    for k, c in enumerate(CMD_POSE):
        data[c] = traj.poses[:, k]
    for k, c in enumerate(CMD_LEGS):
        data[c] = vt.legs[:, k]
    wcol = np.full(len(traj), np.nan)
    wcol[traj.waypoint_indices] = np.arange(1, len(traj.waypoint_indices) + 1)
    data["waypoint"] = wcol
    return write_recording(path, data, meta)
