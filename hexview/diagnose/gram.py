"""Linear least squares from sufficient statistics, accumulated chunk by chunk and per fold.

A channel whose effects are linear in their parameters (the external-pose channel) is fitted
from the Gram matrix ``AᵀA``, ``Aᵀb`` and ``bᵀb`` of its whitened design, summed over row
chunks, so that the cost of every candidate model during selection is independent of the
recording's length and the rows never have to be held at once. Blocked cross-validation uses
the same sums per fold: the fit without fold f is ``(G − G_f)⁻¹ (g − g_f)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FoldGram"]


class FoldGram:
    """``Σ AᵀA``, ``Σ Aᵀb``, ``Σ bᵀb`` and the row count, per fold.

    Parameters
    ----------
    n_cols : int
        Columns of the design.
    folds : int
        Number of (time-blocked) folds.
    """

    def __init__(self, n_cols: int, folds: int) -> None:
        self.gram = np.zeros((folds, n_cols, n_cols))
        self.rhs = np.zeros((folds, n_cols))
        self.bb = np.zeros(folds)
        self.rows = np.zeros(folds, dtype=np.int64)

    def add(self, a: np.ndarray, b: np.ndarray, fold: np.ndarray) -> None:
        """Accumulate design rows ``a`` (m, K) and targets ``b`` (m,) of the given folds (m,)."""
        for f in np.unique(fold):
            sel = fold == f
            af, bf = a[sel], b[sel]
            self.gram[f] += af.T @ af
            self.rhs[f] += af.T @ bf
            self.bb[f] += bf @ bf
            self.rows[f] += int(sel.sum())

    @property
    def n_obs(self) -> int:
        return int(self.rows.sum())

    def _solve(self, g: np.ndarray, r: np.ndarray, cols: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        gs = g[np.ix_(cols, cols)]
        d = np.sqrt(np.clip(np.diag(gs), 1e-300, None))
        gn = gs / np.outer(d, d)
        inv = np.linalg.pinv(gn, rcond=1e-11, hermitian=True)
        coef = inv @ (r[cols] / d) / d
        return coef, inv / np.outer(d, d)

    def fit(self, cols: np.ndarray | list[int], exclude: int | None = None
            ) -> tuple[np.ndarray, float, np.ndarray]:
        """Coefficients, RSS and ``(AᵀA)⁻¹`` of the columns ``cols`` (optionally without one
        fold)."""
        cols = np.asarray(cols, dtype=int)
        keep = np.ones(len(self.bb), bool)
        if exclude is not None:
            keep[exclude] = False
        g, r, bb = self.gram[keep].sum(0), self.rhs[keep].sum(0), float(self.bb[keep].sum())
        if cols.size == 0:
            return np.zeros(0), bb, np.zeros((0, 0))
        coef, cov = self._solve(g, r, cols)
        rss = bb - 2.0 * coef @ r[cols] + coef @ g[np.ix_(cols, cols)] @ coef
        return coef, float(max(rss, 0.0)), cov

    def heldout_rss(self, cols: np.ndarray | list[int]) -> np.ndarray:
        """Per-fold RSS of fold f under the fit on the other folds, ``(folds,)``."""
        cols = np.asarray(cols, dtype=int)
        out = np.empty(len(self.bb))
        for f in range(len(self.bb)):
            if cols.size == 0:
                out[f] = self.bb[f]
                continue
            coef, _, _ = self.fit(cols, exclude=f)
            gf = self.gram[f][np.ix_(cols, cols)]
            out[f] = self.bb[f] - 2.0 * coef @ self.rhs[f][cols] + coef @ gf @ coef
        return out
