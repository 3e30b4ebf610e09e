"""End-to-end: the workspace view, the colour legend, the path in front of the cloud, the
projections and the report screenshot, from headless chromium (one viewer process, one page).

3D pictures come from the viewer's own *Save screenshot* (viser ``get_render`` of the tab's
camera, without the GUI panel over it); the cloud's pixels are the pixels that change when the
cloud is switched off, everything else held still.

With ``HEXVIEW_DOCS_IMG=1`` the pictures are also copied to ``docs/img/`` (what docs/viewer.md
shows): ``HEXVIEW_DOCS_IMG=1 python -m pytest tests/test_viewer_view_browser.py``.
"""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from browser_support import (
    REPO,
    BrowserSession,
    ViewerProcess,
    click_button,
    require_browser,
    set_number_box,
    wait_until,
)

pytestmark = pytest.mark.browser

DOCS_IMG = REPO / "docs" / "img"


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    require_browser()
    args = ["--no-hdri", "--points", "20000"]
    with ViewerProcess(args, tmp_path_factory.mktemp("view_ws")) as vp:
        yield vp


@pytest.fixture(scope="module")
def page(viewer):
    # a smaller canvas than the other browser tests: every picture here is a get_render of
    # the whole canvas, and SwiftShader's time goes with the pixel count
    with BrowserSession(viewport={"width": 960, "height": 540}) as session:
        pg = session.open(viewer.url, wait_client=lambda: viewer.state().get("clients", 0))
        wait_until(lambda: viewer.state()["workspace"]["points"], 60, "the first cloud")
        yield pg


def _shot(page, viewer, button: str = "Save screenshot (PNG)") -> np.ndarray:
    """Click a screenshot button; return the saved picture as (H, W, 3) int16."""
    from PIL import Image

    n = len(viewer.state()["saved"])
    page.mouse.move(5, 530)  # park the mouse off the scene (hover outlines)
    click_button(page, button)
    saved = wait_until(lambda: len(s := viewer.state()["saved"]) > n and s, 60, button)
    return np.asarray(Image.open(saved[-1]).convert("RGB")).astype(np.int16)


def _mask(a: np.ndarray, b: np.ndarray, threshold: int = 30) -> np.ndarray:
    return np.abs(a - b).sum(axis=-1) > threshold


def _checkbox(page, label: str, on: bool) -> None:
    box = page.get_by_label(label, exact=True)
    box.scroll_into_view_if_needed()
    if box.is_checked() != on:
        box.click()


def _dropdown(page, label: str, value: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=re.compile(f"^{re.escape(value)}$")).click()


def _keep(name: str, img: np.ndarray | Path) -> None:
    if not os.environ.get("HEXVIEW_DOCS_IMG"):
        return
    DOCS_IMG.mkdir(parents=True, exist_ok=True)
    if isinstance(img, Path):
        shutil.copyfile(img, DOCS_IMG / name)
        return
    from PIL import Image

    Image.fromarray(np.asarray(img, np.uint8)).save(DOCS_IMG / name)


def test_workspace_view_legend_and_path(page, viewer):
    st = viewer.state()
    cam0 = st["view"]["cameras"][0]
    assert st["view"]["mode"] == "machine"

    # -- the workspace view moves this tab's camera, machine drawn as outlines --------------
    click_button(page, "Workspace view")
    st = wait_until(lambda: (s := viewer.state())["view"]["mode"] == "workspace"
                    and s["view"]["cameras"][0]["position"] != cam0["position"] and s, 20,
                    "the workspace view")
    cam1 = st["view"]["cameras"][0]
    assert st["view"]["machine"] == "outline"
    look = np.array(cam1["look_at"])
    assert np.linalg.norm(np.array(cam1["position"]) - look) < 0.8 * np.linalg.norm(
        np.array(cam0["position"]) - np.array(cam0["look_at"]))
    time.sleep(0.5)
    full = _shot(page, viewer)                    # cloud + outlined machine
    _checkbox(page, "show cloud", False)
    wait_until(lambda: not viewer.state()["view"]["cloud_shown"], 20, "the cloud hidden")
    time.sleep(0.5)
    no_cloud = _shot(page, viewer)                # outlined machine only
    _dropdown(page, "machine", "hidden")
    wait_until(lambda: viewer.state()["view"]["machine"] == "hidden", 10, "machine hidden")
    time.sleep(0.5)
    empty = _shot(page, viewer)                   # frames, grid and scale box only
    _checkbox(page, "show cloud", True)
    wait_until(lambda: viewer.state()["view"]["cloud_shown"], 20, "the cloud shown")
    time.sleep(0.5)
    cloud_only = _shot(page, viewer)              # the cloud with no machine at all

    # The cloud's pixels: where it changes the picture of the empty scene. A cloud pixel is
    # unoccluded when the outlined machine leaves it as it is without any machine (a
    # translucent plate in front changes it). Measured once by hand for the solid machine in
    # the same camera: 13 % unchanged, so this fails without the outline style.
    silhouette = _mask(cloud_only, empty)
    unchanged = ~_mask(full, cloud_only)
    coverage = silhouette.mean()
    unoccluded = (silhouette & unchanged).sum() / max(silhouette.sum(), 1)
    print(f"cloud covers {coverage:.1%} of the canvas, {unoccluded:.1%} of it unoccluded")
    assert coverage >= 0.25, f"the cloud covers {coverage:.1%} of the canvas"
    assert unoccluded >= 0.30, f"only {unoccluded:.1%} of the cloud is not occluded"
    assert _mask(full, no_cloud)[silhouette].mean() > 0.9  # and it shows in the full picture
    _dropdown(page, "machine", "outline")
    wait_until(lambda: viewer.state()["view"]["machine"] == "outline", 10, "outline")

    # -- the legend: an image in the panel, and its text names the units -----------------
    widths = [im.evaluate("e => e.naturalWidth") for im in page.locator("img").all()]
    assert 300 in widths, widths  # the legend image (300 px wide)
    assert "unit **mm**" in viewer.state()["view"]["legend"]
    shown = page.get_by_text(re.compile(r"colour = distance to the nearest limit, unit mm"))
    assert shown.first.is_visible()
    assert re.search(r"deg \(inclination\)", shown.first.inner_text())

    # -- after Plan, the path shows in front of the cloud --------------------------------
    click_button(page, "Add waypoint")
    wait_until(lambda: viewer.state()["trajectory"]["waypoints"] == 1, 15, "waypoint 1")
    for axis, value in (("x", 20), ("y", 15), ("z", 8)):
        set_number_box(page, axis, value)
    wait_until(lambda: viewer.state()["drawn_pose"][:3] == [20.0, 15.0, 8.0], 15, "pose")
    click_button(page, "Add waypoint")
    set_number_box(page, "x", -20)
    set_number_box(page, "z", -8)
    wait_until(lambda: viewer.state()["drawn_pose"][:3] == [-20.0, 15.0, -8.0], 15, "pose")
    click_button(page, "Add waypoint")
    wait_until(lambda: viewer.state()["trajectory"]["waypoints"] == 3, 15, "waypoint 3")
    click_button(page, "Plan")
    wait_until(lambda: (s := viewer.state())["trajectory"]["planned"]
               and not s["trajectory"]["planning"] and s["view"]["cut_points"] > 0, 40,
               "the plan and the cut-away cloud")
    time.sleep(0.5)
    with_path = _shot(page, viewer)
    _checkbox(page, "show path", False)
    wait_until(lambda: not viewer.state()["view"]["path_shown"], 20, "the path hidden")
    time.sleep(0.5)
    without_path = _shot(page, viewer)
    path_px = int(_mask(with_path, without_path).sum())
    print(f"path pixels: {path_px}")
    assert path_px > 500, f"{path_px} path pixels"
    _checkbox(page, "show path", True)
    _keep("viewer-workspace-view.png", full)
    _keep("viewer-workspace-path.png", with_path)

    # -- the projections: three images in the panel, saved as PNG and SVG ----------------
    st = wait_until(lambda: (s := viewer.state())["projections"]["regen_ms"] and s, 30,
                    "the projections")
    assert st["projections"]["views"] == ["xy", "xz", "yz"]
    widths = [im.evaluate("e => e.naturalWidth") for im in page.locator("img").all()]
    assert widths.count(330) == 3, widths
    n = len(st["saved"])
    click_button(page, "Save projections (PNG + SVG)")
    saved = wait_until(lambda: len(s := viewer.state()["saved"]) >= n + 6 and s[n:], 60,
                       "the saved projections")
    assert sorted(Path(p).suffix for p in saved) == [".png"] * 3 + [".svg"] * 3
    for p in map(Path, saved):
        assert p.stat().st_size > 5000, p
        if p.suffix == ".svg":
            assert p.read_text().lstrip().startswith("<?xml")
        if p.suffix == ".png":
            _keep(f"viewer-projection-{p.stem.split('-')[1]}.png", p)

    # -- report screenshot: 1920x1080, legend in the lower-left corner, white / clear -----
    from PIL import Image

    report = _shot(page, viewer, "Save screenshot (report)")
    assert report.shape == (1080, 1920, 3)
    corner = report[-220:, :520]
    assert (np.abs(corner - 255).sum(-1) > 60).mean() > 0.05  # the colour bar and its text
    _keep("viewer-legend.png", report[-(18 + 188):-18, 18:18 + 450])  # as pasted, 1.5×
    _dropdown(page, "screenshot background", "transparent")
    _dropdown(page, "screenshot size", "1280×720")
    n = len(viewer.state()["saved"])
    click_button(page, "Save screenshot (report)")
    saved = wait_until(lambda: len(s := viewer.state()["saved"]) > n and s, 60, "report")
    clear = np.asarray(Image.open(saved[-1]))
    assert clear.shape == (720, 1280, 4)
    assert (clear[..., 3] == 0).mean() > 0.2  # background left transparent
    assert (clear[-130:-15, 15:305, 3] == 255).all()  # the legend (300×125 px) is opaque
