"""A loopback emulator of an ACS SPiiPlus controller's ASCII terminal (TCP) for tests.

Framing (an assumption shared with the adapter, not confirmed against ACS documentation): a
command is one line ending in CR; the reply is the value lines, each ending in CR, then the
prompt ``:``; an error is ``?<code>`` CR. Error codes here are the emulator's own: 1001 syntax
or unknown command, 3001 axis disabled, 3002 axis faulted, 3003 a path is open / none open,
3004 path buffer full.

Eight axes (the adapter uses six). Each axis has a reference position RPOS moved by ``PTP``
at ``VEL`` or by a segmented ``PATH`` (points consumed every Δt after ``GO``, linear in
between, holding at the last point if the buffer runs dry — counted in :attr:`underruns`),
and a feedback position FPOS following RPOS through a first-order servo lag ``tau_s``, so
``PE = RPOS − FPOS`` is non-zero while moving. ``HALT``/``KILL`` stop the reference;
``FCLEAR`` clears faults; ``DC`` samples variables into a named array on the emulator clock.

The leg axes are driven by a host computing IK; :meth:`pose` gives the platform pose the
emulator's axes correspond to (hexview FK of its geometry), for tests.

Test hooks: :meth:`drop_connections`, ``drop_after_points=N`` (close the link when the N-th
``POINT`` arrives), :meth:`stall_connections`, :meth:`raise_fault` (a fault bit on an axis:
motion killed, the axis disabled), :attr:`log`.
"""

from __future__ import annotations

import re
import select
import socket
import time

import numpy as np
from loopback_server import LoopbackServer

from hexview.geometry import Geometry
from hexview.kinematics import forward_kinematics

N_AXES = 8
AXES_RE = re.compile(r"^\(([\d,\s]+)\)\s*(?:,\s*(.*))?$")


class ACSEmulator(LoopbackServer):
    """Threaded TCP server on 127.0.0.1 (port 0 = a free one); a context manager.

    Parameters
    ----------
    geometry : Geometry
        For :meth:`pose` only (the controller itself knows no kinematics).
    tau_s : float, s
        Servo lag of FPOS behind RPOS.
    soft_limit : float
        ``SLLIMIT = −soft_limit``, ``SRLIMIT = +soft_limit`` on every axis.
    buffer_points : int
        Capacity of the path buffer.
    drop_after_points : int, optional
    """

    def __init__(self, geometry: Geometry, tau_s: float = 0.002, soft_limit: float = 25.0,
                 buffer_points: int = 1000, drop_after_points: int | None = None,
                 port: int = 0) -> None:
        super().__init__(port, tick_s=0.0005)
        self.geometry = geometry
        self.rpos = np.zeros(N_AXES)
        self.fpos = np.zeros(N_AXES)
        self.vel = np.full(N_AXES, 10.0)
        self.enabled = np.zeros(N_AXES, bool)
        self.fault = np.zeros(N_AXES, int)
        self.sllimit = np.full(N_AXES, -float(soft_limit))
        self.srlimit = np.full(N_AXES, float(soft_limit))
        self.tau_s = float(tau_s)
        self.buffer_points = int(buffer_points)
        self.drop_after_points = drop_after_points
        self._ptp: dict[int, float] = {}  # axis -> target
        self.path_axes: list[int] | None = None
        self.path_dt = 0.0
        self.path_points: list[np.ndarray] = []
        self.path_start: np.ndarray | None = None
        self.path_go: float | None = None
        self.path_ended = False
        self.points_received = 0
        self.underruns = 0
        self.arrays: dict[str, np.ndarray] = {}
        self._dc: dict | None = None
        self._last_tick = time.monotonic()
        self.start()

    # -- hooks -----------------------------------------------------------------------------
    def raise_fault(self, axis: int, bit: int = 12) -> None:
        """Set a FAULT bit (12 = position error) on ``axis``: its motion is killed and it is
        disabled, like a controller's default fault response."""
        with self.lock:
            self.fault[axis] |= 1 << bit
            self.enabled[axis] = False
            self._kill([axis])

    def pose(self, seed: np.ndarray | None = None) -> np.ndarray:
        """The platform pose of the first six axes' FPOS (legs = home + FPOS, mm)."""
        with self.lock:
            legs = self.fpos[:6] + self.geometry.home_lengths
        return forward_kinematics(self.geometry, legs, seed=seed).poses

    @property
    def moving(self) -> bool:
        with self.lock:
            return bool(self._ptp) or self.path_axes is not None

    # -- motion ----------------------------------------------------------------------------
    def _kill(self, axes: list[int]) -> None:
        for a in axes:
            self._ptp.pop(a, None)
        if self.path_axes is not None and set(axes) & set(self.path_axes):
            self.path_axes = None
            self.path_points = []

    def _path_reference(self, now: float) -> None:
        axes = self.path_axes
        if axes is None or self.path_go is None:
            return
        s = (now - self.path_go) / self.path_dt  # points consumed
        n = len(self.path_points)
        if n == 0:
            return
        if s >= n - 1:
            ref = self.path_points[-1]
            if self.path_ended:
                self.rpos[axes] = ref
                self.path_axes = None
                return
            if s > n - 1 + 1.0:  # a whole interval with nothing to consume
                self.underruns += 1
                self.path_go = now - (n - 1) * self.path_dt  # hold: restart the clock
        else:
            k = int(np.floor(s))
            prev = self.path_start if k < 0 else self.path_points[k]
            nxt = self.path_points[max(k + 1, 0)] if k >= 0 else self.path_points[0]
            f = s - np.floor(s)
            ref = prev + f * (nxt - prev)
        self.rpos[axes] = ref

    def _tick(self) -> None:
        now = time.monotonic()
        dt, self._last_tick = now - self._last_tick, now
        for a, target in list(self._ptp.items()):
            d = target - self.rpos[a]
            step = self.vel[a] * dt
            if abs(d) <= step:
                self.rpos[a] = target
                del self._ptp[a]
            else:
                self.rpos[a] += np.sign(d) * step
        self._path_reference(now)
        alpha = 1.0 - np.exp(-dt / self.tau_s) if self.tau_s > 0 else 1.0
        self.fpos += alpha * (self.rpos - self.fpos)
        dc = self._dc
        if dc is not None and now >= dc["next"]:
            col = dc["n"]
            arr = self.arrays[dc["array"]]
            for r, (name, a) in enumerate(dc["vars"]):
                arr[r, col] = {"FPOS": self.fpos, "RPOS": self.rpos}[name][a]
            dc["n"] += 1
            dc["next"] += dc["period"]
            if dc["n"] >= arr.shape[1]:
                self._dc = None

    # -- commands --------------------------------------------------------------------------
    def _axes(self, text: str) -> tuple[list[int], list[float]]:
        m = AXES_RE.match(text.strip())
        if m is None:
            raise ValueError(text)
        axes = [int(a) for a in m.group(1).split(",")]
        if any(not 0 <= a < N_AXES for a in axes):
            raise ValueError(text)
        vals = [float(v) for v in m.group(2).split(",")] if m.group(2) else []
        return axes, vals

    def _require_enabled(self, axes: list[int]) -> None:
        for a in axes:
            if self.fault[a]:
                raise _Err(3002)
            if not self.enabled[a]:
                raise _Err(3001)

    def _query(self, expr: str) -> list[str]:
        m = re.match(r"^([A-Z]+[A-Z0-9]*)(?:\((\d+)\))?$", expr)
        if m is None:
            raise _Err(1001)
        name, idx = m.group(1), m.group(2)
        if name == "VR":
            return ["SPiiPlus emulator 3.13 (hexview tests)"]
        if name in self.arrays:
            arr = self.arrays[name]
            rows = arr if idx is None else arr[int(idx)][None, :]
            return [" ".join(f"{v:.10g}" for v in row) for row in rows]
        mst = (self.enabled.astype(int) << 0) | (~self._moving_axes() & 1) << 4 | (
            self._moving_axes() << 5)
        table = {"FPOS": self.fpos, "RPOS": self.rpos, "PE": self.rpos - self.fpos,
                 "FAULT": self.fault, "MST": mst, "VEL": self.vel,
                 "SLLIMIT": self.sllimit, "SRLIMIT": self.srlimit}
        if name not in table:
            raise _Err(1001)
        vals = table[name]
        if idx is not None:
            return [f"{vals[int(idx)]:.10g}"]
        return [" ".join(f"{v:.10g}" for v in vals)]

    def _moving_axes(self) -> np.ndarray:
        m = np.zeros(N_AXES, int)
        for a in self._ptp:
            m[a] = 1
        if self.path_axes is not None:
            m[self.path_axes] = 1
        return m

    def _command(self, line: str) -> list[str]:  # noqa: C901 - a command table
        if line.startswith("?"):
            return self._query(line[1:].strip())
        m = re.match(r"^VEL\((\d+)\)\s*=\s*(\S+)$", line)
        if m:
            self.vel[int(m.group(1))] = float(m.group(2))
            return []
        word, _, rest = line.partition(" ")
        word = word.upper()
        cmd, _, switches = word.partition("/")
        if cmd in ("ENABLE", "DISABLE", "FCLEAR", "HALT", "KILL", "GO", "ENDS"):
            axes, _ = self._axes(rest)
            if cmd == "ENABLE":
                if any(self.fault[a] for a in axes):
                    raise _Err(3002)
                self.enabled[axes] = True
            elif cmd == "DISABLE":
                self._kill(axes)
                self.enabled[axes] = False
            elif cmd == "FCLEAR":
                self.fault[axes] = 0
            elif cmd in ("HALT", "KILL"):
                self._kill(axes)
            elif cmd == "GO":
                if self.path_axes is None:
                    raise _Err(3003)
                self.path_go = time.monotonic()
            elif cmd == "ENDS":
                if self.path_axes is None:
                    raise _Err(3003)
                self.path_ended = True
            return []
        if cmd == "PTP":
            axes, vals = self._axes(rest)
            if len(vals) != len(axes):
                raise _Err(1001)
            self._require_enabled(axes)
            if self.path_axes is not None:
                raise _Err(3003)
            for a, v in zip(axes, vals, strict=True):
                self._ptp[a] = v
            return []
        if cmd == "PATH":
            axes, vals = self._axes(rest)
            self._require_enabled(axes)
            if self.path_axes is not None or "T" not in switches or len(vals) != 1:
                raise _Err(3003 if self.path_axes is not None else 1001)
            self.path_axes, self.path_dt = axes, vals[0] / 1000.0
            self.path_points, self.path_ended = [], False
            self.path_start = self.rpos[axes].copy()
            self.path_go = None if "W" in switches else time.monotonic()
            return []
        if cmd == "POINT":
            axes, vals = self._axes(rest)
            if self.path_axes is None or axes != self.path_axes or len(vals) != len(axes):
                raise _Err(3003)
            consumed = 0 if self.path_go is None else int(
                (time.monotonic() - self.path_go) / self.path_dt)
            if len(self.path_points) - consumed >= self.buffer_points:
                raise _Err(3004)
            self.path_points.append(np.array(vals))
            return []
        if cmd == "DC":
            parts = [p.strip() for p in rest.split(",")]
            name, n, period = parts[0], int(parts[1]), float(parts[2]) / 1000.0
            vars_ = []
            for v in parts[3:]:
                mm = re.match(r"^(FPOS|RPOS)\((\d+)\)$", v)
                if mm is None:
                    raise _Err(1001)
                vars_.append((mm.group(1), int(mm.group(2))))
            self.arrays[name] = np.full((len(vars_), n), np.nan)
            self._dc = {"array": name, "vars": vars_, "period": period, "n": 0,
                        "next": time.monotonic()}
            return []
        raise _Err(1001)

    def handle_line(self, cid: int, line: str) -> bytes:
        with self.lock:
            self.log.append((cid, line))
            if line.upper().startswith("POINT") and self.drop_after_points is not None:
                self.points_received += 1
                if self.points_received >= self.drop_after_points:
                    self.drop_after_points = None
                    raise ConnectionAbortedError("drop_after_points")
            try:
                out = self._command(line)
            except _Err as exc:
                return f"?{exc.code}\r".encode()
            except (ValueError, IndexError):
                return b"?1001\r"
            return "".join(s + "\r" for s in out).encode() + b":"

    def _serve(self, conn: socket.socket, cid: int) -> None:
        buf = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([conn], [], [], 0.05)
            if not ready or self.stalled(cid):
                continue
            data = conn.recv(65536)
            if not data:
                break
            buf += data
            while b"\r" in buf:
                raw, buf = buf.split(b"\r", 1)
                line = raw.decode("ascii", errors="replace").strip()
                if line:
                    conn.sendall(self.handle_line(cid, line))


class _Err(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code
