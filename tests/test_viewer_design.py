"""The Design panel in-process (a real viser server on port 0, no browser)."""

from __future__ import annotations

import time
import tomllib

import numpy as np
import pytest

from hexview.design import params_from_geometry
from hexview.geometry import geometry_from_dict, load_geometry
from hexview.limits import AXES, axis_limits
from hexview.viewer import HexapodViewer


@pytest.fixture(scope="module")
def app():
    app = HexapodViewer(port=0, hdri=False, cloud_points=2000)
    app.wait_idle(60)
    yield app
    app.stop()


def panel(app):
    return app.panels["DesignPanel"]


def _eventually(cond, timeout_s: float = 60.0) -> bool:
    """Poll ``cond`` until true or the timeout (a wait, not a timed assertion)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            return False
        time.sleep(0.05)
    return True


def test_loaded_geometry_shows_its_fit_and_the_sliders_hold_it(app):
    d = panel(app)
    assert "nearest classic 6-6 fit" in d.origin.content
    assert "residual RMS 0.0037" in d.origin.content
    fit = params_from_geometry(app.geometry)
    assert d.sliders["base_radius"].value == pytest.approx(fit.params.base_radius, abs=0.005)
    assert d.state_dict()["metrics"]["volume_mm3"] > 0


def test_edit_infeasible_undo_redo_and_save(app, tmp_path):
    d = panel(app)
    p = d.params_from_sliders()
    d.request_params(p.replace(base_radius=95.0), control="base_radius")
    app.wait_idle(60)
    g95 = app.geometry
    assert g95.base_radius == pytest.approx(95.0) and d.error is None
    lim = axis_limits(g95)
    shown = d.state_dict()["metrics"]["limits"]
    assert all(shown[a]["max"] == lim[a].max for a in AXES)
    assert f"{lim['x'].max:.4f}" in d.metrics_md.content

    # infeasible home: said in words, the last valid geometry stays
    d.request_params(p.replace(base_radius=290.0), control="base_radius")
    app.wait_idle(60)
    assert app.geometry is g95
    assert "infeasible" in d.status.content and "last valid geometry" in d.status.content
    assert "infeasible" in d.state_dict()["error"]

    # a drag of one control within the merge window is one undo step
    for r in (96.0, 97.0, 98.0):
        d.request_params(p.replace(base_radius=r), control="base_radius")
        app.wait_idle(60)
    assert app.geometry.base_radius == pytest.approx(98.0)
    edits = d.history.edits
    d._step(d.history.undo, None)
    app.wait_idle(60)
    assert d.history.edits == edits - 1
    assert app.geometry.base_radius != pytest.approx(98.0)
    d._step(d.history.redo, None)
    app.wait_idle(60)
    assert app.geometry.base_radius == pytest.approx(98.0)

    # a joint edit makes a non-parametric geometry whose fit has a residual
    d.request_joint(0, np.asarray(app.geometry.base_joints[0]) + [0.0, 0.0, 2.0])
    app.wait_idle(60)
    assert app.geometry.base_joints[0, 2] == pytest.approx(2.0)
    assert d.history.current.params is None and d.fit.max_mm > 1.0
    # the joint table follows in the coalescing metrics worker, after the apply: wait for it
    assert _eventually(lambda: tuple(d.joints[0].value)[2] == pytest.approx(2.0)), \
        d.joints[0].value

    path = d.save(tmp_path / "edited.toml")
    text = path.read_text()
    head = text.split("\n\n")[0]
    assert "Design panel" in head and "joint B1 set to" in head and "residual RMS" in head
    back = geometry_from_dict(tomllib.loads(text), source=str(path))
    np.testing.assert_allclose(back.base_joints, app.geometry.base_joints)
    assert back.name == "edited"


def test_external_load_is_an_edit_and_compare_draws_the_difference(app):
    d = panel(app)
    tall = load_geometry("assets/8hex280_fitted_tall.toml")
    d.compare.pin_current()
    before = d.history.edits
    app.set_geometry(tall)  # as the Geometry panel's Load does
    app.wait_idle(60)
    assert d.history.edits == before + 1 and d.history.current.geometry is tall
    assert d.sliders["home_z"].value == pytest.approx(297.8)
    d.compare.set_mode("difference")
    app.wait_idle(60)
    c = d.state_dict()["compare"]
    assert c["drawn"] and c["mode"] == "difference"
    assert set(c["points"]) == {"A", "B", "both"} and sum(c["points"].values()) > 1000
    assert app.panels["WorkspacePanel"].show_cloud.value is False  # hidden while comparing
    assert "A only" in d.compare.table.content and "B − A" in d.compare.table.content
    d.compare.set_mode("current")
    app.wait_idle(60)
    assert app.panels["WorkspacePanel"].show_cloud.value is True
    assert d.state_dict()["compare"]["drawn"] is False
