"""Pattern generators: shapes, planes, closing, workspace fitting."""

from __future__ import annotations

import numpy as np
import pytest

from hexview import patterns as P
from hexview.constraints import min_normalized_margin
from hexview.geometry import build_classic_6_6

GEOM = build_classic_6_6(107, 150, 10, 30, 270, 25)


def test_circle_in_planes() -> None:
    c = P.circle(5.0, n=100, plane="xz", center=[1, 2, 3, 0, 0, 0])
    np.testing.assert_allclose(np.hypot(c[:, 0] - 1, c[:, 2] - 3), 5.0, atol=1e-12)
    assert np.all(c[:, 1] == 2) and np.all(c[:, 3:] == 0)
    assert np.allclose(c[0], c[-1])
    r = P.circle(2.0, plane="rx,ry")
    np.testing.assert_allclose(np.hypot(r[:, 3], r[:, 4]), 2.0)
    u = np.array([1, 1, 0, 0, 0, 0]) / np.sqrt(2)
    tilted = P.circle(1.0, plane=(u, [0, 0, 1, 0, 0, 0]))
    assert np.allclose(tilted[:, 0], tilted[:, 1])
    with pytest.raises(ValueError, match="plane"):
        P.circle(1.0, plane="xq")


@pytest.mark.parametrize(("R", "r", "d"), [(3, 1, 0.5), (5, 3, 2.0), (2.5, 1, 1.2)])
def test_epitrochoid_closes_and_has_right_extent(R, r, d) -> None:
    e = P.epitrochoid(R, r, d, n=4001)
    assert np.abs(e[0] - e[-1]).max() < 1e-12
    rad = np.hypot(e[:, 0], e[:, 1])
    assert rad.max() == pytest.approx(R + r + d, rel=1e-4)
    assert rad.min() == pytest.approx(R + r - d, rel=1e-4)
    # does not close before its period: the start point recurs only at the end
    half = P.epitrochoid(R, r, d, turns=P.curve_period(R, r) / (2 * np.pi) / 2)
    if P.curve_period(R, r) > 2 * np.pi:
        assert np.abs(half[0] - half[-1]).max() > 1e-3


def test_epicycloid_cusps_touch_fixed_circle() -> None:
    R, r = 4.0, 1.0
    e = P.epicycloid(R, r, n=8001)
    rad = np.hypot(e[:, 0], e[:, 1])
    assert rad.min() == pytest.approx(R, abs=1e-6)
    cusps = np.flatnonzero((rad[1:-1] < rad[:-2]) & (rad[1:-1] <= rad[2:]))
    assert len(cusps) == 3  # 4 cusps, one at the start/end point
    assert np.abs(e[0] - e[-1]).max() < 1e-12


def test_hypocycloid_astroid() -> None:
    R = 4.0
    h = P.hypocycloid(R, R / 4, n=2001)
    lhs = np.abs(h[:, 0]) ** (2 / 3) + np.abs(h[:, 1]) ** (2 / 3)
    np.testing.assert_allclose(lhs, R ** (2 / 3), rtol=1e-9)
    assert np.abs(h[0] - h[-1]).max() < 1e-12


def test_irrational_ratio_needs_turns() -> None:
    with pytest.raises(ValueError, match="turns"):
        P.epitrochoid(np.pi, 1.0, 0.5)
    assert P.epitrochoid(np.pi, 1.0, 0.5, turns=2).shape[1] == 6


def test_spiral_and_raster_and_line() -> None:
    s = P.spiral(1.0, 4.0, 3, n=301)
    rad = np.hypot(s[:, 0], s[:, 1])
    assert rad[0] == pytest.approx(1.0) and rad[-1] == pytest.approx(4.0)
    assert np.all(np.diff(rad) > 0)
    g = P.raster(10.0, 4.0, 5)
    assert g.shape == (10, 6)
    assert np.allclose(g[::2, 0], [-5, 5, -5, 5, -5]) and np.allclose(g[1::2, 0], [5, -5] * 2 + [5])
    assert np.allclose(g[:, 1], np.repeat(np.linspace(-2, 2, 5), 2))
    ln = P.line([0] * 6, [1, 2, 3, 4, 5, 6], n=5)
    assert np.allclose(ln[2], [0.5, 1, 1.5, 2, 2.5, 3])


def test_fit_to_workspace() -> None:
    base = P.epitrochoid(3, 1, 0.5, n=721, center=[0, 0, 2, 0, 0, 0])
    fitted, scale = P.fit_to_workspace(GEOM, base, center=[0, 0, 2, 0, 0, 0])
    assert scale > 1
    assert min_normalized_margin(GEOM, fitted).min() >= 0
    bigger = np.array([0, 0, 2, 0, 0, 0]) + 1.01 * (fitted - [0, 0, 2, 0, 0, 0])
    assert min_normalized_margin(GEOM, bigger).min() < 0
    _, s2 = P.fit_to_workspace(GEOM, base, center=[0, 0, 2, 0, 0, 0], margin=0.2)
    assert s2 < scale
    with pytest.raises(ValueError, match="centre"):
        P.fit_to_workspace(GEOM, base + [0, 0, 100, 0, 0, 0])
