"""Setpoints of a certified trajectory file, resampled chunk by chunk in bounded memory.

:func:`resample_chunks` is :func:`hexview.controllers.streaming.resample` over consecutive
chunks of samples: the same uniform grid (``t0 + k / rate``, the end point appended when off
the grid) and the same linear interpolation, with the last sample of each chunk carried into
the next so that every grid point falls into the same interval as in the whole-array
resampling. The values are bit-identical (``numpy.interp`` on a sub-range of the samples uses
the same interval and formula).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

__all__ = ["FileSetpoints", "resample_chunks", "resampled_count"]


def _grid(t0: float, t_end: float, rate_hz: float) -> tuple[float, int, bool]:
    """``(dt, n, append_end)`` of the grid :func:`~.streaming.resample` builds."""
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    dt = 1.0 / rate_hz
    n = int(np.floor((t_end - t0) / dt + 1e-9)) + 1
    return dt, n, bool(t0 + dt * (n - 1) < t_end - 1e-12)


def resampled_count(t0: float, t_end: float, rate_hz: float) -> int:
    """Number of setpoints :func:`resample_chunks` yields for samples spanning [t0, t_end] s."""
    _, n, append = _grid(t0, t_end, rate_hz)
    return n + int(append)


def resample_chunks(chunks: Iterable[tuple[np.ndarray, np.ndarray]], rate_hz: float,
                    t0: float, t_end: float) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Resample consecutive ``(t (n,), poses (n, 6))`` chunks on the uniform grid of ``rate_hz``.

    Parameters
    ----------
    chunks : iterable of (t, poses), s and mm/deg
        Consecutive, strictly increasing times; ``t0`` and ``t_end`` are the first and last
        sample times of all chunks together (known from the certification).
    rate_hz : float, Hz

    Yields
    ------
    t_out : (m,) array, s
    poses_out : (m, 6) array, mm/deg
        Equal to the slices of ``resample(all t, all poses, rate_hz)``.
    """
    dt, n, append = _grid(t0, t_end, rate_hz)
    k = 0
    tail: tuple[np.ndarray, np.ndarray] | None = None  # the chunk kept for the grid's end
    for t, poses in chunks:
        if tail is not None:  # carry the previous chunk's last sample across the cut
            t = np.concatenate([tail[0][-1:], t])
            poses = np.concatenate([tail[1][-1:], poses])
        tail = (t, poses)
        # grid points up to this chunk's last sample: k1 = #{k : t0 + dt k <= t[-1]}
        k1 = min(n, int(np.floor((t[-1] - t0) / dt)) + 2)
        while k1 > k and t0 + dt * (k1 - 1) > t[-1]:
            k1 -= 1
        if k1 > k:
            yield _interp(t, poses, t0 + dt * np.arange(k, k1))
            k = k1
    if tail is None:
        return
    t, poses = tail
    rest = t0 + dt * np.arange(k, n)  # within the 1e-9 slack past the end: clamped
    if append:
        rest = np.append(rest, t_end)
    if rest.size:
        yield _interp(t, poses, rest)


def _interp(t: np.ndarray, poses: np.ndarray, tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return tt, np.column_stack([np.interp(tt, t, poses[:, j]) for j in range(6)])


class _Prefetch:
    """Runs a chunk iterator in a daemon thread up to ``depth`` chunks ahead, so that reading,
    digesting and resampling the next chunk never stalls the streaming loop (a stall would
    trip the watchdog or make a real-time stream late). Iterating re-raises the producer's
    exception at the point where its chunk would have come."""

    _END = object()

    def __init__(self, chunks: Iterable[Any], depth: int = 2) -> None:
        self._q: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(chunks,), daemon=True,
                                        name="hexview-prefetch")
        self._thread.start()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, chunks: Iterable[Any]) -> None:
        try:
            for item in chunks:
                if not self._put(item):
                    return
        except BaseException as exc:  # noqa: BLE001 - re-raised in the consumer
            self._put(_Failed(exc))
            return
        self._put(self._END)

    def __iter__(self) -> Iterator[Any]:
        try:
            while True:
                item = self._q.get()
                if item is self._END:
                    return
                if isinstance(item, _Failed):
                    raise item.exc
                yield item
        finally:
            self.close()

    def close(self) -> None:
        self._stop.set()


class _Failed:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


class FileSetpoints:
    """The ``(t, pose)`` setpoints of a :class:`~hexview.trajectory.CertifiedFile` at
    ``rate_hz``, read lazily in a prefetch thread (each chunk after its digest matched).

    The first chunk is read when this is made, so a file that fails at once (unreadable, its
    first chunk changed) raises here, before a stream starts. :meth:`close` stops the
    prefetch thread (the stream calls it however it ends).

    Attributes
    ----------
    count : int
        Number of setpoints.
    """

    def __init__(self, cert: Any, rate_hz: float) -> None:
        self.count = resampled_count(cert.t_start, cert.t_end, rate_hz)
        self._prefetch = _Prefetch(resample_chunks(cert.iter_samples(), rate_hz,
                                                   cert.t_start, cert.t_end))
        self._chunks = iter(self._prefetch)
        try:
            self._first = next(self._chunks, None)
        except BaseException:
            self.close()
            raise

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        if self._first is not None:
            tt, poses = self._first
            self._first = None
            yield from zip(tt.tolist(), poses, strict=True)
        for tt, poses in self._chunks:
            yield from zip(tt.tolist(), poses, strict=True)

    def close(self) -> None:
        self._prefetch.close()
