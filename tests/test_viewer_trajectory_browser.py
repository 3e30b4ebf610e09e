"""End-to-end trajectory panel: waypoints, Plan and Play from headless chromium.

``hexview view`` runs as a subprocess; its ``--state-file`` tells the test what the Python side
holds (waypoints, plan, playback time, pose). One server and one page for the module.
"""

from __future__ import annotations

import re
import time

import pytest
from browser_support import (
    BrowserSession,
    ViewerProcess,
    changed_pixels,
    click_button,
    open_viewer_page,
    require_browser,
    scene_pixels,
    set_number_box,
    wait_until,
)

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    require_browser()
    args = ["--no-hdri", "--points", "5000"]
    with ViewerProcess(args, tmp_path_factory.mktemp("view_traj")) as vp:
        yield vp


@pytest.fixture(scope="module")
def page(viewer):
    with BrowserSession() as session:
        yield open_viewer_page(session, viewer)


def test_waypoints_plan_and_play(page, viewer):
    estop = page.get_by_role("button", name=re.compile("^E-STOP$"))
    assert estop.first.is_visible()

    # two waypoints: home, then x = 15 mm (typed into the pose number box)
    click_button(page, "Add waypoint")
    wait_until(lambda: viewer.state()["trajectory"]["waypoints"] == 1, 15, "waypoint 1")
    set_number_box(page, "x", 15)
    wait_until(lambda: viewer.state()["drawn_pose"][0] == 15.0, 15, "x = 15 drawn")
    click_button(page, "Add waypoint")
    st = wait_until(lambda: (s := viewer.state()["trajectory"])["waypoints"] == 2 and s, 15,
                    "waypoint 2")
    assert st["waypoint_list"] == [[0.0] * 6, [15.0, 0, 0, 0, 0, 0]]

    click_button(page, "Plan")
    st = wait_until(lambda: (s := viewer.state()["trajectory"])["planned"]
                    and not s["planning"] and s, 30, "the plan")
    assert st["feasible"] is True and st["stale"] is False
    assert st["duration_s"] > 0.5 and st["path_segments"] > 100
    assert st["path_red_segments"] == 0

    # back to home by hand, so the playback's end pose differs from the picture before it
    set_number_box(page, "x", 0)
    wait_until(lambda: viewer.state()["drawn_pose"][0] == 0.0, 15, "x = 0 drawn")
    page.mouse.move(5, 700)  # park the mouse off the scene (no hover effects)
    time.sleep(1.0)  # let the path line and the pose reach the canvas
    before = scene_pixels(page)
    assert changed_pixels(scene_pixels(page), before) < 100  # control: a still scene
    click_button(page, "Play")
    # the Python pose goes through the middle of the path while playback runs
    mid = wait_until(lambda: (s := viewer.state())["trajectory"]["playing"]
                     and 0.5 < s["pose"][0] < 14.5 and s, 20, "a mid-path pose during playback")
    assert 0 < mid["trajectory"]["playback_time"] < st["duration_s"]
    n = wait_until(lambda: (c := changed_pixels(scene_pixels(page), before)) > 300 and c, 20,
                   "the canvas to change during playback", interval=0.2)
    assert n > 300
    end = wait_until(lambda: not (s := viewer.state())["trajectory"]["playing"] and s,
                     st["duration_s"] + 20, "the end of playback")
    assert end["pose"] == pytest.approx([15.0, 0, 0, 0, 0, 0], abs=1e-6)
    assert end["trajectory"]["playback_time"] == pytest.approx(st["duration_s"])
