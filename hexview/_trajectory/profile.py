"""Chaining single-segment ruckig trajectories and evaluating them vectorized.

ruckig 0.19.4 (community) has no intermediate waypoints offline (setting
``intermediate_positions`` tries a cloud service — never done here), so every waypoint-to-waypoint
segment is its own ``calculate`` call, started from the exact end state of the previous one.
Sampling does not call ``at_time`` per sample: each DOF's profile is a list of constant-jerk
phases (``Profile.t``, ``.j`` and the boundary states ``.p/.v/.a``), which are gathered for
all segments into one piecewise-cubic table per DOF and evaluated with one ``searchsorted``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DOF = 6


@dataclass
class PieceTable:
    """Piecewise constant-jerk motion of one DOF: piece k starts at ``start[k]`` (s) in state
    ``(p[k], v[k], a[k])`` and runs with jerk ``j[k]`` until the next piece starts."""

    start: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


@dataclass
class ChainResult:
    tables: list[PieceTable]
    #: sample index of every waypoint (the first is 0)
    waypoint_samples: np.ndarray
    #: (M-1,) segment durations in s (integer multiples of the sample period)
    durations: np.ndarray
    #: index of the last sample (the last waypoint, or the end of its dwell)
    end_sample: int = 0


def stopping_speed(dist: np.ndarray, acc: np.ndarray, jerk: np.ndarray) -> np.ndarray:
    """Largest speed (from zero acceleration) that a jerk-limited brake stops within ``dist``.

    Distance to stop from speed v: ``v·sqrt(v/j)`` if ``v ≤ a²/j`` else ``v²/(2a) + v·a/(2j)``.
    """
    dist = np.maximum(np.asarray(dist, float), 0.0)
    acc, jerk = np.broadcast_arrays(np.asarray(acc, float), np.asarray(jerk, float))
    d_star = acc**3 / jerk**2
    low = np.cbrt(dist**2 * jerk)
    high = 0.5 * (-(acc**2) / jerk + np.sqrt(acc**4 / jerk**2 + 8.0 * acc * dist))
    return np.where(dist <= d_star, low, high)


def pass_through_velocities(
    waypoints: np.ndarray, through: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
    jmax: np.ndarray, fraction: float = 0.5,
) -> np.ndarray:
    """Velocities at the waypoints (M, 6): zero at stop waypoints and at the ends; at a
    pass-through waypoint along the central-difference tangent, as fast as the velocity limits
    allow and slow enough that every axis could still stop within ``fraction`` of the shorter
    adjacent segment (no overshoot of the waypoint); zero on an axis that reverses there."""
    m = waypoints.shape[0]
    vel = np.zeros((m, DOF))
    if m < 3:
        return vel
    d_in = waypoints[1:-1] - waypoints[:-2]
    d_out = waypoints[2:] - waypoints[1:-1]
    tangent = d_in + d_out
    same = (np.sign(d_in) == np.sign(d_out)) & (d_in != 0.0) & (d_out != 0.0)
    tangent = np.where(same, tangent, 0.0)
    brake = stopping_speed(fraction * np.minimum(np.abs(d_in), np.abs(d_out)), amax, jmax)
    cap = np.minimum(vmax, brake)  # per-axis speed cap, (M-2, 6)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(tangent) > 0.0, cap / np.abs(tangent), np.inf)
    scale = ratio.min(axis=1)
    scale = np.where(np.isfinite(scale), scale, 0.0)
    inner = tangent * scale[:, None]
    inner[~through[1:-1]] = 0.0
    vel[1:-1] = inner
    return vel


def _profile_pieces(prof, t0: float, t_end: float, out: list[list[np.ndarray]]) -> None:
    """Append the pieces of one DOF profile that starts at global time ``t0``."""
    starts, ps, vs, as_, js = out
    off = 0.0
    brake = prof.brake
    if brake.duration > 0.0:
        for k in range(2):
            if brake.t[k] > 0.0:
                starts.append(min(t0 + off, t_end))
                ps.append(brake.p[k])
                vs.append(brake.v[k])
                as_.append(brake.a[k])
                js.append(brake.j[k])
                off += brake.t[k]
    tt, jj, pp, vv, aa = prof.t, prof.j, prof.p, prof.v, prof.a
    for k in range(7):
        if tt[k] > 0.0:
            starts.append(min(t0 + off, t_end))
            ps.append(pp[k])
            vs.append(vv[k])
            as_.append(aa[k])
            js.append(jj[k])
            off += tt[k]
    # hold / coast in the final state after the profile ends (profiles may end before a
    # discretised segment duration)
    starts.append(min(t0 + off, t_end))
    ps.append(pp[7])
    vs.append(vv[7])
    as_.append(aa[7])
    js.append(0.0)


def chain_segments(
    waypoints: np.ndarray, velocities: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
    jmax: np.ndarray, rate_hz: float, dwell_samples: int = 0,
) -> ChainResult:
    """Plan one phase-synchronised, duration-discretised ruckig segment per waypoint pair.

    Each segment starts at its waypoint exactly, with the velocity and acceleration of the
    previous segment's ``at_time(duration)`` end state, and ends at the next waypoint with the
    requested velocity and zero acceleration. ``vmax``, ``amax`` and ``jmax`` are ``(6,)`` or,
    for limits per segment (time scaling), ``(M - 1, 6)``. Durations are integer multiples of
    ``1/rate_hz``, so every waypoint falls on a sample. With ``dwell_samples`` > 0 the
    platform holds still that many cycles after arriving at every stop waypoint (for
    move-and-settle measurements); the waypoint's sample is its arrival.
    """
    from ruckig import (
        DurationDiscretization,
        InputParameter,
        Result,
        Ruckig,
        RuckigError,
        Synchronization,
        Trajectory,
    )

    dt = 1.0 / rate_hz
    otg = Ruckig(DOF, dt)
    inp = InputParameter(DOF)
    m = waypoints.shape[0]
    seg_v, seg_a, seg_j = (np.broadcast_to(np.asarray(x, float), (max(m - 1, 1), DOF))
                           for x in (vmax, amax, jmax))
    inp.synchronization = Synchronization.Phase
    inp.duration_discretization = DurationDiscretization.Discrete
    pieces: list[list[list[float]]] = [[[] for _ in range(5)] for _ in range(DOF)]
    samples = np.zeros(m, dtype=np.int64)
    durations = np.zeros(max(m - 1, 0))
    cur_v = np.zeros(DOF)
    cur_a = np.zeros(DOF)
    traj = Trajectory(DOF)
    n0 = 0
    for k in range(m - 1):
        a, b = waypoints[k], waypoints[k + 1]
        t0 = n0 / rate_hz
        if np.array_equal(a, b) and not cur_v.any() and not velocities[k + 1].any():
            samples[k + 1] = n0  # zero-length segment: both waypoints on the same sample
            continue
        inp.max_velocity = seg_v[k].tolist()
        inp.max_acceleration = seg_a[k].tolist()
        inp.max_jerk = seg_j[k].tolist()
        inp.current_position = a.tolist()
        inp.current_velocity = cur_v.tolist()
        inp.current_acceleration = cur_a.tolist()
        inp.target_position = b.tolist()
        inp.target_velocity = velocities[k + 1].tolist()
        inp.target_acceleration = [0.0] * DOF
        try:
            res = otg.calculate(inp, traj)
        except RuckigError as exc:
            raise ValueError(f"segment {k + 1} (waypoint {k + 1} → {k + 2}): {exc}") from None
        if res != Result.Working:
            raise ValueError(f"segment {k + 1} (waypoint {k + 1} → {k + 2}): ruckig {res}")
        dur = traj.duration
        n_seg = int(round(dur * rate_hz))
        if abs(n_seg - dur * rate_hz) > 1e-6 * max(1.0, n_seg):
            raise RuntimeError(f"ruckig duration {dur} s is not a multiple of {dt} s")
        t_end = (n0 + n_seg) / rate_hz
        profiles = traj.profiles[0]
        for d in range(DOF):
            _profile_pieces(profiles[d], t0, t_end, pieces[d])
        _, v_end, a_end = traj.at_time(dur)
        cur_v = np.array(v_end)
        cur_a = np.array(a_end)
        durations[k] = n_seg / rate_hz
        n0 += n_seg
        samples[k + 1] = n0
        if dwell_samples > 0 and not velocities[k + 1].any():
            for d in range(DOF):  # a constant piece: at rest on the waypoint
                for lst, val in zip(pieces[d], (t_end, b[d], 0.0, 0.0, 0.0), strict=True):
                    lst.append(val)
            cur_v, cur_a = np.zeros(DOF), np.zeros(DOF)
            n0 += dwell_samples
    tables = []
    for d in range(DOF):
        st, pp, vv, aa, jj = (np.asarray(x, float) for x in pieces[d])
        if st.size == 0:  # no motion at all
            st, pp = np.zeros(1), np.array([waypoints[0, d]])
            vv, aa, jj = np.zeros(1), np.zeros(1), np.zeros(1)
        tables.append(PieceTable(st, pp, vv, aa, jj))
    return ChainResult(tables=tables, waypoint_samples=samples, durations=durations,
                       end_sample=n0)


def evaluate_tables(
    tables: list[PieceTable], t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations and jerks ``(N, 6)`` at times ``t``."""
    n = t.shape[0]
    pos, vel, acc, jerk = (np.empty((n, DOF)) for _ in range(4))
    for d, tab in enumerate(tables):
        idx = np.searchsorted(tab.start, t, side="right") - 1
        np.maximum(idx, 0, out=idx)
        tau = t - tab.start[idx]
        j = tab.j[idx]
        a0 = tab.a[idx]
        v0 = tab.v[idx]
        pos[:, d] = tab.p[idx] + tau * (v0 + tau * (0.5 * a0 + tau * (j / 6.0)))
        vel[:, d] = v0 + tau * (a0 + 0.5 * tau * j)
        acc[:, d] = a0 + tau * j
        jerk[:, d] = j
    return pos, vel, acc, jerk
