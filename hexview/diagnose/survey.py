"""Survey recordings: settled poses with an external pose measurement.

A survey is the external-pose channel alone; :func:`analyse_survey_arrays` is kept as the
entry point of that analysis for settled rows (see :mod:`hexview.diagnose.external`).
"""

from __future__ import annotations

import numpy as np

from hexview.diagnose.external import analyse_external
from hexview.geometry import Geometry

__all__ = ["analyse_survey_arrays"]


def analyse_survey_arrays(geom: Geometry, t: np.ndarray, ext: np.ndarray, meas: np.ndarray,
                          payload_kg: np.ndarray, com_mm: np.ndarray, margin: float = 10.0,
                          folds: int = 5, max_groups: int = 14) -> dict:
    """Diagnose one survey (the external channel of its settled rows)."""
    return analyse_external(geom, t, ext, meas, payload_kg, com_mm, margin=margin, folds=folds,
                            max_groups=max_groups)
