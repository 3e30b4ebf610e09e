"""Jogging the simulated controller from headless chromium (one viewer process, one browser).

The viewer's ``--state-file`` reports the jog session (target, commanded, measured, clamp,
refused setpoints, fault), the controller panel's state and the conditional ranges.
"""

from __future__ import annotations

import time

import pytest
from browser_support import (
    BrowserSession,
    ViewerProcess,
    click_button,
    open_viewer_page,
    require_browser,
    set_number_box,
    wait_until,
)

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    require_browser()
    with ViewerProcess(["--no-hdri", "--points", "2000"],
                       tmp_path_factory.mktemp("view_jog")) as vp:
        yield vp


@pytest.fixture(scope="module")
def session(viewer):
    with BrowserSession() as s:
        yield s


@pytest.fixture(scope="module")
def page(session, viewer):
    return open_viewer_page(session, viewer)


def _jog(viewer):
    return viewer.state()["jog"]


def _switch_jog(page, on: bool) -> None:
    box = page.get_by_label("jog the machine")
    box.scroll_into_view_if_needed()
    box.set_checked(on)


def _connect(page, viewer) -> None:
    click_button(page, "Connect")
    wait_until(lambda: viewer.state()["controller"]["connected"], 30, "sim:// connected")


def test_jog_follows_then_stops_at_the_boundary(page, viewer):
    _connect(page, viewer)
    _switch_jog(page, True)
    wait_until(lambda: _jog(viewer)["jogging"], 15, "jog on")
    set_number_box(page, "x", 10)
    # 10 mm at 5.25 mm/s: ~2 s of motion plus settling
    st = wait_until(lambda: (j := _jog(viewer))["measured"] and abs(j["measured"][0] - 10) < 0.01
                    and not j["moving"] and j, 30, "measured x to follow to 10 mm")
    assert st["target"][0] == pytest.approx(10.0)
    assert abs(st["measured"][0] - 10.0) < 0.01

    set_number_box(page, "x", 70)
    st = wait_until(lambda: (j := _jog(viewer))["clamp"] and j["clamp"]["clamped"] and j, 10,
                    "the clamp")
    assert st["clamp"]["leg"] == 6 and st["clamp"]["constraint"] == "base_inclination"
    st = wait_until(lambda: not (j := _jog(viewer))["moving"] and j["commanded"][0] > 58 and j,
                    60, "the jog to stop at the boundary")
    time.sleep(1.0)  # settle
    st = _jog(viewer)
    x_limit = st["ranges"]["x"][1]  # the x limit at the pose where it stopped
    assert 0.0 <= x_limit - st["measured"][0] <= 0.1
    assert st["max_measured"][0] <= x_limit
    assert st["refused_setpoints"] == 0
    ctl = viewer.state()["controller"]
    assert ctl["fault"] is None and ctl["state"] == "streaming"


def test_estop_mid_jog_latches_a_fault(page, viewer):
    assert _jog(viewer)["jogging"] and viewer.state()["controller"]["fault"] is None
    set_number_box(page, "x", 0)
    wait_until(lambda: (j := _jog(viewer))["moving"] and j["commanded"][0] < 57, 15,
               "the jog back to start moving")
    click_button(page, "E-STOP")
    st = wait_until(lambda: (c := viewer.state()["controller"])["fault"] and c, 10, "a fault")
    assert st["fault"]["kind"] == "estop"
    jog = wait_until(lambda: not (j := _jog(viewer))["jogging"] and j, 10, "the jog to end")
    assert jog["ended"].startswith("fault: estop")
    assert jog["commanded"][0] > 0.5  # stopped mid-way (58.8 → 0 takes ~11 s)
    click_button(page, "Reset")
    wait_until(lambda: viewer.state()["controller"]["fault"] is None, 10, "reset")


def test_closing_the_holding_tab_stops_the_jog(session, page, viewer):
    other = open_viewer_page(session, viewer)
    _switch_jog(other, True)
    st = wait_until(lambda: (j := _jog(viewer))["jogging"] and j, 15, "jog on in the 2nd tab")
    holder = st["holder"]
    assert holder is not None
    # the first tab is read-only now
    set_number_box(page, "y", 3)
    wait_until(lambda: _jog(viewer)["refused_clients"] >= 1, 10, "the 1st tab refused")
    assert _jog(viewer)["target"][1] == pytest.approx(0.0, abs=1e-9)
    x0 = _jog(viewer)["commanded"][0]
    set_number_box(other, "x", x0 - 20)
    wait_until(lambda: (j := _jog(viewer))["moving"] and j["commanded"][0] < x0 - 1, 15,
               "the jog to move")
    other.close()
    st = wait_until(lambda: not (j := _jog(viewer))["jogging"] and j, 20, "the jog to stop")
    assert "disconnected" in st["ended"]
    assert st["commanded"][0] > x0 - 20 + 1  # braked before the target
    assert viewer.state()["controller"]["fault"] is None  # a smooth stop, not a fault
