"""Noise floor, whiteness and localisation of residuals above the floor."""

from __future__ import annotations

import numpy as np

__all__ = [
    "autocorr_inflation",
    "detect_quantum",
    "diff_noise_sigma",
    "diff_noise_sigma_rms",
    "white_noise_sigma",
    "excess_windows",
    "excess_z",
    "lag1",
    "long_run_inflation",
]


def diff_noise_sigma(r: np.ndarray) -> np.ndarray:
    """White-noise σ per column from the MAD of second differences (smooth parts cancel)."""
    d2 = np.diff(np.asarray(r, float), n=2, axis=0)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(6.0)


def diff_noise_sigma_rms(r: np.ndarray, trim: float = 6.0) -> np.ndarray:
    """White-noise σ per column from the RMS of second differences, trimmed at ``trim`` robust
    scales. Unlike the MAD it stays unbiased on quantised data, where the second differences
    sit on a lattice of encoder steps and their median absolute value jumps by whole steps."""
    d2 = np.diff(np.asarray(r, float), n=2, axis=0)
    d2 = d2 - np.median(d2, axis=0)
    scale = np.maximum(1.4826 * np.median(np.abs(d2), axis=0), np.sqrt(np.mean(d2 * d2, axis=0))
                       * 0.25)
    out = np.empty(d2.shape[1])
    for i in range(d2.shape[1]):
        c = d2[:, i]
        c = c[np.abs(c) <= trim * max(scale[i], 1e-300)]
        out[i] = np.sqrt(np.mean(c * c) / 6.0) if c.size else 0.0
    return out


def white_noise_sigma(r: np.ndarray, quantum: float) -> tuple[np.ndarray, dict]:
    """The tracking noise floor per column and how it was estimated.

    Without a detected encoder step: the MAD of second differences. With a step ``q``: the
    smaller of the MAD and the trimmed-RMS estimate (the MAD is biased upward by up to a whole
    step on lattice data, e.g. 10 nm white noise under 50 nm quantisation reads as 30 nm), but
    never below the quantisation floor ``q/√12``.
    """
    mad = diff_noise_sigma(r)
    info = {"sigma_from_second_differences_mm": mad.tolist()}
    if quantum > 0:
        rms = diff_noise_sigma_rms(r)
        info["sigma_from_second_differences_rms_mm"] = rms.tolist()
        sig = np.maximum(np.minimum(mad, rms), quantum / np.sqrt(12.0))
    else:
        sig = mad
    return np.maximum(sig, 1e-7), info


def detect_quantum(x: np.ndarray, candidates: tuple[float, ...] = (1e-6, 5e-6, 1e-5, 2e-5,
                                                                   5e-5, 1e-4, 1e-3)) -> float:
    """The largest encoder step (mm) of which all values are integer multiples, or 0."""
    x = np.asarray(x, float).ravel()
    x = x[np.isfinite(x)]
    if x.size < 10:
        return 0.0
    for q in sorted(candidates, reverse=True):
        k = x / q
        if np.max(np.abs(k - np.round(k))) < 1e-3:
            return q
    return 0.0


def lag1(z: np.ndarray) -> float:
    """Lag-1 autocorrelation of a series (columns pooled)."""
    z = np.asarray(z, float)
    z = z - z.mean(axis=0)
    den = np.sum(z * z)
    return float(np.sum(z[1:] * z[:-1]) / den) if den > 0 else 0.0


def autocorr_inflation(z: np.ndarray, block: int | None = None) -> float:
    """Variance inflation of sums of the whitened residual ``z`` (N, m) by batch means.

    1 for white noise; ``n_eff = n / inflation``. Uses blocks of ``block`` samples (default
    about N^(1/2)) and takes the larger of the batch-means and the AR(1) estimate.
    """
    return float(_autocorr_batch(_stack_of_one(z), block)[0])


def long_run_inflation(z: np.ndarray) -> float:
    """A conservative variance inflation for slowly varying noise (a drifting metrology):
    the largest of :func:`autocorr_inflation` and the batch-means ratio with ten blocks, which
    sees correlation times up to a tenth of the series that √N blocks miss."""
    return float(long_run_inflation_batch(_stack_of_one(z))[0])


def long_run_inflation_batch(z: np.ndarray) -> np.ndarray:
    """:func:`long_run_inflation` of each of ``z`` (b, N, m) at once (the null calibration
    computes hundreds)."""
    out = _autocorr_batch(z)
    nb, n, _ = z.shape
    b = n // 10
    if b >= 2:
        zz = z[:, : 10 * b] - z[:, : 10 * b].mean(axis=1, keepdims=True)
        var = np.mean(zz * zz, axis=(1, 2))
        means = zz.reshape(nb, 10, b, -1).mean(axis=2)
        ten = b * np.mean(means * means, axis=(1, 2)) / np.where(var > 0, var, 1.0)
        out = np.where(var > 0, np.maximum(out, ten), out)
    return out


def _stack_of_one(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, float)
    return (z[:, None] if z.ndim == 1 else z)[None]


def _autocorr_batch(z: np.ndarray, block: int | None = None) -> np.ndarray:
    """:func:`autocorr_inflation` of each of ``z`` (b, N, m)."""
    nb, n, _ = z.shape
    out = np.ones(nb)
    if n < 20:
        return out
    b = block or max(5, int(np.sqrt(n)))
    k = n // b
    if k < 4:
        return out
    zz = z[:, : k * b] - z[:, : k * b].mean(axis=1, keepdims=True)
    means = zz.reshape(nb, k, b, -1).mean(axis=2)
    var = np.mean(zz * zz, axis=(1, 2))
    bm = np.where(var > 0, b * np.mean(means * means, axis=(1, 2)) / np.where(var > 0, var, 1.0),
                  1.0)
    zc = z - z.mean(axis=1, keepdims=True)  # lag1, columns pooled
    den = np.sum(zc * zc, axis=(1, 2))
    rho = np.maximum(0.0, np.where(den > 0, np.sum(zc[:, 1:] * zc[:, :-1], axis=(1, 2))
                                   / np.where(den > 0, den, 1.0), 0.0))
    ar = np.where(rho < 0.999, (1 + rho) / (1 - np.minimum(rho, 0.999)), 1e3)
    return np.maximum(1.0, np.maximum(bm, np.minimum(ar, 1e3)))


def excess_z(z: np.ndarray, inflation: float) -> float:
    """How many standard deviations the mean of z² lies above 1 (white unit-variance noise),
    with the sample count reduced by ``inflation``."""
    z = np.asarray(z, float).ravel()
    n_eff = max(1.0, z.size / max(inflation, 1.0))
    return float((np.mean(z * z) - 1.0) * np.sqrt(n_eff / 2.0))


def excess_windows(t: np.ndarray, z: np.ndarray, width: int, thresh: float,
                   max_windows: int = 8) -> list[list[float]]:
    """Time windows where the moving mean of z² (pooled over columns) exceeds ``1 + thresh·√(2/w)``.

    Returns merged ``[t_start, t_end]`` windows, the strongest ``max_windows`` in time order.
    """
    z2 = np.mean(np.atleast_2d(np.asarray(z, float).T).T ** 2, axis=1)
    n = z2.size
    w = max(3, min(width, n))
    m = np.convolve(z2, np.ones(w) / w, mode="same")
    limit = 1.0 + thresh * np.sqrt(2.0 / w)
    hot = m > limit
    if not hot.any():
        return []
    edges = np.flatnonzero(np.diff(np.r_[0, hot.astype(int), 0]))
    wins = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        wins.append((float(m[a:b].max()), float(t[a]), float(t[min(b, n) - 1])))
    wins.sort(reverse=True)
    return [[a, b] for _, a, b in sorted(wins[:max_windows], key=lambda x: x[1])]
