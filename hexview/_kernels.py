"""Small numba helpers inlined into the compiled kernels of several modules.

Keep these stable: numba's on-disk cache of a kernel in another module is not invalidated when
only this file changes (delete ``__pycache__`` after editing them).
"""

from __future__ import annotations

import math

import numba


@numba.njit(cache=True, nogil=True, inline="always")
def rotation_zyx_deg(rx, ry, rz):  # pragma: no cover - compiled
    """Entries r00 … r22 (row-major) of R = Rz(rz)·Ry(ry)·Rx(rx), angles in degrees."""
    deg = math.pi / 180.0
    a, b, c = rx * deg, ry * deg, rz * deg
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), \
        math.sin(c)
    return (cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa,
            sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa,
            -sb, cb * sa, cb * ca)
