"""The PowerPMAC ``gpascii`` text protocol over telnet (Symétrie Alpha+ controllers).

Session set-up as public reference code does it (not checked against Symétrie's manual): the
telnet server asks ``login:`` and ``Password:``, a shell prompt follows, then ``gpascii -2``
starts the ASCII interpreter and ``echo7`` sets its echo mode; each of those two answers ends
with the acknowledgement ``ACK CR LF`` (``b"\\x06\\r\\n"``). From then on one line is sent per
exchange, ending in CR LF; the answer repeats the line, then one value per line, then the ACK.
An answer containing ``error #`` is a gpascii error (unknown variable, syntax).

Telnet option negotiation (``IAC DO/WILL …``) is refused (``WONT``/``DONT``), so the link
stays a plain character stream.
"""

from __future__ import annotations

from hexview.controllers._net import TcpLink

__all__ = ["ACK", "GpasciiError", "GpasciiLink"]

ACK = b"\x06\r\n"
IAC, DONT, DO, WONT, WILL, SB, SE = 255, 254, 253, 252, 251, 250, 240


class GpasciiError(RuntimeError):
    """The interpreter answered ``error #…`` to a line."""


class GpasciiLink(TcpLink):
    """One telnet connection running ``gpascii -2``.

    Parameters
    ----------
    host : str
    port : int
        23 (telnet) on the controller.
    timeout : float, s
        Longest wait for one answer; a silent link raises :class:`TimeoutError`.
    user, password : str or None
        Telnet login; ``user=None`` skips the login (a link that starts at the shell prompt).
    """

    def __init__(self, host: str, port: int = 23, timeout: float = 1.0,
                 user: str | None = "root", password: str = "deltatau") -> None:
        super().__init__(host, port, timeout)
        self.user, self.password = user, password

    def open(self) -> None:
        """Connect, log in and start ``gpascii -2`` with ``echo7``."""
        self._connect_socket()
        try:
            if self.user is not None:
                self._read_until(b"login: ")
                self._write(f"{self.user}\r\n".encode())
                self._read_until(b"Password: ")
                self._write(f"{self.password}\r\n".encode())
            self._read_prompt()
            self._write(b"gpascii -2\r\n")
            self._read_until(ACK)
            self._write(b"echo7\r\n")
            self._read_until(ACK)
        except Exception:
            self.close()
            raise

    # -- exchanges -----------------------------------------------------------------------------
    def exchange(self, line: str) -> list[str]:
        """Send one line, return the value lines of its answer (the echo removed).

        Raises
        ------
        GpasciiError
            ``error #`` in the answer.
        ConnectionError, TimeoutError
            The link closed or stayed silent for ``timeout``.
        """
        self._write(line.encode("ascii") + b"\r\n")
        text = self._read_until(ACK)[: -len(ACK)].decode("ascii", errors="replace")
        lines = [s.strip() for s in text.split("\r\n")]
        if any("error #" in s for s in lines):
            raise GpasciiError(f"{line!r}: {' '.join(s for s in lines if 'error #' in s)}")
        if lines and lines[0] == line.strip():
            lines = lines[1:]
        return [s for s in lines if s]

    def values(self, line: str, n: int) -> list[float]:
        """:meth:`exchange` expecting ``n`` numbers."""
        ans = self.exchange(line)
        if len(ans) != n:
            raise ConnectionError(f"{line!r}: expected {n} values, got {ans!r}")
        try:
            return [float(v) for v in ans]
        except ValueError:
            raise ConnectionError(f"{line!r}: not numbers: {ans!r}") from None

    # -- bytes ---------------------------------------------------------------------------------
    def _read_prompt(self) -> None:
        """Wait for the shell prompt; a refused login is an error at once, not a timeout."""
        def take() -> bytes | None:
            if b"incorrect" in self._buf.lower():
                raise ConnectionError(f"{self.host}:{self.port}: login refused "
                                      f"(user {self.user!r})")
            k = self._buf.find(b"# ")
            if k < 0:
                return None
            out, self._buf = self._buf[: k + 2], self._buf[k + 2:]
            return out

        self._read_until_found(take, "waiting for the shell prompt")

    def _read_until(self, end: bytes) -> bytes:
        def take() -> bytes | None:
            k = self._buf.find(end)
            if k < 0:
                return None
            out, self._buf = self._buf[: k + len(end)], self._buf[k + len(end):]
            return out

        return self._read_until_found(take, f"waiting for {end!r}")

    def _received(self, data: bytes) -> bytes:
        return self._strip_telnet(data)

    def _strip_telnet(self, data: bytes) -> bytes:
        """Remove telnet commands from ``data``, refusing every option offered."""
        if IAC not in data:
            return data
        out, i, n = bytearray(), 0, len(data)
        while i < n:
            b = data[i]
            if b != IAC or i + 1 >= n:
                out.append(b)
                i += 1
                continue
            cmd = data[i + 1]
            if cmd == IAC:
                out.append(IAC)
                i += 2
            elif cmd in (DO, DONT, WILL, WONT) and i + 2 < n:
                opt = data[i + 2]
                if cmd == DO:
                    self._write(bytes([IAC, WONT, opt]))
                elif cmd == WILL:
                    self._write(bytes([IAC, DONT, opt]))
                i += 3
            elif cmd == SB:
                end = data.find(bytes([IAC, SE]), i + 2)
                i = n if end < 0 else end + 2
            else:
                i += 2
        return bytes(out)
