"""The progress bar and spinner of long CLI steps: shown only after the delay, on request."""

from __future__ import annotations

import io
import sys
import time

from hexview._commands.progress import progress, spinner


def _run(monkeypatch, enabled: bool, delay: float, steps: int = 4) -> str:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    with progress("planning", enabled=enabled, delay_s=delay) as update:
        for i in range(steps):
            time.sleep(0.05)
            update(i + 1, steps)
    with spinner("diagnosing", enabled=enabled, delay_s=delay):
        time.sleep(0.3)
    return err.getvalue()


def test_quick_or_non_terminal_steps_print_nothing(monkeypatch):
    assert _run(monkeypatch, enabled=True, delay=60.0) == ""
    assert _run(monkeypatch, enabled=False, delay=0.0) == ""


def test_long_steps_show_a_bar_and_a_spinner(monkeypatch):
    out = _run(monkeypatch, enabled=True, delay=0.01)
    assert "planning" in out and "diagnosing" in out
