"""The GCS mock's beamline features (issue 18), kept apart from :mod:`gcs_server` so that its
command table stays small: wave tables and generators, a servo model with a first-order lag,
the data recorder it fills, user coordinate systems and trigger outputs.

:class:`BeamlineState` holds the state; :func:`handle` answers its commands (it returns
:data:`NOT_MINE` for any other command); :func:`servo_tick` advances the servo model in
simulated servo cycles. ``GCSMockServer`` calls these three hooks and converts ``MOV`` /
``POS?`` / ``MOV?`` values through :func:`zero_from_cs` / :func:`cs_from_zero` while a user
coordinate system is enabled.

Model (what the real controller does is listed as unverified in docs/controllers.md):

* wave table ``t`` holds floats set with ``WAV t X|& PNT first n v1 … vn`` (``X`` clears);
  ``WMS?`` reports ``wave_points`` per table, ``WAV? t 1`` its length; ``WSL g t`` connects
  generator ``g`` (1..6 = X..W) to table ``t``; ``WGC g n`` sets cycles (only 1 is modelled);
  ``WTR? g`` reports the table rate (servo cycles per point); ``WGO g 1 …`` starts the
  listed generators at the same servo cycle, ``WGO g 0`` stops them; ``#9`` reports which run.
* servo: every ``servo_cycle_s`` of wall time one cycle runs: the running generators set the
  target of their axis to table point ``cycle // table_rate`` (in the enabled coordinate
  system), and the real position follows the target with ``y += α (u − y)``,
  ``α = dt / (tau + dt)`` — the backward-Euler first-order lag that trails a ramp of speed v by
  exactly ``tau·v``. ``servo_tau_s = 0`` means the real position equals the target.
* recorder: ``DRC ch src opt`` (opt 1 target, 2 real position of axis ``src``), ``RTR n``
  (record every n-th cycle), ``DRT 0 9 0`` (trigger: wave generator start; the only trigger
  modelled); ``DRL? ch`` points recorded, ``DRR? first n ch …`` answers in the GCS data
  format (``# key = value`` header with ``SAMPLE_TIME``, ``# END_HEADER``, one line per
  point). Real positions get Gaussian noise ``noise_mm`` (seeded) in the recorder only.
* coordinate systems: ``KSD name X x Y y …`` defines one (offset and PI-convention rotation of
  the user frame relative to the platform frame at the pivot), ``KLN child parent`` (parent
  ZERO only), ``KEN name`` enables (``KEN ZERO`` disables), ``KRM name`` removes, ``KET?``
  answers ``KSD=name`` or ``KSD=ZERO``, ``KLT?`` one tab-separated line per system. With
  ``S`` enabled a commanded pose ``q`` in S moves the platform to ``P = T_S · Q · T_S⁻¹``
  (``T_S`` the frame's transform): rotations turn about the frame's origin, translations go
  along its axes.
* triggers: ``CTO line 3 9`` selects the generator-pulse trigger mode for a line, ``TWC``
  clears all trigger points, ``TWS line point switch …`` sets them (2 = line high at that
  point, 3 = low, the values seen in public beamline code); every level change during a wave
  is appended to ``trigger_log`` as ``(line, point, level)`` (1-based points).
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field
from typing import Any

AXES = ("X", "Y", "Z", "U", "V", "W")
NOT_MINE = object()


@dataclass
class BeamlineState:
    """State of the beamline features of the mock (see the module docstring)."""

    servo_cycle_s: float = 1e-3
    table_rate: int = 1
    wave_points: int = 100_000
    recorder_points: int = 200_000
    servo_tau_s: float = 0.0
    noise_mm: float = 0.0
    seed: int = 0
    tables: dict[int, list[float]] = field(default_factory=dict)
    wsl: dict[int, int] = field(default_factory=dict)
    wgc: dict[int, int] = field(default_factory=dict)
    running: set[int] = field(default_factory=set)
    wave_cycle0: int = 0
    cycle: int = 0
    t0: float | None = None
    active: bool = False
    real: list[float] = field(default_factory=lambda: [0.0] * 6)
    rtr: int = 1
    drc: dict[int, tuple[str, int]] = field(default_factory=dict)
    drt: int = 0
    rec_on: bool = False
    rec_cycle0: int = 0
    rec: dict[int, list[float]] = field(default_factory=dict)
    frames: dict[str, list[float]] = field(default_factory=dict)
    parents: dict[str, str] = field(default_factory=dict)
    enabled: str = "ZERO"
    cto: dict[int, dict[int, float]] = field(default_factory=dict)
    tws: dict[int, dict[int, int]] = field(default_factory=dict)
    trigger_log: list[tuple[int, int, int]] = field(default_factory=list)
    target_log: list[tuple[int, list[float]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._frame_key: tuple | None = None
        self._frame_val: tuple = ()
        self.target_cs: list[float] = [0.0] * 6


# -- rotation helpers (PI convention R = Rx(U)·Ry(V)·Rz(W)) -------------------------------------
def _rot(u: float, v: float, w: float) -> list[list[float]]:
    a, b, c = (math.radians(x) for x in (u, v, w))
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), \
        math.sin(c)
    return [[cb * cc, -cb * sc, sb],
            [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
            [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb]]


def _uvw(r: list[list[float]]) -> list[float]:
    u = math.atan2(-r[1][2], r[2][2])
    v = math.asin(max(-1.0, min(1.0, r[0][2])))
    w = math.atan2(-r[0][1], r[0][0])
    return [math.degrees(u), math.degrees(v), math.degrees(w)]


def _mul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _tr(a: list[list[float]]) -> list[list[float]]:
    return [[a[j][i] for j in range(3)] for i in range(3)]


def _apply(a: list[list[float]], v: list[float]) -> list[float]:
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


def _frame(st: BeamlineState) -> tuple[list[list[float]], list[list[float]], list[float]]:
    """(R_S, R_Sᵀ, origin) of the enabled system, cached (the servo loop converts often)."""
    f = st.frames[st.enabled]
    key = (st.enabled, tuple(f))
    if st._frame_key != key:
        rs = _rot(*f[3:])
        st._frame_key, st._frame_val = key, (rs, _tr(rs), list(f[:3]))
    return st._frame_val


def zero_from_cs(st: BeamlineState, q: list[float]) -> list[float]:
    """Platform pose in ZERO (X..W) for a pose ``q`` commanded in the enabled system."""
    if st.enabled == "ZERO":
        return list(q)
    rs, rst, o = _frame(st)
    rp = _mul(_mul(rs, _rot(*q[3:])), rst)
    rsq, rpo = _apply(rs, q[:3]), _apply(rp, o)
    t = [o[i] + rsq[i] - rpo[i] for i in range(3)]
    return t + _uvw(rp)


def cs_from_zero(st: BeamlineState, p: list[float]) -> list[float]:
    """Inverse of :func:`zero_from_cs`."""
    if st.enabled == "ZERO":
        return list(p)
    rs, rst, o = _frame(st)
    rp = _rot(*p[3:])
    rq = _mul(_mul(rst, rp), rs)
    rpo = _apply(rp, o)
    t = _apply(rst, [p[i] - o[i] + rpo[i] for i in range(3)])
    return t + _uvw(rq)


# -- servo model -----------------------------------------------------------------------------
def _record(st: BeamlineState) -> None:
    if not st.rec_on or (st.cycle - st.rec_cycle0 - 1) % st.rtr:
        return
    if any(len(v) >= st.recorder_points for v in st.rec.values()):
        st.rec_on = False
        return
    real_cs = cs_from_zero(st, st.real)
    tgt_cs = st.target_cs
    for ch, (axis, opt) in st.drc.items():
        i = AXES.index(axis)
        if opt == 1:
            st.rec.setdefault(ch, []).append(tgt_cs[i])
        else:
            noise = st._rng.gauss(0.0, st.noise_mm) if st.noise_mm > 0 else 0.0
            st.rec.setdefault(ch, []).append(real_cs[i] + noise)


def _triggers(st: BeamlineState, point: int) -> None:
    for line, points in st.tws.items():
        if st.cto.get(line, {}).get(3) != 9:
            continue
        sw = points.get(point)
        if sw in (2, 3):
            st.trigger_log.append((line, point, 1 if sw == 2 else 0))


def servo_tick(server: Any, now: float) -> bool:
    """Run the servo cycles due by ``now``; True while the servo model drives the axes (the
    mock's plain ``VLS`` mover then stands still)."""
    st: BeamlineState = server.beamline
    if not st.active:
        return False
    assert st.t0 is not None
    due = int((now - st.t0) / st.servo_cycle_s)
    tau, dt = st.servo_tau_s, st.servo_cycle_s
    alpha = 1.0 if tau <= 0 else dt / (tau + dt)
    while st.cycle < due:
        st.cycle += 1
        if st.running:
            k = (st.cycle - st.wave_cycle0 - 1) // st.table_rate
            lengths = [len(st.tables.get(st.wsl.get(g, 0), [])) for g in st.running]
            n = min(lengths) if lengths else 0
            if k >= n:
                st.running.clear()  # one cycle (WGC 1): the generators stop at the last point
            else:
                for g in st.running:
                    st.target_cs[g - 1] = st.tables[st.wsl[g]][k]
                server.target = zero_from_cs(st, st.target_cs)
                st.target_log.append((k, list(server.target)))
                if (st.cycle - st.wave_cycle0 - 1) % st.table_rate == 0:
                    _triggers(st, k + 1)
        st.real = [y + alpha * (u - y) for y, u in zip(st.real, server.target, strict=True)]
        _record(st)
        settled = max(abs(a - b) for a, b in zip(st.real, server.target, strict=True)) < 1e-9
        if not st.running and settled:
            st.active = False
            st.rec_on = False
            st.real = list(server.target)
            break
    server.pos = list(st.real)
    return True


def stop_generators(server: Any) -> None:
    """STP / HLT / #24: generators stop, the target is held where the real position is."""
    st: BeamlineState = server.beamline
    st.running.clear()
    if st.active:
        server.target = list(st.real)
        st.target_cs = cs_from_zero(st, st.real)


def _start(server: Any, gens: list[int]) -> None:
    st: BeamlineState = server.beamline
    now = time.monotonic()
    if not st.active:
        st.t0, st.cycle, st.real = now, 0, list(server.pos)
        st.active = True
    st.wave_cycle0 = st.cycle
    st.target_cs = cs_from_zero(st, server.target)
    st.running |= set(gens)
    if st.drt == 9:
        st.rec_on, st.rec_cycle0, st.rec = True, st.cycle, {ch: [] for ch in st.drc}


# -- commands --------------------------------------------------------------------------------
def _ints(args: list[str]) -> list[int] | None:
    try:
        return [int(a) for a in args]
    except ValueError:
        return None


def _pairs(server: Any, args: list[str]) -> list[tuple[int, int]] | None:
    vals = _ints(args)
    if vals is None or len(vals) % 2 or not vals:
        server._set_error(1)
        return None
    return list(zip(vals[::2], vals[1::2], strict=True))


def _wave(server: Any, cmd: str, args: list[str]) -> Any:
    st: BeamlineState = server.beamline
    if cmd == "WAV":  # WAV t X|& PNT first n v1 … vn
        if len(args) < 5 or args[2].upper() != "PNT" or args[1] not in ("X", "&"):
            server._set_error(1)
            return None
        try:
            table, first, n = int(args[0]), int(args[3]), int(args[4])
            values = [float(v) for v in args[5:]]
        except ValueError:
            server._set_error(1)
            return None
        if len(values) != n or first < 1:
            server._set_error(1)
            return None
        if any(g in st.running and st.wsl.get(g) == table for g in st.wsl):
            server._set_error(73)  # table in use by a running generator
            return None
        data = [] if args[1] == "X" else st.tables.get(table, [])
        if first - 1 != len(data):
            server._set_error(1)  # only contiguous appends are modelled
            return None
        if len(data) + n > st.wave_points:
            server._set_error(17)  # parameter out of range
            return None
        st.tables[table] = data + values
        return None
    if cmd == "WMS?":
        ids = _ints(args) or list(range(1, 7))
        return server._lines([f"{t}={st.wave_points}" for t in ids])
    if cmd == "WAV?":  # WAV? t 1 → number of points
        vals = _ints(args) or []
        tables = vals[::2] or sorted(st.tables)
        return server._lines([f"{t} 1={len(st.tables.get(t, []))}" for t in tables])
    if cmd == "WTR?":
        ids = _ints(args) or list(range(1, 7))
        return server._lines([f"{g}={st.table_rate} 0" for g in ids])
    if cmd in ("WSL", "WGC"):
        pairs = _pairs(server, args)
        if pairs is not None:
            (st.wsl if cmd == "WSL" else st.wgc).update(pairs)
        return None
    if cmd == "WGO":
        pairs = _pairs(server, args)
        if pairs is None:
            return None
        start = [g for g, m in pairs if m & 1]
        stop = [g for g, m in pairs if not m & 1]
        for g in stop:
            st.running.discard(g)
        if start:
            if any(not st.tables.get(st.wsl.get(g, 0)) for g in start):
                server._set_error(1)
                return None
            _start(server, start)
        return None
    if cmd == "WGO?":
        ids = _ints(args) or list(range(1, 7))
        return server._lines([f"{g}={1 if g in st.running else 0}" for g in ids])
    return NOT_MINE


def _recorder(server: Any, cmd: str, args: list[str]) -> Any:
    st: BeamlineState = server.beamline
    if cmd == "DRC":
        if len(args) % 3 or not args:
            server._set_error(1)
            return None
        for ch, src, opt in zip(args[::3], args[1::3], args[2::3], strict=True):
            if src.upper() in AXES and opt in ("1", "2"):
                st.drc[int(ch)] = (src.upper(), int(opt))
            else:
                st.drc.pop(int(ch), None)
        return None
    if cmd == "RTR":
        st.rtr = max(1, int(args[0]))
        return None
    if cmd == "RTR?":
        return f"{st.rtr}\n"
    if cmd == "DRT":
        st.drt = int(args[1]) if len(args) >= 2 else 0
        return None
    if cmd == "DRL?":
        ids = _ints(args) or sorted(st.drc)
        return server._lines([f"{c}={len(st.rec.get(c, []))}" for c in ids])
    if cmd == "DRR?":  # DRR? first n ch …
        vals = _ints(args)
        if vals is None or len(vals) < 3:
            server._set_error(1)
            return None
        first, n, chans = vals[0], vals[1], vals[2:]
        cols = [st.rec.get(c, [])[first - 1:first - 1 + n] for c in chans]
        rows = min(len(c) for c in cols)
        head = ["# REM hexview GCS mock data recorder", "# VERSION = 1", "# TYPE = 1",
                "# SEPARATOR = 32", f"# DIM = {len(chans)}",
                f"# SAMPLE_TIME = {st.servo_cycle_s * st.rtr:.9g}", f"# NDATA = {rows}"]
        head += [f"# NAME{i} = {st.drc.get(c, ('?', 0))[0]}_{st.drc.get(c, ('?', 0))[1]}"
                 for i, c in enumerate(chans)]
        head.append("# END_HEADER")
        body = [" ".join(f"{col[r]:.12g}" for col in cols) for r in range(rows)]
        return server._lines(head + body)
    return NOT_MINE


def _frames(server: Any, cmd: str, args: list[str]) -> Any:
    st: BeamlineState = server.beamline
    if cmd == "KSD":
        if len(args) < 3 or len(args) % 2 == 0:
            server._set_error(1)
            return None
        name, vals = args[0].upper(), st.frames.get(args[0].upper(), [0.0] * 6)
        vals = list(vals)
        for a, v in zip(args[1::2], args[2::2], strict=True):
            if a.upper() not in AXES:
                server._set_error(15)
                return None
            vals[AXES.index(a.upper())] = float(v)
        if name == st.enabled:
            server._set_error(1)  # an enabled system cannot be redefined (modelled)
            return None
        st.frames[name] = vals
        return None
    if cmd == "KLN":
        if len(args) != 2 or args[0].upper() not in st.frames or args[1].upper() != "ZERO":
            server._set_error(1)
            return None
        st.parents[args[0].upper()] = "ZERO"
        return None
    if cmd == "KEN":
        name = args[0].upper() if args else ""
        if name not in ("ZERO", "0") and name not in st.frames:
            server._set_error(1)
            return None
        if server.moving or st.running:
            server._set_error(1)
            return None
        # the platform stays where it is: only the coordinates it is described in change
        st.enabled = "ZERO" if name in ("ZERO", "0") else name
        return None
    if cmd == "KRM":
        name = args[0].upper() if args else ""
        if name not in st.frames or name == st.enabled:
            server._set_error(1)
            return None
        del st.frames[name]
        st.parents.pop(name, None)
        return None
    if cmd == "KET?":
        return f"KSD={st.enabled}\n"
    if cmd == "KLT?":
        lines = ["Name=ZERO\tX=0\tY=0\tZ=0\tU=0\tV=0\tW=0\tEndCoordinateSystem=ZERO"]
        for name, v in st.frames.items():
            vals = "\t".join(f"{a}={x:.9g}" for a, x in zip(AXES, v, strict=True))
            lines.append(f"Name={name}\t{vals}\tEndCoordinateSystem={name}")
        return server._lines(lines)
    return NOT_MINE


def _trigger_cmds(server: Any, cmd: str, args: list[str]) -> Any:
    st: BeamlineState = server.beamline
    if cmd == "CTO":
        if len(args) % 3 or not args:
            server._set_error(1)
            return None
        for line, par, val in zip(args[::3], args[1::3], args[2::3], strict=True):
            st.cto.setdefault(int(line), {})[int(par)] = float(val)
        return None
    if cmd == "TWC":
        st.tws.clear()
        return None
    if cmd == "TWS":
        vals = _ints(args)
        if vals is None or len(vals) % 3 or not vals:
            server._set_error(1)
            return None
        for line, point, sw in zip(vals[::3], vals[1::3], vals[2::3], strict=True):
            st.tws.setdefault(line, {})[point] = sw
        return None
    return NOT_MINE


def handle(server: Any, cmd: str, args: list[str]) -> Any:
    """Answer a beamline command (None for set commands), or :data:`NOT_MINE`."""
    for fn in (_wave, _recorder, _frames, _trigger_cmds):
        out = fn(server, cmd, args)
        if out is not NOT_MINE:
            return out
    return NOT_MINE
