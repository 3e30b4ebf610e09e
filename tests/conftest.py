"""Shared fixtures."""

from __future__ import annotations

import pytest

from hexview.geometry import Geometry, build_classic_6_6


@pytest.fixture(scope="session")
def classic() -> Geometry:
    """A symmetric classic 6-6 geometry close to the bundled default."""
    return build_classic_6_6(107, 150, 10, 30, 270, 25)
