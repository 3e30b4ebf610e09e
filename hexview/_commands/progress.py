"""A progress bar for long steps: rich, on a terminal only, shown once a step passes ~2 s."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: Steps quicker than this never show a bar.
DELAY_S = 2.0


@contextmanager
def progress(description: str, *, enabled: bool | None = None, delay_s: float = DELAY_S,
             ) -> Iterator[Callable[[float, float], None]]:
    """``with progress("simulating") as update: … update(done, total) …``.

    The bar goes to stderr, appears only when stderr is a terminal (or ``enabled``) and the
    step has run ``delay_s``, and disappears when it ends; ``update`` is cheap when hidden.
    """
    show = sys.stderr.isatty() if enabled is None else enabled
    start = time.monotonic()
    state: dict = {}

    def update(done: float, total: float) -> None:
        if not show:
            return
        bar = state.get("bar")
        if bar is None:
            if time.monotonic() - start < delay_s:
                return
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            bar = Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                           TimeElapsedColumn(), TimeRemainingColumn(),
                           console=Console(file=sys.stderr, force_terminal=True),
                           transient=True)
            bar.start()
            state["bar"], state["task"] = bar, bar.add_task(description, total=total)
        bar.update(state["task"], completed=done, total=total)

    try:
        yield update
    finally:
        if "bar" in state:
            state["bar"].stop()


@contextmanager
def spinner(description: str, *, enabled: bool | None = None,
            delay_s: float = DELAY_S) -> Iterator[None]:
    """A spinner with the elapsed time for a step of unknown length (stderr, terminal only),
    started once the step has run ``delay_s``."""
    import threading

    show = sys.stderr.isatty() if enabled is None else enabled
    state: dict = {}
    lock = threading.Lock()

    def start() -> None:
        from rich.console import Console

        with lock:
            if state.get("done"):
                return
            status = Console(file=sys.stderr, force_terminal=True).status(f"{description} …")
            status.start()
            state["status"] = status

    timer = threading.Timer(delay_s, start) if show else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        yield
    finally:
        if timer is not None:
            timer.cancel()
        with lock:
            state["done"] = True
            if "status" in state:
                state["status"].stop()
