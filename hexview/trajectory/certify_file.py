"""Certification of a trajectory *file*: the :class:`CertifiedFile` token that only
:func:`certify_file` makes, to stream a long trajectory in bounded memory.

:func:`certify_file` reads the file once, chunk by chunk (:func:`iter_trajectory_chunks`),
validates every chunk (the kernel and the exact merge of :func:`validate_file`) and, in the same
pass, digests the samples that a stream sends: the times and the six pose columns of each chunk
as float64. The token binds the file's size, modification time and those digests.
:meth:`CertifiedFile.iter_samples` reads the file again lazily and hands out a chunk only after
its digest matched. So what was validated is what is streamed, and a file changed after
certification is refused: at once when its size or mtime differ, and otherwise at the first
changed chunk, before any sample of that chunk leaves the reader. Memory does not depend on the
file's length (one chunk, ``chunk_rows`` samples, at a time).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hexview.geometry import Geometry
from hexview.recording import recording_info
from hexview.trajectory.certify import _Certificate, geometry_fingerprint
from hexview.trajectory.streaming import (
    Progress,
    _ReportMerger,
    iter_trajectory_chunks,
    validate_chunks,
)
from hexview.trajectory.types import InfeasibleTrajectoryError, ValidationLimits
from hexview.trajectory.validation import ValidationReport

__all__ = ["CertifiedFile", "TrajectoryFileChangedError", "certify_file"]

_TOKEN = object()
#: Samples per chunk of a certification and of the stream that reads the file again.
STREAM_CHUNK_ROWS = 65_536


class TrajectoryFileChangedError(InfeasibleTrajectoryError):
    """The trajectory file is no longer the one that was certified (refused, not streamed)."""


def _identity(path: Path) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns


def _chunk_digest(t: np.ndarray, poses: np.ndarray) -> bytes:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(t, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(poses, dtype="<f8").tobytes())
    return h.digest()


@dataclass(frozen=True, eq=False)
class CertifiedFile(_Certificate):
    """A trajectory file validated for a geometry, bound to the file's identity.

    The only way to make one is :func:`certify_file`; constructing it directly raises
    ``TypeError``. Controller adapters stream it like a
    :class:`~hexview.trajectory.ValidatedTrajectory` (``adapter.stream(cert, …)``), reading
    the samples lazily through :meth:`iter_samples`.

    Attributes
    ----------
    path : Path
    geometry : Geometry
    geometry_fingerprint : str
    report : ValidationReport
        The merged report of every chunk (no per-sample arrays).
    size : int, bytes
    mtime_ns : int, ns
        ``st_size`` and ``st_mtime_ns`` of the file when it was certified.
    digest : str
        SHA-256 (hex) over the chunk digests: the identity of the samples' values.
    chunk_digests : tuple of bytes
        SHA-256 of each chunk's ``t`` and poses (float64, little-endian).
    chunk_rows : int
        The chunking of the certification, which :meth:`iter_samples` repeats.
    t_start, t_end : float, s
        Times of the first and last sample.
    first_pose : (6,) array, mm/deg
        The first sample's pose (read-only), where the machine must be when a stream starts.
    """

    path: Path
    geometry: Geometry
    geometry_fingerprint: str
    report: ValidationReport
    size: int
    mtime_ns: int
    digest: str
    chunk_digests: tuple[bytes, ...]
    chunk_rows: int
    t_start: float
    t_end: float
    first_pose: np.ndarray
    _token: object = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self._token is not _TOKEN:
            raise TypeError("a CertifiedFile is made by hexview.trajectory.certify_file(geom, "
                            "path), which validates the file")

    @property
    def samples(self) -> int:
        return self.report.samples

    def check_unchanged(self) -> None:
        """Raise :class:`TrajectoryFileChangedError` when the file's size or mtime differ."""
        try:
            now = _identity(self.path)
        except OSError as exc:
            raise TrajectoryFileChangedError(f"{self.path}: cannot read the certified "
                                             f"trajectory file any more: {exc}") from None
        if now != (self.size, self.mtime_ns):
            raise TrajectoryFileChangedError(
                f"{self.path}: changed after certification (size {self.size} → {now[0]} bytes, "
                f"mtime {self.mtime_ns} → {now[1]} ns): certify it again")

    def require_feasible(self, geom: Geometry | None = None) -> CertifiedFile:
        """Return self if feasible, validated for ``geom`` (when given) and the file is
        unchanged (size and mtime), else raise.

        Raises
        ------
        InfeasibleTrajectoryError
            Or its subclass :class:`TrajectoryFileChangedError`.
        """
        self._require(geom, str(self.path))
        self.check_unchanged()
        return self

    def iter_samples(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The certified samples again, lazily: ``(t (n,), poses (n, 6))`` per chunk, each
        handed out only after its digest equals the certified one.

        Raises
        ------
        TrajectoryFileChangedError
            Before the first chunk when the size or mtime differ; before a chunk whose values
            differ; after the last one when chunks are missing or extra. Every chunk yielded
            before the error is exactly one that was validated.
        """
        self.check_unchanged()
        k = -1
        for k, ch in enumerate(iter_trajectory_chunks(self.path, self.chunk_rows)):
            t, poses = ch[0], ch[1]
            if k >= len(self.chunk_digests) or _chunk_digest(t, poses) != self.chunk_digests[k]:
                raise TrajectoryFileChangedError(
                    f"{self.path}: samples {ch[5]}..{ch[5] + len(t) - 1} differ from the "
                    "certified file (changed after certification): certify it again")
            yield t, poses
        if k + 1 != len(self.chunk_digests):
            raise TrajectoryFileChangedError(
                f"{self.path}: ends after {k + 1} of {len(self.chunk_digests)} certified chunks "
                "(changed after certification)")


def certify_file(geom: Geometry, path: str | Path, limits: ValidationLimits | None = None,
                 chunk_rows: int = STREAM_CHUNK_ROWS, progress: Progress | None = None
                 ) -> CertifiedFile:
    """Validate a trajectory file chunk by chunk and bind the verdict to the file's identity.

    One pass over the file (CSV or Parquet): every chunk is validated exactly as
    :func:`~hexview.trajectory.validate_file` does and digested (its ``t`` and poses) in the
    same pass. Memory does not depend on the file's length.

    Parameters
    ----------
    geom : Geometry
    path : str or Path
        A trajectory recording (``t``, ``cmd_x..cmd_rz``, optional ``cmd_L1..6``).
    limits : ValidationLimits, optional
    chunk_rows : int
        Samples per chunk (default 65 536: the validation of a chunk takes ~2 kB per
        sample, so this keeps the peak near 0.2 GB above the interpreter's).
    progress : callable(done, total), optional
        Called after each chunk (``total``: the row count of a Parquet file, the samples
        done so far for a CSV).

    Returns
    -------
    CertifiedFile
        Feasible or not (see :attr:`CertifiedFile.feasible`).

    Raises
    ------
    hexview.recording.RecordingError
        For a malformed file (naming the file and row).
    TrajectoryFileChangedError
        If the file changed while it was being read.
    """
    path = Path(path)
    limits = limits or ValidationLimits()
    before = _identity(path)
    total = recording_info(path)[2]
    merger = _ReportMerger(limits)
    digests: list[bytes] = []
    first_pose = None
    for rep, ch in validate_chunks(geom, iter_trajectory_chunks(path, chunk_rows), limits):
        merger.add(rep)
        digests.append(_chunk_digest(ch[0], ch[1]))
        if first_pose is None:
            first_pose = np.array(ch[1][0], dtype=float)
        if progress is not None:
            done = merger.n
            progress(done, total or done)
    if _identity(path) != before:
        raise TrajectoryFileChangedError(f"{path}: changed while it was being certified")
    report = merger.report()
    assert first_pose is not None  # iter_trajectory_chunks raises on an empty file
    first_pose.setflags(write=False)
    digest = hashlib.sha256(b"".join(digests)).hexdigest()
    return CertifiedFile(path, geom, geometry_fingerprint(geom), report, before[0], before[1],
                         digest, tuple(digests), int(chunk_rows), merger.t0, merger.t1,
                         first_pose, _TOKEN)
