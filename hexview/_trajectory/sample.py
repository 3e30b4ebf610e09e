"""Sampling piece tables fast: one sweep over sorted times instead of a search per sample."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _sweep(start, p, v, a, j, t, d, pos, vel, acc, jerk):  # pragma: no cover - compiled
    """Column ``d`` of the outputs at sorted times ``t``: the same index as
    ``searchsorted(start, t, 'right') - 1`` (clipped at 0) and the same arithmetic as
    :func:`hexview._trajectory.profile.evaluate_tables`, so the values are bit-identical."""
    k = 0
    m = start.shape[0]
    for i in range(t.shape[0]):
        ti = t[i]
        while k + 1 < m and start[k + 1] <= ti:
            k += 1
        tau = ti - start[k]
        jj = j[k]
        a0 = a[k]
        v0 = v[k]
        pos[i, d] = p[k] + tau * (v0 + tau * (0.5 * a0 + tau * (jj / 6.0)))
        vel[i, d] = v0 + tau * (a0 + 0.5 * tau * jj)
        acc[i, d] = a0 + tau * jj
        jerk[i, d] = jj


def evaluate_sorted(tables, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    np.ndarray]:
    """:func:`~hexview._trajectory.profile.evaluate_tables` for increasing ``t``."""
    n = t.shape[0]
    pos, vel, acc, jerk = (np.empty((n, len(tables))) for _ in range(4))
    t = np.ascontiguousarray(t, dtype=float)
    for d, tab in enumerate(tables):
        lo = max(0, int(np.searchsorted(tab.start, t[0], side="right")) - 1) if n else 0
        _sweep(tab.start[lo:], tab.p[lo:], tab.v[lo:], tab.a[lo:], tab.j[lo:], t, d, pos, vel,
               acc, jerk)
    return pos, vel, acc, jerk
