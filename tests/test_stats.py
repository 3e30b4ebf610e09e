"""Chunk-accumulated residual statistics equal the in-memory ones to 1e-12 relative."""

from __future__ import annotations

import numpy as np
import pytest
from chunking import chunks_of
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from hexview._stats import Lag1, Moments, SecondDifferenceNoise, lag1_reference
from hexview.recording import RecordingWriter, iter_chunks

RTOL = 1e-12


def _residuals(n: int, seed: int) -> np.ndarray:
    """Residual-like columns: white noise, AR(1), an offset far above the noise, gaps."""
    rng = np.random.default_rng(seed)
    white = rng.normal(0, 2e-5, n)
    ar = lfilter([1.0], [1.0, -0.9], rng.normal(0, 1e-5, n))
    offset = 300.0 + 1e-4 * np.sin(np.arange(n) / 50) + rng.normal(0, 5e-5, n)
    gappy = rng.normal(1e-3, 3e-5, n)
    gappy[np.arange(n) % 10 != 0] = np.nan  # an ext channel on every 10th sample
    return np.column_stack([white, ar, offset, gappy])


def _pooled_lag1(z: np.ndarray) -> float:
    """Columns pooled, each centred on its own mean (as the diagnosis's noise.lag1, but
    centred carefully: ``mean(axis=0)`` of a 2-D array sums row by row, and centring a 300 mm
    column directly leaves a rounding offset; either alone moves this reference by ~1e-12)."""
    z = z - z[0]  # (see lag1_reference)
    z = z - np.array([np.ascontiguousarray(z[:, j]).mean() for j in range(z.shape[1])])
    return float(np.sum(z[1:] * z[:-1]) / np.sum(z * z))


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def _check_all(x: np.ndarray, chunks) -> None:
    mom, lag, d2 = Moments(), Lag1(), SecondDifferenceNoise()
    for c in chunks:
        mom.update(c)
        lag.update(c)
        d2.update(c)
    ok = np.isfinite(x)
    for j in range(x.shape[1]):
        v = x[ok[:, j], j]
        assert mom.n[j] == v.size
        assert _rel(mom.mean[j], v.mean()) < RTOL
        assert _rel(mom.var[j], v.var()) < RTOL
        assert _rel(mom.rss[j], np.sum(v * v)) < RTOL
        assert mom.min[j] == v.min() and mom.max[j] == v.max()
    assert _rel(lag.value, lag1_reference(x)) < RTOL
    full = x[:, :3]  # no gaps: the diagnosis's pooled lag-1
    lag3 = Lag1()
    for c in chunks_of(full, [len(full) // 3, 1, 2, len(full) // 5]):
        lag3.update(c)
    assert _rel(lag3.pooled, _pooled_lag1(full)) < RTOL
    dd = np.diff(x, n=2, axis=0)
    ref = np.array([np.sqrt(np.mean(dd[np.isfinite(dd[:, j]), j] ** 2) / 6.0)
                    if np.isfinite(dd[:, j]).any() else np.nan for j in range(x.shape[1])])
    got = d2.sigma
    assert _rel(got[:3], ref[:3]) < RTOL
    assert np.isnan(ref[3]) and got[3] == 0.0  # every second difference has a gap


def test_chunked_statistics_equal_in_memory_for_awkward_chunkings():
    x = _residuals(20_000, seed=1)
    for sizes in ([20_000], [1] * 7 + [3, 2, 5000], [6_553] * 3, [2] * 50 + [19_900]):
        _check_all(x, chunks_of(x, sizes))


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=12), st.integers(0, 10_000))
def test_chunked_statistics_for_any_chunking(sizes, seed):
    x = _residuals(1_000, seed)
    _check_all(x, chunks_of(x, sizes))


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_statistics_over_iter_chunks_of_a_file_equal_the_full_read(tmp_path, suffix):
    x = _residuals(70_000, seed=2)
    path = tmp_path / f"res{suffix}"
    cols = ["t", "a", "b", "c", "d"]
    with RecordingWriter(path, cols, {"kind": "tracking"}, group_rows=9_999) as w:
        w.write_block(np.column_stack([np.arange(len(x)) / 2000.0, x]))
    from hexview.recording import read_recording

    full = read_recording(path, columns=cols[1:]).block(cols[1:])
    mom, lag = Moments(), Lag1()
    n_chunks = 0
    for chunk in iter_chunks(path, columns=cols[1:], chunk_rows=4_096):
        blk = np.column_stack([chunk[c] for c in cols[1:]])
        mom.update(blk)
        lag.update(blk)
        n_chunks += 1
    assert n_chunks > 3
    assert _rel(mom.var, np.nanvar(full, axis=0)) < RTOL
    assert _rel(lag.value, lag1_reference(full)) < RTOL


def test_accumulators_refuse_misuse():
    with pytest.raises(ValueError, match="no data"):
        _ = Moments().var
    m = Moments().update(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="3 columns"):
        m.update(np.zeros((3, 3)))
