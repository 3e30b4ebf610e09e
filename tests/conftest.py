"""Shared fixtures."""

from __future__ import annotations

import pytest

from hexview.geometry import Geometry, build_classic_6_6


@pytest.fixture(scope="session")
def classic() -> Geometry:
    """A symmetric classic 6-6 geometry close to the bundled default."""
    return build_classic_6_6(107, 150, 10, 30, 270, 25)


@pytest.fixture(scope="session")
def small_vt(classic):
    """A 1 s validated trajectory out of home and back, on ``classic`` (controller tests)."""
    from hexview.trajectory import certify, plan

    return certify(classic, plan([[0] * 6, [2.0, -1.0, 0.5, 0.3, -0.2, 0.5], [0] * 6]))
