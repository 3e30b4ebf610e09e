"""Collision margins along a sampled trajectory, without measuring the meshes at every sample.

Leg–leg margins are exact at every sample (the compiled capsule kernel is fast). Mesh margins
use a motion bound: between samples n−1 and n no point of the platform, its bodies or the legs
moves more than ``M_n = |Δt| + θ_n · R`` (θ_n ≤ |Δrx| + |Δry| + |Δrz| in radians bounds the
relative rotation angle; R bounds the radius of everything that moves, the legs' body capsules
scaled by their lever), so a pair's gap changes by at most ``2 M_n``. After measuring a margin
``m ≥ 0`` at sample k, every later sample whose accumulated bound is still below ``m`` is
provably clear and is skipped. Every sample with a negative margin is measured, so the mask of
violations and the first violation are exact.
"""

from __future__ import annotations

import numpy as np

from hexview.geometry import Geometry


def motion_radius(geom: Geometry) -> float:
    """R of the motion bound, mm: the largest distance from the pivot of anything that moves
    with the platform, with the legs' body capsules counted by their lever."""
    from hexview.collision import _model

    model = _model(geom)
    spec = geom.collision
    r = float(np.linalg.norm(geom.platform_joints, axis=1).max())
    if spec.body_radius > 0:
        r *= max(1.0, 2.0 * spec.body_length / float(geom.length_min.min()))
    scene = model.scene
    for k, b in enumerate(scene.bodies):
        if b.moving:
            r = max(r, float(np.linalg.norm(scene.sphere_c[k])) + scene.sphere_r[k])
    return r


def body_margins_along(geom: Geometry, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``body_collision`` margins along consecutive poses (mm; NaN where not measured because
    provably clear), the binding pair per measured sample, and the number measured.

    A sample is measured only when the compiled broad phase cannot clear it (some pair's
    lower bound is below its clearance) and no earlier measurement covers it by the motion
    bound."""
    from hexview.collision import _model

    scene = _model(geom).scene
    n = poses.shape[0]
    margin = np.full(n, np.nan)
    pair = np.zeros(n, np.int64)
    if n == 0:
        return margin, pair, 0
    step = np.zeros(n)
    step[1:] = (np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
                + np.radians(np.abs(np.diff(poses[:, 3:], axis=0)).sum(axis=1))
                * motion_radius(geom))
    reach = np.cumsum(2.0 * step)  # bound on any pair's gap change from sample 0
    del step
    clear = scene.clearances
    block = 65_536
    lb_min = np.empty(n)
    for lo in range(0, n, block):
        lb_min[lo:lo + block] = (scene.lower_bounds(poses[lo:lo + block]) - clear).min(axis=1)
    measured = 0
    covered = -1  # samples up to here are proven clear by the last measurement
    for k in np.flatnonzero(lb_min < 0):
        if k <= covered:
            continue
        m, p = scene.gaps(poses[k:k + 1])
        margin[k], pair[k] = m[0], p[0]
        measured += 1
        if m[0] > 0:  # clear while the accumulated motion stays below the margin
            covered = int(np.searchsorted(reach, reach[k] + m[0], side="right")) - 1
    return margin, pair, measured


def _merge(c: int, m: np.ndarray, leg0: np.ndarray, scale: float, worst, code, raw, mask,
           cval, cidx, cleg) -> None:
    """Fold one pose-level collision margin (NaN = not measured) into the kernel's arrays."""
    ok = np.isfinite(m)
    if not ok.any():
        return
    norm = np.where(ok, m / scale, np.inf)
    upd = norm < worst
    worst[upd] = norm[upd]
    code[upd] = c * 6 + leg0[upd]
    raw[upd] = m[upd]
    bad = ok & (m < 0)
    mask[bad] |= np.left_shift(np.int64(1), (c * 6 + leg0[bad]).astype(np.int64))
    k = int(np.argmin(np.where(ok, m, np.inf)))
    cval[c], cidx[c], cleg[c] = m[k], k, leg0[k]


def merge_collisions(geom: Geometry, poses: np.ndarray, worst, code, raw, mask, cval, cidx,
                     cleg):
    """Add ``leg_collision`` (code 7) and ``body_collision`` (code 8) to a validation's
    per-sample arrays in place; returns ``detail(c, index, margin) -> (words, leg)``."""
    from hexview import collision as col

    model = col._model(geom)
    spec = geom.collision
    leg_code = body_pair = None
    if model.legs is not None:
        gap, leg_code = model.legs.gaps(poses)
        legs0 = model.legs.pairs[leg_code // 4, 0]
        _merge(7, gap - spec.leg_clearance, legs0, geom.stroke, worst, code, raw, mask, cval,
               cidx, cleg)
    if model.scene is not None:
        m, body_pair, _ = body_margins_along(geom, poses)
        legs0 = np.array([max(col.binding_leg_of_pair(geom, "body_collision", int(p)) - 1, 0)
                          for p in range(len(model.scene.pairs))], np.int64)[body_pair]
        _merge(8, m, legs0, geom.stroke, worst, code, raw, mask, cval, cidx, cleg)

    def detail(c: int, idx: int, margin: float) -> tuple[str, int]:
        if c == 7:
            text = col.describe_leg_code(geom, int(leg_code[idx]), margin)
            return text, col.binding_leg_of_pair(geom, "leg_collision", int(leg_code[idx]))
        p = int(body_pair[idx])
        return (col.describe_body_pair(geom, p, margin),
                col.binding_leg_of_pair(geom, "body_collision", p))

    return detail
