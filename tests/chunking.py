"""Cutting an array into chunks of given sizes, for the chunked-vs-in-memory tests."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def chunks_of(x: np.ndarray, sizes: list[int]) -> Iterator[np.ndarray]:
    """``x`` cut into consecutive chunks of ``sizes`` rows (zero allowed), the rest last."""
    k = 0
    for s in sizes:
        yield x[k:k + s]
        k += s
    if k < len(x):
        yield x[k:]
