"""Workspace maps: exact column sets vs brute force, exact vs grid, Monte Carlo volume,
symmetry, orientation (tilt) maps, sampling, mesh and exports."""

from __future__ import annotations

import numpy as np
import pytest

from hexview import workspace as ws
from hexview._workspace.lines import (
    EXACT,
    INNER,
    OUTER,
    column_sets,
    leg_sets,
    line_sets,
    margins_at,
)
from hexview._workspace.voxels import nearest_sample_values, voxel_samples
from hexview.constraints import feasible, min_normalized_margin
from hexview.export import colors_from_values, export_cloud, export_mesh
from hexview.geometry import build_classic_6_6
from hexview.limits import axis_limits


@pytest.fixture(scope="module")
def geom():
    return build_classic_6_6(107, 150, 10, 30, 270, 25)


@pytest.fixture(scope="module")
def tilted(geom):
    """Non-vertical base axes and moving platform axes: the general cone path."""
    return geom.replace(base_axes=np.tile([0.1, 0.05, 1.0], (6, 1)),
                        platform_axes=np.tile([0.05, -0.1, 1.0], (6, 1)))


@pytest.fixture(scope="module")
def splayed(geom):
    """Base axes splayed 45° outwards, θ = 50°: tilted cones whose nappes reach below u = 0."""
    b = geom.base_joints[:, :2] / np.linalg.norm(geom.base_joints[:, :2], axis=1)[:, None]
    axes = np.c_[b * np.sin(np.radians(45.0)), np.full(6, np.cos(np.radians(45.0)))]
    return geom.replace(base_axes=axes, max_inclination=50.0)


@pytest.fixture(scope="module")
def mount_tilt(geom):
    """Each joint's mount axis (base and moving platform) tilted 10° from +z towards its leg's
    home direction, θ = 15°: tilted cones that are active (the volume is a third of θ = 89°'s)."""
    return _mount_tilt(geom, 10.0, 15.0)


def _mount_tilt(geom, tilt_deg, theta_deg):
    leg = np.array([0.0, 0.0, geom.home_z]) + geom.platform_joints - geom.base_joints
    h = leg * [1.0, 1.0, 0.0]
    h /= np.linalg.norm(h, axis=1)[:, None]
    t = np.radians(tilt_deg)
    axes = np.cos(t) * np.array([0.0, 0.0, 1.0]) + np.sin(t) * h
    return geom.replace(base_axes=axes, platform_axes=axes, max_inclination=theta_deg)


def _inside(t, lo, hi, n):
    hit = np.zeros((len(lo), len(t)), dtype=bool)
    for k in range(lo.shape[1]):
        hit |= (t >= lo[:, k:k + 1]) & (t <= hi[:, k:k + 1]) & (k < n[:, None])
    return hit


@pytest.mark.parametrize("which", ["geom", "tilted", "splayed", "mount_tilt"])
@pytest.mark.parametrize("direction", [(0, 0, 1), (1, 0, 0), (0, 1, 0), (0.3, 0.4, 0.866)])
def test_line_sets_match_pointwise_feasibility(request, which, direction):
    g = request.getfixturevalue(which)
    ori = (2.0, 1.0, 5.0) if which == "geom" else (0.5, 0.0, 1.0)
    rng = np.random.default_rng(3)
    origins = np.c_[rng.uniform(-50, 50, (150, 2)), rng.uniform(-15, 15, 150)]
    e = np.asarray(direction, float) / np.linalg.norm(direction)
    t = np.linspace(-110, 110, 2201)
    pts = origins[:, None, :] + t[:, None] * e
    poses = np.concatenate([pts, np.broadcast_to(np.array(ori), pts.shape)], -1)
    truth = feasible(g, poses)
    sets = leg_sets(g, ori)
    lo, hi, n = line_sets(sets, origins, e)
    assert truth.sum() > 100
    assert np.array_equal(_inside(t, lo, hi, n), truth)
    # the tube bounds nest around the exact set
    assert not (_inside(t, *line_sets(sets, origins, e, 2.0, INNER)) & ~truth).any()
    assert not (truth & ~_inside(t, *line_sets(sets, origins, e, 2.0, OUTER))).any()


def test_exact_volume_matches_monte_carlo_and_bounds(geom):
    m = ws.translational_workspace(geom, step=1.0, max_points=1000)
    box = ws.bounding_box(geom)
    rng = np.random.default_rng(0)
    n = 1_000_000
    p = rng.uniform(box[:, 0], box[:, 1], (n, 3))
    frac = feasible(geom, np.c_[p, np.zeros((n, 3))]).mean()
    v_box = np.prod(box[:, 1] - box[:, 0])
    mc, se = frac * v_box, np.sqrt(frac * (1 - frac) / n) * v_box
    assert abs(m.volume_mm3 - mc) < max(4 * se, 0.01 * mc)
    lo, hi = m.volume_bounds_mm3
    assert lo <= m.volume_mm3 <= hi
    assert lo <= mc + 4 * se and mc - 4 * se <= hi
    assert m.volume_error_mm3 == pytest.approx(max(m.volume_mm3 - lo, hi - m.volume_mm3))


def test_exact_agrees_with_grid_as_step_shrinks(geom):
    ori = (1.0, -2.0, 8.0)
    exact = ws.translational_workspace(geom, ori, step=0.5, max_points=10).volume_mm3
    errs = [abs(ws.translational_workspace(geom, ori, step=s, method="grid",
                                           max_points=10).volume_mm3 - exact) / exact
            for s in (4.0, 2.0, 1.0)]
    assert errs[-1] < 0.01
    assert errs[-1] < errs[0]


def test_exact_grid_points_equal_grid_method(geom):
    ori = (0.0, 0.0, 10.0)
    a = ws.translational_workspace(geom, ori, step=2.0, max_points=None)
    b = ws.translational_workspace(geom, ori, step=2.0, method="grid", max_points=None)
    assert a.n_grid_points == len(a.points)
    key = lambda p: set(map(tuple, np.round(p / 2.0).astype(int)))  # noqa: E731
    sa, sb = key(a.points), key(b.points)
    # only points within rounding of the boundary may differ
    assert len(sa ^ sb) <= 1e-4 * len(sb)
    assert b.volume_mm3 == pytest.approx(a.volume_mm3, rel=0.03)


def test_paper_loop_classifies_like_grid(geom):
    a = ws.paper_grid_workspace(geom, step=3.0, bounds="box")
    b = ws.translational_workspace(geom, step=3.0, method="grid", max_points=None)
    assert a.n_grid_points == b.n_grid_points
    assert np.array_equal(np.sort(a.points, axis=0), np.sort(b.points, axis=0))


def test_mirror_symmetry(geom):
    # classic layout with pattern rotation 30°: symmetric under x -> -x, which maps rz -> -rz
    a = ws.translational_workspace(geom, (0, 0, 12.0), step=1.0, max_points=10)
    b = ws.translational_workspace(geom, (0, 0, -12.0), step=1.0, max_points=10)
    assert a.volume_mm3 == pytest.approx(b.volume_mm3, rel=1e-9)
    assert a.extent["x"][0] == pytest.approx(-b.extent["x"][1], abs=1e-6)
    home = ws.translational_workspace(geom, step=1.0, max_points=10)
    assert home.extent["x"][0] == pytest.approx(-home.extent["x"][1], abs=1e-6)
    # 3-fold symmetry: points rotated by 120° about z stay feasible
    pts = ws.sample_uniform(geom, n=2000, seed=1)
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    rot = pts @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    assert feasible(geom, np.c_[rot, np.zeros((len(rot), 3))]).mean() > 0.995


def test_extent_matches_axis_limits_through_home(geom):
    m = ws.translational_workspace(geom, step=0.5, max_points=10)
    lim = axis_limits(geom, axes=("x", "y", "z"))
    for a in "xyz":
        # the extent is over the whole workspace, so it reaches at least the single-axis limits
        assert m.extent[a][0] <= lim[a].min + 1e-6
        assert m.extent[a][1] >= lim[a].max - 1e-6


def test_sample_uniform_is_feasible_and_uniform(geom):
    pts = ws.sample_uniform(geom, (1.0, 1.0, 5.0), n=20_000, seed=2)
    assert pts.shape == (20_000, 3)
    assert feasible(geom, np.c_[pts, np.tile([1.0, 1.0, 5.0], (len(pts), 1))]).all()
    # uniform: the fraction below z = 0 matches the exact volume fraction from column sets
    box = ws.bounding_box(geom, (1.0, 1.0, 5.0))
    cols = ws._columns(ws._cell_centres(*box[0], 0.5), ws._cell_centres(*box[1], 0.5))
    lo, hi, n = line_sets(leg_sets(geom, (1.0, 1.0, 5.0)), cols)
    assert n.max() == 1
    seg = np.where(n > 0, hi[:, 0] - lo[:, 0], 0.0)
    below = np.where(n > 0, np.clip(np.minimum(hi[:, 0], 0.0) - lo[:, 0], 0.0, None), 0.0)
    frac = below.sum() / seg.sum()
    sigma = np.sqrt(frac * (1 - frac) / len(pts))
    assert abs((pts[:, 2] < 0).mean() - frac) < 4 * sigma
    assert abs((pts[:, 0] < 0).mean() - 0.5) > 4 * sigma  # not trivially symmetric here


def test_live_cloud(geom):
    cloud = ws.live_cloud(geom, (3.0, -2.0, 15.0), n_points=5000)
    assert cloud.points.shape == (5000, 3) and cloud.value_name == "margin"
    poses = np.c_[cloud.points, np.tile([3.0, -2.0, 15.0], (5000, 1))]
    np.testing.assert_allclose(cloud.values, min_normalized_margin(geom, poses), atol=1e-12)
    assert (cloud.values >= 0).all()
    exact = ws.translational_workspace(geom, (3.0, -2.0, 15.0), step=0.5, max_points=10)
    assert cloud.volume_mm3 == pytest.approx(exact.volume_mm3, rel=0.01)
    tilt = ws.live_cloud(geom, n_points=3000, color_by="tilt", tilt_samples=300)
    assert tilt.value_name == "tilt" and np.isfinite(tilt.values).all()


def test_tilt_region_matches_axis_limits(geom):
    reg = ws.tilt_region(geom, (0, 0, 0), n_dirs=4)
    lim = axis_limits(geom, axes=("rx", "ry"))
    # rays along +rx, +ry, -rx, -ry are the rotational axis limits
    expect = [lim["rx"].max, lim["ry"].max, -lim["rx"].min, -lim["ry"].min]
    np.testing.assert_allclose(reg.limits_deg, expect, atol=2e-3)
    assert reg.feasible_origin and reg.area_deg2 > 0


def test_max_tilt_is_min_over_directions_and_shrinks_near_boundary(geom):
    pts = np.array([[0, 0, 0], [0, 0, 20.0], [40.0, 0, 0]])
    mt = ws.max_tilt(geom, pts, n_dirs=16)
    assert mt[0] > mt[1] and mt[0] > mt[2] > 0
    reg = ws.tilt_region(geom, (0, 0, 0), n_dirs=16, tol=0.01, coarse=1.0)
    assert mt[0] == pytest.approx(reg.limits_deg.min(), abs=1e-9)
    outside = ws.max_tilt(geom, np.array([[0, 0, 100.0]]))
    assert np.isnan(outside[0])


def test_downsample_keeps_shape(geom):
    m = ws.translational_workspace(geom, step=2.0, max_points=None)
    sub = ws.downsample(m.points, 3000, seed=0)
    assert sub.shape == (3000, 3)
    assert {tuple(p) for p in sub} <= {tuple(p) for p in m.points}
    for a in range(3):  # extremes are reached to within a few grid steps
        assert sub[:, a].max() >= m.points[:, a].max() - 8.0
        assert sub[:, a].min() <= m.points[:, a].min() + 8.0
    assert np.array_equal(sub, ws.downsample(m.points, 3000, seed=0))


def test_boundary_mesh_watertight_and_volume(geom, tmp_path):
    import trimesh

    mesh = ws.boundary_mesh(geom, step=3.0)
    assert mesh.is_watertight and mesh.is_winding_consistent
    exact = ws.translational_workspace(geom, step=1.0, max_points=10).volume_mm3
    assert mesh.volume == pytest.approx(exact, rel=0.01)
    for suffix in ("glb", "stl", "ply"):
        back = trimesh.load(export_mesh(tmp_path / f"m.{suffix}", mesh), force="mesh")
        assert back.is_watertight
        assert back.volume == pytest.approx(mesh.volume, rel=1e-4)


def test_cloud_exports_round_trip(geom, tmp_path):
    import trimesh

    cloud = ws.live_cloud(geom, n_points=500)
    for suffix in ("ply", "csv", "npz"):
        export_cloud(tmp_path / f"c.{suffix}", cloud.points, cloud.values)
    ply = trimesh.load(tmp_path / "c.ply")
    np.testing.assert_allclose(ply.vertices, cloud.points, atol=1e-4)
    np.testing.assert_array_equal(ply.colors, colors_from_values(cloud.values))
    csv = np.loadtxt(tmp_path / "c.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv[:, :3], cloud.points, atol=1e-5)
    npz = np.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(npz["values"], cloud.values)
    with pytest.raises(ValueError, match="unknown point-cloud format"):
        export_cloud(tmp_path / "c.obj", cloud.points)


def test_empty_workspace_orientation(geom):
    m = ws.translational_workspace(geom, (0, 0, 80.0), step=1.0)
    assert m.volume_mm3 == 0.0 and len(m.points) == 0


def test_cli_json(tmp_path, capsys):
    import json

    from hexview.cli import main
    from hexview.geometry import save_geometry

    path = save_geometry(build_classic_6_6(107, 150, 10, 30, 270, 25), tmp_path / "g.toml")
    out = tmp_path / "w.ply"
    assert main(["workspace", "--geometry", str(path), "--step", "1", "--json",
                 "--out", str(out), "--max-points", "500"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["volume_mm3"] > 0 and res["points"] == 500 and res["seconds"] > 0
    assert out.exists()
    assert main(["workspace", "--geometry", str(path), "--step", "-1"]) == 2
    assert "--step must be positive" in capsys.readouterr().err


# -- fast paths -----------------------------------------------------------------------------
def _lengths(lo, hi, n):
    return ws._lengths(lo, hi, n)


@pytest.mark.parametrize("which", ["geom", "tilted", "splayed", "far", "mount_tilt"])
@pytest.mark.parametrize("mode", [EXACT, INNER, OUTER])
def test_vertical_fast_path_matches_general_kernel(request, geom, which, mode):
    if which == "far":  # all base axes 62° from +z towards +y: +z outside the cones
        g = geom.replace(base_axes=np.tile([0.0, np.sin(np.radians(62)),
                                            np.cos(np.radians(62))], (6, 1)),
                         max_inclination=70.0)
    else:
        g = request.getfixturevalue(which)
    ori = (2.0, -1.0, 7.0) if which in ("geom", "tilted") else (1.0, 0.0, 2.0)
    if which == "mount_tilt":
        ori = (0.5, 0.0, 1.0)
    sets = leg_sets(g, ori)
    assert sets.vertical == (which == "geom")
    assert sets.vertical_cosines(0.7, mode) is not None  # tilted axes: the quadratic path
    rng = np.random.default_rng(5)
    origins = np.c_[rng.uniform(-70, 70, (4000, 2)), rng.uniform(-5, 5, 4000)]
    lo, hi, n = line_sets(sets, origins, pad=0.7, mode=mode)
    glo, ghi, gn = line_sets(sets, origins, pad=0.7, mode=mode, fast=False)
    assert n.sum() > 100
    assert np.array_equal(n, gn)
    k = lo.shape[1]
    assert k == 1 or gn.max() > 1  # wide arrays only when the general kernel found 2 pieces
    valid = np.arange(k)[None, :] < n[:, None]
    np.testing.assert_allclose(lo[valid], glo[:, :k][valid], atol=1e-9)
    np.testing.assert_allclose(hi[valid], ghi[:, :k][valid], atol=1e-9)
    # and pointwise against the constraints themselves
    t = np.linspace(-60, 60, 241)
    sub = origins[:300]
    pts = sub[:, None, :] + t[:, None] * np.array([0.0, 0.0, 1.0])
    if mode == EXACT:
        truth = feasible(g, np.concatenate([pts, np.broadcast_to(np.array(ori), pts.shape)], -1))
        assert truth.sum() > 100
        assert np.array_equal(_inside(t, lo[:300], hi[:300], n[:300]), truth)


def test_vertical_fast_path_declines_outside_its_conditions(geom):
    wide = geom.replace(max_inclination=95.0)
    assert leg_sets(wide).vertical_cosines() is None
    assert leg_sets(geom).vertical_cosines() is not None
    # a tilted axis (nearly) along the cone surface: degenerate quadratic
    edge = geom.replace(base_axes=np.tile([0.0, np.sin(np.radians(30)), np.cos(np.radians(30))],
                                          (6, 1)))
    assert leg_sets(edge).vertical_cosines() is None
    cs = column_sets(leg_sets(edge), np.zeros((3, 2)), pad=0.3)  # the general kernel instead
    assert cs.lo.shape[1] > 1


@pytest.mark.parametrize("which", ["geom", "tilted", "splayed", "mount_tilt"])
def test_fused_column_sets_match_line_sets(request, which):
    g = request.getfixturevalue(which)
    sets = leg_sets(g, (1.0, 0.5, -4.0))
    rng = np.random.default_rng(6)
    xy = rng.uniform(-70, 70, (3000, 2))
    cs = column_sets(sets, xy, pad=0.4)
    o = np.c_[xy, np.zeros(len(xy))]
    general = column_sets(sets, xy, pad=0.4, fast=False)
    for got, mode in ((cs.length, EXACT), (cs.length_inner, INNER), (cs.length_outer, OUTER)):
        ref = _lengths(*line_sets(sets, o, pad=0.4, mode=mode, fast=False))
        np.testing.assert_allclose(got, ref, atol=1e-9)
    np.testing.assert_allclose(general.length_outer, cs.length_outer, atol=1e-9)
    assert (cs.length_inner <= cs.length + 1e-12).all()
    assert (cs.length <= cs.length_outer + 1e-12).all()
    plain = column_sets(sets, xy)
    assert plain.length_inner is None and np.array_equal(plain.length, cs.length)


@pytest.mark.parametrize("which", ["geom", "tilted", "splayed", "mount_tilt"])
def test_extent_branch_and_bound_equals_every_line(request, which):
    g = request.getfixturevalue(which)
    ori = (1.0, -2.0, 8.0) if which == "geom" else (0.5, 0.0, 1.0)
    sets = leg_sets(g, ori)
    box = ws.bounding_box(g, ori)
    step = 1.0
    for axis in (0, 1):
        others = [a for a in range(3) if a != axis]
        u = ws._cell_centres(*box[others[0]], step)
        v = ws._cell_centres(*box[others[1]], step)
        gu, gv = np.meshgrid(u, v, indexing="ij")
        o = np.zeros((gu.size, 3))
        o[:, others[0]], o[:, others[1]] = gu.ravel(), gv.ravel()
        e = np.eye(3)[axis]
        lo, hi, n = line_sets(sets, o, direction=e)
        hit = n > 0
        top = hi[np.arange(len(n)), np.maximum(n - 1, 0)]
        full = (lo[hit, 0].min(), top[hit].max())
        assert ws._extent_along(sets, box, axis, step) == pytest.approx(full, abs=1e-12)


def test_optional_bound_and_extents(geom):
    ori = (1.0, -2.0, 8.0)
    full = ws.translational_workspace(geom, ori, step=1.0, max_points=10)
    fast = ws.translational_workspace(geom, ori, step=1.0, max_points=10, error_bound=False,
                                      exact_extents=False)
    assert fast.volume_mm3 == full.volume_mm3 and fast.n_grid_points == full.n_grid_points
    assert fast.volume_error_mm3 is None and fast.volume_bounds_mm3 is None
    assert fast.to_json()["volume_error_mm3"] is None
    assert fast.extent["z"] == full.extent["z"]
    for a in "xy":  # column extents (cell edges of the outermost non-empty columns): ~ a cell
        np.testing.assert_allclose(fast.extent[a], full.extent[a], atol=1.0)
    assert full.info["error_bound"] and not fast.info["exact_extents"]


def test_general_cone_exact_volume_matches_monte_carlo(tilted):
    ori = (0.5, 0.0, 1.0)
    m = ws.translational_workspace(tilted, ori, step=1.0, max_points=10)
    box = ws.bounding_box(tilted, ori)
    rng = np.random.default_rng(8)
    n = 400_000
    p = rng.uniform(box[:, 0], box[:, 1], (n, 3))
    frac = feasible(tilted, np.c_[p, np.tile(ori, (n, 1))]).mean()
    v_box = np.prod(box[:, 1] - box[:, 0])
    mc, se = frac * v_box, np.sqrt(frac * (1 - frac) / n) * v_box
    assert abs(m.volume_mm3 - mc) < max(4 * se, 0.01 * mc)
    lo, hi = m.volume_bounds_mm3
    assert lo <= m.volume_mm3 <= hi


@pytest.mark.parametrize("ori", [(0.0, 0.0, 0.0), (3.0, -2.0, 15.0)])
def test_stratified_columns_feasible_uniform_and_volume(geom, ori):
    pts, vol = ws.sample_columns_stratified(geom, ori, n=40_000, seed=4)
    assert pts.shape == (40_000, 3)
    assert feasible(geom, np.c_[pts, np.tile(ori, (len(pts), 1))]).all()
    exact = ws.translational_workspace(geom, ori, step=0.5, max_points=10)
    assert vol == pytest.approx(exact.volume_mm3, rel=0.005)
    # uniform in volume: fractions of points in half-spaces match the exact column volumes
    box = ws.bounding_box(geom, ori)
    cols = ws._columns(ws._cell_centres(*box[0], 0.5), ws._cell_centres(*box[1], 0.5))
    cs = column_sets(leg_sets(geom, ori), cols)
    seg = cs.length
    below = np.where(cs.count > 0, np.clip(np.minimum(cs.hi[:, 0], 0.0) - cs.lo[:, 0], 0, None),
                     0.0)
    frac_z = below.sum() / seg.sum()
    frac_x = seg[cols[:, 0] < 0].sum() / seg.sum()
    tol = 4 * np.sqrt(0.25 / len(pts))  # points are correlated within a column: be generous
    assert abs((pts[:, 2] < 0).mean() - frac_z) < tol
    assert abs((pts[:, 0] < 0).mean() - frac_x) < tol


def test_live_cloud_any_orientation_and_margin_kernel(geom, tilted):
    for ori in [(0.0, 0.0, 0.0), (-4.0, 3.0, -8.0), (2.0, 2.0, -20.0)]:
        cloud = ws.live_cloud(geom, ori, n_points=20_000, seed=1)
        assert cloud.points.shape == (20_000, 3) and cloud.orientation == ori
        poses = np.c_[cloud.points, np.tile(ori, (len(cloud.points), 1))]
        np.testing.assert_allclose(cloud.values, min_normalized_margin(geom, poses), atol=1e-12)
        assert cloud.seconds > 0
    # two cones per leg (moving platform axes): the fused single-acos margin still agrees
    rng = np.random.default_rng(2)
    pts = rng.uniform(-30, 30, (5000, 3))
    ori = (0.5, 0.0, 1.0)
    np.testing.assert_allclose(
        margins_at(leg_sets(tilted, ori), pts, tilted.stroke),
        min_normalized_margin(tilted, np.c_[pts, np.tile(ori, (len(pts), 1))]), atol=1e-12)
    empty = ws.live_cloud(geom, (0.0, 0.0, 80.0), n_points=1000)
    assert empty.points.shape == (0, 3) and empty.volume_mm3 == 0.0


def test_voxel_nearest_samples_match_kdtree(geom):
    from scipy.spatial import cKDTree

    pts, vol = ws.sample_columns_stratified(geom, n=30_000, seed=3)
    vs = voxel_samples(pts, 800, volume=vol, seed=0)
    assert abs(len(vs.index) - 800) <= 0.05 * 800
    assert len(np.unique(vs.index)) == len(vs.index)
    sub = pts[vs.index]
    values = np.arange(len(sub), dtype=float)
    got = nearest_sample_values(pts, vs, values)
    _, idx = cKDTree(sub).query(pts)
    agree = got == values[idx]
    assert agree.mean() > 0.999
    # where they differ, the voxel pick is a near tie
    d_got = np.linalg.norm(pts - sub[got.astype(int)], axis=1)
    d_best = np.linalg.norm(pts - sub[idx], axis=1)
    assert (d_got <= d_best * 1.5 + 1e-12).all()


def test_tilt_colours_are_exact_at_the_samples(geom):
    cloud = ws.live_cloud(geom, n_points=6000, color_by="tilt", tilt_samples=200, seed=2)
    vs = voxel_samples(cloud.points, 200, volume=cloud.volume_mm3, seed=2)
    exact = ws.max_tilt(geom, cloud.points[vs.index])
    np.testing.assert_array_equal(cloud.values[vs.index], exact)
    assert np.isfinite(cloud.values).all() and (cloud.values >= 0).all()


@pytest.mark.parametrize("which", ["geom", "tilted", "splayed", "far", "mount_tilt"])
@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("mode", [EXACT, INNER, OUTER])
def test_axis_line_fast_path_matches_general_kernel(request, geom, which, axis, mode):
    """x / y lines (the extent lines) on the closed-form piecewise kernel."""
    if which == "far":
        g = geom.replace(base_axes=np.tile([0.0, np.sin(np.radians(62)),
                                            np.cos(np.radians(62))], (6, 1)),
                         max_inclination=70.0)
    else:
        g = request.getfixturevalue(which)
    ori = (1.0, -0.5, 3.0)
    sets = leg_sets(g, ori)
    assert sets.fast_params(0.7, mode, axis) is not None
    rng = np.random.default_rng(11)
    box = ws.bounding_box(g, ori)
    origins = rng.uniform(box[:, 0], box[:, 1], (4000, 3))  # lines through the box
    e = np.eye(3)[axis]
    lo, hi, n = line_sets(sets, origins, direction=e, pad=0.7, mode=mode)
    glo, ghi, gn = line_sets(sets, origins, direction=e, pad=0.7, mode=mode, fast=False)
    assert (n > 0).sum() > 100
    assert np.array_equal(n, gn)
    valid = np.arange(lo.shape[1])[None, :] < n[:, None]
    np.testing.assert_allclose(lo[valid], glo[valid], atol=1e-9)
    np.testing.assert_allclose(hi[valid], ghi[valid], atol=1e-9)


@pytest.mark.parametrize("which", ["splayed", "mount_tilt"])
def test_tilted_axes_volume_matches_monte_carlo(request, which):
    """Home orientation, Δ = 0.5 (the CLI default case): within 1 % of Monte Carlo, the bound
    holds, and the capped points (from the map's own cells) are feasible."""
    g = request.getfixturevalue(which)
    m = ws.translational_workspace(g, step=0.5, max_points=3000)
    box = ws.bounding_box(g)
    rng = np.random.default_rng(12)
    n = 1_000_000
    p = rng.uniform(box[:, 0], box[:, 1], (n, 3))
    frac = feasible(g, np.c_[p, np.zeros((n, 3))]).mean()
    v_box = np.prod(box[:, 1] - box[:, 0])
    mc, se = frac * v_box, np.sqrt(frac * (1 - frac) / n) * v_box
    assert abs(m.volume_mm3 - mc) < max(4 * se, 0.01 * mc)
    lo, hi = m.volume_bounds_mm3
    assert lo <= m.volume_mm3 <= hi
    assert lo <= mc + 4 * se and mc - 4 * se <= hi
    assert len(m.points) == 3000 and m.n_grid_points > 3000
    assert feasible(g, np.c_[m.points, np.zeros((3000, 3))]).all()
    # the capped points are uniform: their z < 0 fraction matches the columns'
    frac_below = (m.points[:, 2] < 0).mean()
    ref = ws.sample_uniform(g, n=20_000, seed=3)
    assert abs(frac_below - (ref[:, 2] < 0).mean()) < 0.04


def test_benchmark_geometries_load():
    """The benchmark's geometry files: valid, and the joint-mount tilts are what they say."""
    from pathlib import Path

    from hexview.geometry import load_geometry

    folder = Path(__file__).resolve().parents[1] / "benchmarks" / "geometries"
    files = sorted(folder.glob("*.toml"))
    assert len(files) >= 5
    for f in files:
        g = load_geometry(f)
        assert ws.translational_workspace(g, step=4.0, max_points=10).volume_mm3 > 0
    g = load_geometry(folder / "joint_mount_tilt_10_theta15.toml")
    leg = np.array([0.0, 0.0, g.home_z]) + g.platform_joints - g.base_joints
    tilt = np.degrees(np.arccos(g.base_axes[:, 2]))
    np.testing.assert_allclose(tilt, 10.0, atol=1e-9)
    np.testing.assert_allclose(g.platform_axes, g.base_axes)
    # towards the leg's home direction: axis, +z and the leg are coplanar
    np.testing.assert_allclose(np.cross(g.base_axes, leg)[:, 2], 0.0, atol=1e-9)


@pytest.mark.parametrize("which", ["geom", "splayed", "mount_tilt"])
def test_map_extents_seeded_from_columns_equal_every_line(request, which):
    """The map seeds the x/y branch and bound from its columns: still exact along every line."""
    g = request.getfixturevalue(which)
    ori = (0.5, 0.0, 1.0)
    m = ws.translational_workspace(g, ori, step=1.0, max_points=10)
    sets = leg_sets(g, ori)
    box = ws.bounding_box(g, ori)
    for axis, name in ((0, "x"), (1, "y")):
        others = [a for a in range(3) if a != axis]
        gu, gv = np.meshgrid(ws._cell_centres(*box[others[0]], 1.0),
                             ws._cell_centres(*box[others[1]], 1.0), indexing="ij")
        o = np.zeros((gu.size, 3))
        o[:, others[0]], o[:, others[1]] = gu.ravel(), gv.ravel()
        lo, hi, n = line_sets(sets, o, direction=np.eye(3)[axis])
        hit = n > 0
        top = hi[np.arange(len(n)), np.maximum(n - 1, 0)]
        assert m.extent[name] == pytest.approx((lo[hit, 0].min(), top[hit].max()), abs=1e-12)
