"""The stop path shared by network adapters: stop on the open link, else on a fresh one."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def stop_here_or_reconnect(lock: Any, stop_here: Callable[[], None],
                           abort: Callable[[], None],
                           reopen_and_stop: Callable[[], None]) -> bool:
    """Send a stop on the open connection; if it is busy (a call hangs on it) or dead, abort it
    and send the stop on a new connection. Returns True when a stop reached the controller.

    Parameters
    ----------
    lock : threading.RLock
        The adapter's transport lock; waited for at most 0.1 s.
    stop_here : callable
        Sends the stop on the open link (raises on failure).
    abort : callable
        Shuts the open socket down, so that a call blocked on it returns.
    reopen_and_stop : callable
        Opens a new link, sends the stop on it and keeps it as the adapter's link.
    """
    if lock.acquire(timeout=0.1):
        try:
            stop_here()
            return True
        except Exception:  # noqa: BLE001 - fall through to a fresh connection
            pass
        finally:
            lock.release()
    abort()
    with lock:
        try:
            reopen_and_stop()
            return True
        except Exception:  # noqa: BLE001 - the stop did not reach the machine
            return False
