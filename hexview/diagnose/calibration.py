"""Null calibration of the external channel when its noise is estimated from few rows.

A survey of a few dozen poses estimates its 6×6 metrology covariance from the very rows the
effects are fitted to, on ν ≈ m − p/6 degrees of freedom (m rows, p parameters of the
saturated model). With ν of a few tens that estimate is poor in some directions: the
smallest eigenvalues of a Wishart matrix are biased low (to about (1 − √(6/ν))² of the truth),
so the residual whitened with it is inflated along them, and every χ² test of the channel —
the gate, each candidate's ΔBIC, the held-out gain — becomes anti-conservative, with F-like
tails that a fixed margin does not cover. On 40-pose null surveys this alone raised the false
alarms to about one in ten.

Instead of an approximate correction, the null distribution of those statistics is simulated:
Gaussian noise with the estimated covariance goes through the same steps as the data (the
saturated fit and its covariance, the whitening, the noise inflation, the scan of each leg's
cyclic period) and the same scores. Whitening with a covariance estimated from the data makes
the statistics nearly invariant to the covariance the noise was simulated with, so the
estimate can stand in for the unknown truth. The calibration gives the ΔBIC margin that the
best candidate beats under noise alone with probability :data:`QUANTILE`, and the mean and
spread of the channel's excess statistic, so that "excess σ" means the same in a 40-pose
survey as in a long recording.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from hexview.diagnose.noise import long_run_inflation_batch

__all__ = ["NullCalibration", "QUANTILE", "REPLICAS", "calibrate_null", "solve_gram"]

#: replicas of the simulated null (the margin is their 0.5 % point: the 5th most extreme)
REPLICAS = 1000
#: probability, under noise alone, that the best candidate beats the calibrated margin
QUANTILE = 0.005

#: (label → pose-space columns (b, m, 6, w) or (m, 6, w)) for b simulated noises (b, m, 6)
Design = Callable[[np.ndarray], dict[str, np.ndarray]]
#: (saturated designs (b, m, 6, p), pose-space residuals (b, m, 6)) → covariances (b, 6, 6)
CovEstimate = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class NullCalibration:
    """What noise alone does to the channel's statistics, from :func:`calibrate_null`.

    Attributes
    ----------
    margin : float
        The ΔBIC (a positive number) that the best candidate's score reaches under noise alone
        with probability :data:`QUANTILE`; never below the nominal margin.
    excess_mean, excess_sd : float
        Mean and spread of the raw excess statistic (:func:`hexview.diagnose.noise.excess_z`)
        of the whole channel under noise alone.
    axis_mean, axis_sd : (6,) ndarray
        The same per pose axis.
    replicas : int
    """

    margin: float
    excess_mean: float
    excess_sd: float
    axis_mean: np.ndarray
    axis_sd: np.ndarray
    replicas: int

    def sigma(self, raw: float) -> float:
        """A raw excess statistic of the channel in σ of its simulated null."""
        return float((raw - self.excess_mean) / max(self.excess_sd, 1e-12))

    def axis_sigma(self, raw: float, axis: int) -> float:
        """A raw excess statistic of one pose axis in σ of its simulated null."""
        return float((raw - self.axis_mean[axis]) / max(self.axis_sd[axis], 1e-12))


def calibrate_null(rows: int, labels: list[str], saturated: list[str], design: Design,
                   estimate_cov: CovEstimate, cov_pose: np.ndarray,
                   penalty: Callable[[str, np.ndarray], np.ndarray], margin: float, *,
                   noise_rows: np.ndarray | None = None, replicas: int | None = None,
                   seed: int = 0) -> NullCalibration:
    """Simulate the null distribution of the channel's statistics.

    Parameters
    ----------
    rows : the channel's rows (m)
    labels : candidate groups scored by the forward selection's first step
    saturated : the groups of the saturated model the noise is estimated from
    design : the pose-space columns of every group for a simulated noise (groups whose
        shape is scanned on the data, the cyclic error, are rescanned on it)
    estimate_cov : the channel's own covariance estimate
    cov_pose : (6, 6) covariance to simulate the noise with (mm, deg)
    penalty : ``penalty(label, inflation)``, the BIC charge of a group (array inflation)
    margin : the nominal margin; the calibrated one is never smaller
    noise_rows : (k, 6), optional
        Unit-covariance noise rows to resample (with random signs) instead of drawing
        Gaussian noise: the data's own residual when its tails are heavy.
    seed : the simulation's seed (fixed: a diagnosis is reproducible)
    """
    # hundreds of small solves: BLAS threads would cost more than they save
    with threadpool_limits(1, user_api="blas"):
        return _calibrate(rows, labels, saturated, design, estimate_cov, cov_pose, penalty,
                          margin, REPLICAS if replicas is None else replicas, seed, noise_rows)


def _calibrate(rows: int, labels: list[str], saturated: list[str], design: Design,
               estimate_cov: CovEstimate, cov_pose: np.ndarray,
               penalty: Callable[[str, np.ndarray], np.ndarray], margin: float, replicas: int,
               seed: int, noise_rows: np.ndarray | None, batch: int = 50) -> NullCalibration:
    rng = np.random.default_rng(seed)
    chol = np.linalg.cholesky(cov_pose)
    best, total, axes = [], [], []
    for b0 in range(0, replicas, batch):  # replicas in batches: stacked linear algebra
        nb = min(batch, replicas - b0)
        if noise_rows is None:
            u = rng.standard_normal((nb, rows, 6))
        else:
            pick = rng.integers(0, len(noise_rows), (nb, rows))
            u = noise_rows[pick] * rng.choice([-1.0, 1.0], (nb, rows, 1))
        e = u @ chol.T
        cols = design(e)  # label → (nb, m, 6, w)
        widths = [cols[k].shape[-1] for k in labels]
        offs = np.cumsum([0] + widths)
        at = {k: np.arange(offs[i], offs[i + 1]) for i, k in enumerate(labels)}
        sat_cols = np.concatenate([at[k] for k in saturated])
        a_raw = np.concatenate([np.broadcast_to(cols[k], (nb, *cols[k].shape[-3:]))
                                for k in labels], axis=-1)
        cov = estimate_cov(a_raw[..., sat_cols], e)
        linv = np.linalg.inv(np.linalg.cholesky(cov))
        z = e @ linv.swapaxes(-1, -2)
        zf = z.reshape(nb, rows * 6)
        a = (linv[:, None] @ a_raw).reshape(nb, rows * 6, -1)
        at_ = a.swapaxes(-1, -2)
        gram = at_ @ a
        bz = (at_ @ zf[..., None])[..., 0]
        c_sat = solve_gram(gram[:, sat_cols[:, None], sat_cols[None, :]], bz[:, sat_cols])
        res = zf - np.einsum("bnk,bk->bn", a[:, :, sat_cols], c_sat)
        infl = long_run_inflation_batch(res.reshape(nb, rows, 6))
        score = np.full(nb, np.inf)
        for w in sorted(set(widths)):
            ks = [k for k, wk in zip(labels, widths, strict=True) if wk == w]
            idx = np.stack([at[k] for k in ks])  # (L, w)
            g = gram[:, idx[:, :, None], idx[:, None, :]]  # (nb, L, w, w)
            r = bz[:, idx]  # (nb, L, w)
            gain = np.einsum("bli,bli->bl", r, np.linalg.solve(g, r[..., None])[..., 0])
            pen = np.stack([penalty(k, infl) for k in ks], axis=1)  # (nb, L)
            score = np.minimum(score, np.min(-gain / infl[:, None] + pen, axis=1))
        best.append(score)
        total.append(_excess(z.reshape(nb, -1), infl))
        axes.append(np.stack([_excess(z[:, :, j], infl) for j in range(6)], axis=1))
    best, total, axes = np.concatenate(best), np.concatenate(total), np.concatenate(axes)
    cal_margin = max(float(margin), -float(np.quantile(best, QUANTILE)))
    return NullCalibration(cal_margin, float(total.mean()), float(total.std(ddof=1)),
                           axes.mean(axis=0), axes.std(axis=0, ddof=1), replicas)


def _excess(z: np.ndarray, inflation: np.ndarray) -> np.ndarray:
    """:func:`hexview.diagnose.noise.excess_z` of each row of ``z`` (b, n)."""
    n_eff = np.maximum(1.0, z.shape[1] / np.maximum(inflation, 1.0))
    return (np.mean(z * z, axis=1) - 1.0) * np.sqrt(n_eff / 2.0)


def solve_gram(gram: np.ndarray, rhs: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Least-squares coefficients from the normal equations ``gram @ c = rhs`` (stacks
    allowed: ``(..., p, p)`` and ``(..., p)``).

    The columns are first scaled to unit norm, so that their units do not matter. A
    well-conditioned system is solved directly (ten times faster than an eigenvalue
    decomposition); otherwise directions whose singular value is below ``rcond`` of the
    largest (or below what the normal equations resolve) are dropped, and the minimum-norm
    solution in the scaled columns is returned.
    """
    diag = np.diagonal(gram, axis1=-2, axis2=-1)
    sc = np.where(diag > 0, 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0)), 0.0)
    g = gram * sc[..., :, None] * sc[..., None, :]
    r = sc * rhs
    try:
        d = np.diagonal(np.linalg.cholesky(g), axis1=-2, axis2=-1)
        if np.all(d.min(axis=-1) > 1e-6):
            return sc * np.linalg.solve(g, r[..., None])[..., 0]
    except np.linalg.LinAlgError:
        pass
    w, v = np.linalg.eigh(g)
    cut = max(rcond ** 2, 1e-13) * np.maximum(w[..., -1:], 1e-300)
    inv = np.where(w > cut, 1.0 / np.where(w > cut, w, 1.0), 0.0)
    return sc * np.einsum("...ij,...j->...i", v, inv * np.einsum("...ji,...j->...i", v, r))
