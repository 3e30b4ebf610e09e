"""Pieces shared by the network adapters (Symétrie, ACS): a TCP link with deadlines, the
stop path (stop on the open link, else on a fresh one) and the adapter-side refusal."""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from typing import Any


class Refused(Exception):
    """The adapter refuses a setpoint before it reaches the wire (controller limits read at
    connect, the controller's own validity answer); ``detail`` goes into the fault."""

    def __init__(self, message: str, detail: dict) -> None:
        super().__init__(message)
        self.detail = detail


class TcpLink:
    """A TCP connection read into a buffer until a framing rule finds a complete answer.

    Subclasses call :meth:`_write` and :meth:`_read_until_found` with a function that takes a
    complete answer out of :attr:`_buf` (or returns None while it is incomplete).
    """

    def __init__(self, host: str, port: int, timeout: float) -> None:
        self.host, self.port, self.timeout = host, int(port), float(timeout)
        self._sock: socket.socket | None = None
        self._buf = b""

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    def _connect_socket(self) -> None:
        try:
            self._sock = socket.create_connection((self.host, self.port), self.timeout)
        except OSError as exc:
            raise ConnectionError(f"cannot connect to {self.host}:{self.port}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = b""

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            self._shutdown(sock)
            sock.close()

    def abort(self) -> None:
        """Shut the socket down under a blocked call (which then fails at once)."""
        sock = self._sock
        if sock is not None:
            self._shutdown(sock)

    @staticmethod
    def _shutdown(sock: socket.socket) -> None:
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def _write(self, data: bytes) -> None:
        if self._sock is None:
            raise ConnectionError(f"{self.host}:{self.port}: not connected")
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise ConnectionError(f"connection to {self.host}:{self.port} lost: {exc}") from exc

    def _received(self, data: bytes) -> bytes:
        """Hook: filter received bytes before they enter the buffer (telnet commands)."""
        return data

    def _read_until_found(self, take: Callable[[], Any], what: str) -> Any:
        deadline = time.monotonic() + self.timeout
        while True:
            found = take()
            if found is not None:
                return found
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{self.host}:{self.port}: no answer within "
                                   f"{self.timeout:g} s ({what})")
            sock = self._sock
            if sock is None:
                raise ConnectionError(f"{self.host}:{self.port}: not connected")
            try:
                ready, _, _ = select.select([sock], [], [], left)
                data = sock.recv(65536) if ready else None
            except (OSError, ValueError) as exc:
                raise ConnectionError(f"connection to {self.host}:{self.port} lost: {exc}") \
                    from exc
            if data is None:
                continue
            if not data:
                raise ConnectionError(f"connection to {self.host}:{self.port} closed by peer")
            self._buf += self._received(data)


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
