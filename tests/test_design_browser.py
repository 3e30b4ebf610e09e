"""End-to-end: the Design panel of ``hexview view`` in headless chromium (one viewer process).

1. Type a base radius into its number box: the panel's axis limits become what ``hexview
   limits`` gives for the geometry saved from the panel and read back; the canvas changes.
2. Pin it as A, edit B, show the difference: the panel shows both volumes; A only + both and
   B only + both match the volumes of A and B computed separately; the scene shows A-only and
   B-only colours.
3. Drag the radius slider over its whole range at 20 Hz for 5 s: the drag is coalesced (full
   recomputes only where it paused, and for its last value), the last value is drawn, and the
   panel ends on that geometry's limits (= ``hexview limits`` of the geometry saved from the
   panel), with nothing left pending. The delay from the last event to the frame that shows
   the last value is measured in the page and printed; it is asserted, < 1 s, only with
   HEXVIEW_TIMED_TESTS=1 because the machine may be shared.

With HEXVIEW_DOCS_IMAGES=1 the panel screenshots are written to docs/img/design_*.png.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from browser_support import (
    REPO,
    BrowserSession,
    ViewerProcess,
    changed_pixels,
    click_button,
    drawn_at,
    open_viewer_page,
    require_browser,
    scene_pixels,
    set_number_box,
    slider_number_box,
    wait_until,
)

pytestmark = pytest.mark.browser

AXES = ("x", "y", "z", "rx", "ry", "rz")
RADIUS = "base radius (mm)"


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    require_browser()
    with ViewerProcess(["--no-hdri", "--points", "8000"],
                       tmp_path_factory.mktemp("design")) as vp:
        yield vp


@pytest.fixture(scope="module")
def page(viewer):
    with BrowserSession() as session:
        yield open_viewer_page(session, viewer)


def design(viewer) -> dict:
    return viewer.state()["design"]


def panel_limits(page) -> dict[str, tuple[float, float]]:
    """The Design panel's limit table, read from the page (what the user sees)."""
    # the visible table with "min"/"max" columns and no "binds at max" (Geometry panel) or
    # "B − A" (compare) column
    table = page.locator("table").filter(visible=True).filter(
        has=page.locator("td", has_text="rz (deg)")).filter(
        has_not=page.locator("th", has_text="binds at max")).filter(
        has_not=page.locator("th", has_text="B − A")).first
    out = {}
    for row in table.locator("tr").all_inner_texts():
        cells = [c.strip() for c in row.split("\t")]
        m = re.match(r"^(\w+) \((mm|deg)\)$", cells[0])
        if m and m.group(1) in AXES and len(cells) >= 3:
            out[m.group(1)] = (float(cells[1]), float(cells[2]))
    return out


def settled(viewer, key: str, value: float) -> dict | None:
    """The design state once ``key`` = ``value`` is applied and its metrics are computed."""
    d = design(viewer)
    p = d.get("params") or {}
    if p.get(key) != value or d["metrics"] is None or \
            d["metrics"]["geometry_version"] != d["geometry_version"]:
        return None
    return d


def save_as(page, viewer, path: Path) -> None:
    label = page.locator("label").filter(has_text=re.compile("^save as$")).first
    box = label.locator("xpath=ancestor::div[.//input][1]").locator("input").first
    box.fill(str(path))
    box.press("Enter")
    wait_until(lambda: design(viewer)["save_as"] == str(path), 20, "the save path to arrive")
    click_button(page, "Save geometry")
    wait_until(lambda: design(viewer)["saved"] == str(path) and path.exists(), 30,
               f"{path.name} to be saved")


def limits_json(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-m", "hexview.cli", "limits", "--geometry",
                          str(path), "--json"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def hue_pixels(img: np.ndarray) -> tuple[int, int]:
    """(orange, blue) pixel counts: A-only and B-only points, also seen through the
    translucent platform plate (so by hue, not by exact colour)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > g + 40) & (g > b + 40)).sum()), int(((b > r + 80) & (b > g + 40)).sum())


def doc_image(page, name: str) -> None:
    """A page screenshot as a 256-colour PNG in docs/img (half the bytes, same look)."""
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(page.screenshot())).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
        REPO / "docs" / "img" / name, optimize=True)


def test_base_radius_box_limits_save_and_compare(page, viewer, tmp_path):
    from hexview.geometry import load_geometry
    from hexview.workspace import translational_workspace

    wait_until(lambda: design(viewer)["metrics"], 60, "the first design metrics")
    page.get_by_text("Design", exact=True).first.scroll_into_view_if_needed()
    before_limits = wait_until(lambda: panel_limits(page), 20, "the panel's limit table")
    page.mouse.move(5, 700)
    before = scene_pixels(page)

    # 1. base radius by its number box → the panel's limits = `hexview limits` of the saved file
    set_number_box(page, RADIUS, 95)
    d = wait_until(lambda: settled(viewer, "base_radius", 95.0), 30, "base radius 95 applied")
    shown = wait_until(lambda: (lim := panel_limits(page)) != before_limits and lim, 30,
                       "the panel's limits to change")
    path_a = tmp_path / "design_a.toml"
    save_as(page, viewer, path_a)
    assert "build_classic_6_6(base_radius=95" in path_a.read_text().split("\n\n")[0]
    ref = limits_json(path_a)
    for axis in AXES:  # the panel prints 4 decimals
        assert shown[axis][0] == pytest.approx(ref[axis]["min"], abs=6e-5), axis
        assert shown[axis][1] == pytest.approx(ref[axis]["max"], abs=6e-5), axis
        assert d["metrics"]["limits"][axis]["max"] == pytest.approx(ref[axis]["max"], abs=1e-9)
    assert shown["x"] != before_limits["x"]
    wait_until(lambda: changed_pixels(scene_pixels(page), before) > 500, 20,
               "the canvas to change", interval=0.3)

    # 2. pin as A, edit B (home height and radius), show the difference
    click_button(page, "Pin current as A")
    wait_until(lambda: design(viewer)["compare"]["pinned"], 20, "A to be pinned")
    set_number_box(page, "home height (mm)", 275)
    wait_until(lambda: settled(viewer, "home_z", 275.0), 30, "home height 275 applied")
    set_number_box(page, RADIUS, 110)
    wait_until(lambda: settled(viewer, "base_radius", 110.0), 30, "base radius 110 applied")
    click_button(page, "difference")
    c = wait_until(lambda: (c := design(viewer)["compare"])["mode"] == "difference"
                   and c["drawn"] and c.get("difference")
                   and c["b"]["volume_mm3"] == design(viewer)["metrics"]["volume_mm3"] and c,
                   60, "the difference to be drawn")
    path_b = tmp_path / "design_b.toml"
    save_as(page, viewer, path_b)
    diff = c["difference"]
    text = page.locator("table").filter(has=page.locator("th", has_text="B − A")).first
    row = [r for r in text.locator("tr").all_inner_texts() if r.startswith("volume")][0]
    for key, path in (("a", path_a), ("b", path_b)):
        ws = translational_workspace(load_geometry(path), step=0.5, max_points=1,
                                     exact_extents=False)
        # the panel shows both volumes, and they are A's and B's own (computed here again)
        assert f"{ws.volume_mm3 / 1e3:.1f}" in row, (key, row)
        pieces = diff[f"{key}_only_mm3"] + diff["both_mm3"]  # A only + both = A, B likewise
        assert abs(pieces - ws.volume_mm3) <= ws.volume_error_mm3, key
    assert diff["a_only_mm3"] > 0 and diff["b_only_mm3"] > 0 and diff["both_mm3"] > 0
    page.mouse.move(5, 700)
    counts = wait_until(lambda: (n := hue_pixels(scene_pixels(page)))[0] > 50 and n[1] > 50
                        and n, 30, "orange (A only) and blue (B only) points on the canvas",
                        interval=0.5)
    assert min(counts) > 50
    if os.environ.get("HEXVIEW_DOCS_IMAGES"):  # the pictures in docs/viewer.md
        (REPO / "docs" / "img").mkdir(exist_ok=True)
        toast = page.locator(".mantine-Notification-root button")  # the software-WebGL toast
        if toast.count():
            toast.first.click()
        page.mouse.move(470, 330)
        page.mouse.wheel(0, -600)  # zoom in on the clouds
        time.sleep(3.0)
        page.get_by_text("Design", exact=True).first.scroll_into_view_if_needed()
        doc_image(page, "design_panel.png")
        page.get_by_text("compare view", exact=True).first.scroll_into_view_if_needed()
        doc_image(page, "design_compare.png")


def test_radius_drag_at_20_hz_leaves_no_backlog(page, viewer, tmp_path):
    click_button(page, "current")
    label = page.locator("label").filter(has_text=re.compile(f"^{re.escape(RADIUS)}$")).first
    root = page.locator(f'[id="{label.get_attribute("for")}"]')
    root.scroll_into_view_if_needed()
    thumb = root.locator("[role=slider]").first
    track = root.bounding_box()
    tb = thumb.bounding_box()
    x0, y = tb["x"] + tb["width"] / 2, tb["y"] + tb["height"] / 2
    left, right = track["x"] + 1, track["x"] + track["width"] - 1
    def x_at(t: float) -> float:  # start → left end (1.25 s) → right end (2.5 s) → start
        if t < 1.25:
            return x0 + (left - x0) * t / 1.25
        if t < 3.75:
            return left + (right - left) * (t - 1.25) / 2.5
        return right + (x0 - right) * min(1.0, (t - 3.75) / 1.25)

    start = design(viewer)
    page.mouse.move(x0, y)
    page.mouse.down()
    # one move every 50 ms for 5 s (100 events) where the machine keeps up; a loaded machine
    # answers each move more slowly and then sends fewer, along the same path in the same 5 s
    t0 = t_next = time.monotonic()
    sent = 0
    while (t := time.monotonic() - t0) < 5.0:
        page.mouse.move(x_at(t), y)
        sent += 1
        t_next += 0.05
        time.sleep(max(0.0, t_next - time.monotonic()))
    page.mouse.move(x0, y)
    t_last = time.time()  # the last event is sent now (mouse.move returns when it was handled)
    drag_s = time.monotonic() - t0
    page.mouse.up()
    final = float(slider_number_box(page, RADIUS).input_value())
    # drawn: a frame of the page shows the last value (its preview or its full apply)
    t_drawn = drawn_at(page, [f"base_radius={final:.10g}"], 60)
    assert t_drawn is not None, "the last value was never drawn"
    def applied_after_the_drag() -> dict | None:
        # the drag ends where it started, so the state before it already has these params:
        # wait for a full apply that came after the last event
        d = settled(viewer, "base_radius", final)
        return d if d is not None and d["applied_at"] is not None and \
            d["applied_at"] >= t_last and d["applied_count"] > start["applied_count"] else None

    d = wait_until(applied_after_the_drag, 60,
                   "the last value to be applied and its metrics computed")
    delay = t_drawn - t_last
    n_events = d["requests"] - start["requests"]
    n_previews = d["preview_count"] - start["preview_count"]
    n_applied = d["applied_count"] - start["applied_count"]
    n_pauses = d["pauses"] - start["pauses"]
    print(f"drag: {sent + 1} mouse moves in {drag_s:.2f} s, {n_events} slider events reached "
          f"the server, {n_previews} previewed, {n_applied} applied in full ({n_pauses} "
          f"pauses), last value {final} drawn {delay:+.3f} s after the last event")
    assert n_events >= 2  # the drag streamed values (a loaded machine sends fewer)
    # coalesced: a full recompute (limits, ranges, cloud, metrics) only where the drag paused,
    # and for its last value; the other values were only previewed or dropped
    assert 1 <= n_applied <= n_pauses + 1
    assert n_previews <= n_events and n_applied <= n_events
    assert d["error"] is None and d["params"]["base_radius"] == final
    # the final state is the last value's geometry, fully recomputed: the panel's limits are
    # what `hexview limits` gives for the geometry saved from the panel
    path = tmp_path / "after_drag.toml"
    save_as(page, viewer, path)
    assert f"build_classic_6_6(base_radius={final:.10g}," in path.read_text().split("\n\n")[0]
    ref = limits_json(path)

    def limits_match():
        shown = panel_limits(page)
        return len(shown) == len(AXES) and all(
            abs(shown[a][0] - ref[a]["min"]) <= 6e-5 and abs(shown[a][1] - ref[a]["max"]) <= 6e-5
            for a in AXES)
    wait_until(limits_match, 30, "the panel's limits to be those of the last value")
    # nothing left behind: the applied geometry stays the last value
    time.sleep(1.0)
    after = design(viewer)
    assert after["params"]["base_radius"] == final and after["requests"] == d["requests"]
    assert after["applied_count"] == d["applied_count"]
    if os.environ.get("HEXVIEW_TIMED_TESTS"):
        assert delay < 1.0
