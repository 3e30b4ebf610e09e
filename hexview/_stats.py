"""Streaming residual statistics: accumulate over chunks, equal to the in-memory results.

For recordings too long to hold in memory the diagnosis feeds residual chunks (``(n, k)``
arrays, one column per channel, NaN where a channel was not measured) to these accumulators
and reads the statistics at the end. Every accumulator merges chunk summaries with the
pairwise (Chan et al.) update in centred form, so no sum of large numbers is ever
differenced: the results equal the one-pass in-memory formulas to ~1e-15 relative whatever
the chunking (tests check 1e-12). Memory is O(k), independent of the recording length.

- :class:`Moments`: count, mean, variance, sum of squares (RSS), RMS, min, max per column.
- :class:`Lag1`: lag-1 autocorrelation per column over consecutive finite samples (the
  in-memory reference is :func:`lag1_reference`).
- :class:`SecondDifferenceNoise`: the white-noise σ from the RMS of second differences
  (smooth motion cancels; ``E[(Δ²x)²] = 6σ²`` for white noise), with the two samples that
  straddle each chunk boundary carried over.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Lag1", "Moments", "SecondDifferenceNoise", "lag1_reference"]


def _as2d(x: np.ndarray) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a[:, None] if a.ndim == 1 else a


class Moments:
    """Per-column count, mean, M2 (sum of squared deviations), sum of squares, min, max.

    NaN entries are skipped column by column.
    """

    def __init__(self) -> None:
        self.n: np.ndarray | None = None

    def update(self, x: np.ndarray) -> Moments:
        """Add a chunk ``(n, k)`` (or ``(n,)``); returns self."""
        # columns as contiguous rows: numpy then sums each with pairwise summation (a sum
        # down axis 0 of a C-order array accumulates row by row, ~100x less accurate)
        a = np.ascontiguousarray(_as2d(x).T)
        k = a.shape[0]
        ok = np.isfinite(a)
        nb = ok.sum(axis=1).astype(float)
        z = np.where(ok, a, 0.0)
        if self.n is None:
            self._shift = np.full(k, np.nan)
        elif k != self.n.shape[0]:
            raise ValueError(f"chunk has {k} columns, earlier chunks {self.n.shape[0]}")
        # accumulate y = x - K with K the column's first value: the means then carry rounding
        # errors of the size of the spread, not of the offset (300 mm legs, nm residuals)
        new = np.isnan(self._shift) & (nb > 0)
        if new.any():
            self._shift[new] = a[new, np.argmax(ok[new], axis=1)]
        y = np.where(ok, a - np.nan_to_num(self._shift)[:, None], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mb = np.where(nb > 0, y.sum(axis=1) / nb, 0.0)
        dev = np.where(ok, y - mb[:, None], 0.0)
        m2b = (dev * dev).sum(axis=1)
        ssb = (z * z).sum(axis=1)
        lo = np.where(nb > 0, np.where(ok, a, np.inf).min(axis=1, initial=np.inf), np.inf)
        hi = np.where(nb > 0, np.where(ok, a, -np.inf).max(axis=1, initial=-np.inf), -np.inf)
        if self.n is None:
            self.n, self._mean_y, self.m2, self.sumsq = nb, mb, m2b, ssb
            self.min, self.max = lo, hi
            return self
        n = self.n + nb
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = mb - self._mean_y
            frac = np.where(n > 0, nb / n, 0.0)
            self.m2 = self.m2 + m2b + delta * delta * self.n * frac
            self._mean_y = self._mean_y + delta * frac
        self.n, self.sumsq = n, self.sumsq + ssb
        self.min, self.max = np.minimum(self.min, lo), np.maximum(self.max, hi)
        return self

    def _need(self) -> None:
        if self.n is None:
            raise ValueError("no data accumulated")

    @property
    def mean(self) -> np.ndarray:
        """Mean per column; NaN where no sample."""
        self._need()
        return np.where(self.n > 0, self._shift + self._mean_y, np.nan)

    @property
    def var(self) -> np.ndarray:
        """Population variance (ddof 0) per column; NaN where no sample."""
        self._need()
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > 0, self.m2 / self.n, np.nan)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)

    @property
    def rss(self) -> np.ndarray:
        """Sum of squares of the values (the residual sum of squares for residuals)."""
        self._need()
        return self.sumsq

    @property
    def rms(self) -> np.ndarray:
        self._need()
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > 0, np.sqrt(self.sumsq / self.n), np.nan)


class Lag1:
    """Lag-1 autocorrelation per column, ``Σ (x_i − m)(x_{i+1} − m) / Σ (x_i − m)²``, over the
    finite samples of each column in order (gaps, e.g. an ext pose on every 10th sample, are
    closed up: consecutive *measured* samples form the pairs)."""

    def __init__(self) -> None:
        self._cols: list[_Lag1Col] | None = None

    def update(self, x: np.ndarray) -> Lag1:
        a = _as2d(x)
        if self._cols is None:
            self._cols = [_Lag1Col() for _ in range(a.shape[1])]
        if a.shape[1] != len(self._cols):
            raise ValueError(f"chunk has {a.shape[1]} columns, earlier chunks {len(self._cols)}")
        for j, col in enumerate(self._cols):
            v = a[:, j]
            col.update(v[np.isfinite(v)])
        return self

    @property
    def value(self) -> np.ndarray:
        if self._cols is None:
            raise ValueError("no data accumulated")
        return np.array([c.value for c in self._cols])

    @property
    def pooled(self) -> float:
        """Columns pooled (as :func:`hexview.diagnose.noise.lag1` on a whole block: every
        column centred on its own mean, numerators and denominators summed)."""
        if self._cols is None:
            raise ValueError("no data accumulated")
        num = sum(c.q for c in self._cols if c.n)
        den = sum(c.m2 for c in self._cols if c.n)
        return float(num / den) if den > 0 else 0.0


class _Lag1Col:
    """One column: n, mean, M2, and over the n−1 consecutive pairs the co-moment
    ``q = Σ d_i d_{i+1}`` and the sums of head / tail deviations (d = x − mean)."""

    def __init__(self) -> None:
        self.n = 0
        self.mean = self.m2 = self.q = self.head = self.tail = 0.0
        self.first = self.last = 0.0

    def update(self, v: np.ndarray) -> None:
        if v.size == 0:
            return
        if self.n == 0:
            self.shift = float(v[0])  # work on x - K (see Moments)
        v = v - self.shift
        mb = float(v.mean())
        d = v - mb
        nb = v.size
        b = (nb, mb, float(d @ d), float(d[1:] @ d[:-1]), float(d[:-1].sum()),
             float(d[1:].sum()), float(v[0]), float(v[-1]))
        if self.n == 0:
            (self.n, self.mean, self.m2, self.q, self.head, self.tail, self.first,
             self.last) = b
            return
        na, ma = self.n, self.mean
        n = na + nb
        m = ma + (mb - ma) * nb / n
        da, db = ma - m, mb - m  # shift of each part's deviations to the new mean
        pa_, pb = na - 1, nb - 1  # pairs inside each part
        qa = self.q + da * (self.head + self.tail) + pa_ * da * da
        qb = b[3] + db * (b[4] + b[5]) + pb * db * db
        cross = (self.last - m) * (b[6] - m)
        self.q = qa + qb + cross
        self.head = (self.head + pa_ * da) + (b[4] + pb * db) + (self.last - m)
        self.tail = (self.tail + pa_ * da) + (b[5] + pb * db) + (b[6] - m)
        self.m2 = self.m2 + b[2] + (mb - ma) ** 2 * na * nb / n
        self.n, self.mean, self.last = n, m, b[7]

    @property
    def value(self) -> float:
        return self.q / self.m2 if self.m2 > 0 else 0.0


def lag1_reference(x: np.ndarray) -> np.ndarray:
    """In-memory lag-1 autocorrelation per column over the finite samples (for checks).

    Centred as ``(v - v[0]) - mean(v - v[0])``: centring a 300 mm column on its mean directly
    leaves a rounding offset of ~1e-14 mm in every deviation, which moves a lag-1 value by
    ~1e-12 relative (checked against exact rational arithmetic)."""
    a = _as2d(x)
    out = np.zeros(a.shape[1])
    for j in range(a.shape[1]):
        v = a[:, j][np.isfinite(a[:, j])]
        if v.size < 2:
            continue
        v = v - v[0]
        d = v - v.mean()
        den = d @ d
        out[j] = (d[1:] @ d[:-1]) / den if den > 0 else 0.0
    return out


class SecondDifferenceNoise:
    """White-noise σ per column from the RMS of second differences, ``sqrt(mean(Δ²x²)/6)``.

    Consecutive rows are the samples (NaN rows of a column break its differences there, as
    ``numpy.diff`` would give NaN, and are skipped). The last two rows of each chunk are
    carried into the next, so the result does not depend on the chunking. With ``trim`` (in
    units of a robust scale given by the caller, e.g. from a first pass or an excerpt) the
    second differences larger than ``trim · scale`` are left out, as in
    :func:`hexview.diagnose.noise.diff_noise_sigma_rms`.
    """

    def __init__(self, trim_abs: np.ndarray | float | None = None) -> None:
        self.trim_abs = trim_abs
        self._tail: np.ndarray | None = None
        self.moments = Moments()

    def update(self, x: np.ndarray) -> SecondDifferenceNoise:
        a = _as2d(x)
        if self._tail is not None:
            a = np.concatenate([self._tail, a])
        if len(a) >= 3:
            d2 = a[2:] - 2.0 * a[1:-1] + a[:-2]
            if self.trim_abs is not None:
                d2 = np.where(np.abs(d2) <= self.trim_abs, d2, np.nan)
            self.moments.update(d2)
        self._tail = a[-2:].copy()
        return self

    @property
    def sigma(self) -> np.ndarray:
        if self.moments.n is None:
            raise ValueError("fewer than 3 samples accumulated")
        return np.sqrt(self.moments.sumsq / np.maximum(self.moments.n, 1) / 6.0)
