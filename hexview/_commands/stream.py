"""``hexview stream``: validate a trajectory, stream it to a controller, record everything."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hexview._commands.common import add_geometry_options, geometry_from_args, geometry_metadata


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stream",
        help="stream a validated trajectory to a controller (sim://, pi://, sym://, acs://)",
        description="Validate TRAJ.csv for the geometry, connect to the controller, stream the "
        "trajectory with every setpoint re-checked by the adapter (stroke, inclination, leg "
        "speed), a watchdog, and a recording (DESIGN.md §3) fsync'ed once per block. Ctrl-C "
        "is an emergency stop. Exit code 0 = completed, 1 = stopped by a fault, 130 = Ctrl-C.",
    )
    p.add_argument("trajectory", type=Path, metavar="TRAJ.csv",
                   help="trajectory CSV (t, cmd_x..cmd_rz), e.g. from hexview plan")
    p.add_argument("--controller", default="sim://", metavar="URL",
                   help="sim:// (simulated servo), pi://HOST[:PORT] (PI C-887, port 50000), "
                   "sym://HOST[:PORT] (Symétrie Alpha+, telnet 23) or acs://HOST[:PORT] (ACS "
                   "SPiiPlus, 701); default sim://")
    p.add_argument("--out", type=Path, metavar="REC.csv", help="recording CSV to write")
    add_geometry_options(p)
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="setpoint rate (default: 1000 Hz for sim:// and acs://, 50 Hz for "
                   "pi://, 10 Hz for sym://)")
    p.add_argument("--max-leg-speed", type=float, default=10.0, metavar="MM_S",
                   help="safety limit on leg speed between setpoints, mm/s (default 10)")
    p.add_argument("--leg-velocity", type=float, metavar="MM_S",
                   help="leg-velocity limit of the validation (default: --max-leg-speed)")
    p.add_argument("--watchdog", type=float, metavar="S",
                   help="stop if no setpoint for this long, s (default max(0.25, 10/rate))")
    p.add_argument("--velocity", type=float, metavar="MM_S",
                   help="set at connect: pi:// VLS, acs:// VEL of PTP moves (default 10 mm/s "
                   "for both), sym:// C_CFG_SPEED in mm/s and deg/s (default: the "
                   "controller's own setting is kept)")
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="network controllers: I/O timeout of one exchange, s (default 1)")
    p.add_argument("--approach", action="store_true",
                   help="first move slowly from where the machine is to the trajectory's start")
    p.add_argument("--realtime", action="store_true",
                   help="sim://: pace the stream on the wall clock (default: as fast as possible)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from hexview._commands.common import UserError
    from hexview.controllers import ControllerFault, SafetyLimits, approach, connect_url
    from hexview.recording import RecordingError
    from hexview.trajectory import ValidationLimits, certify, load_trajectory_csv

    geom = geometry_from_args(args)
    if args.max_leg_speed is not None and not args.max_leg_speed > 0:
        raise UserError("--max-leg-speed must be > 0")
    is_sim = args.controller.startswith("sim")
    scheme = args.controller.partition("://")[0]
    rate = args.rate or {"sim": 1000.0, "acs": 1000.0, "sym": 10.0}.get(scheme, 50.0)
    # ACS: the controller interpolates a buffered path; read feedback at about 50 Hz
    feedback_every = max(1, round(rate / 50.0)) if scheme == "acs" else 1
    if not rate > 0:
        raise UserError("--rate must be > 0")
    try:
        traj = load_trajectory_csv(args.trajectory)
    except (RecordingError, OSError) as exc:
        raise UserError(str(exc)) from None
    vlim = ValidationLimits(leg_velocity=args.leg_velocity or args.max_leg_speed)
    vt = certify(geom, traj, vlim)
    if not vt.feasible:
        raise UserError(f"{args.trajectory}: not streamed, validation failed: "
                        f"{vt.report.summary()}")
    limits = SafetyLimits(max_leg_speed=args.max_leg_speed)
    options: dict = {"limits": limits}
    if not is_sim:
        options["timeout"] = args.timeout
        if args.velocity is not None:
            options["velocity"] = args.velocity
    try:
        ctl = connect_url(args.controller, geom, **options)
    except (ValueError, ImportError) as exc:
        raise UserError(str(exc)) from None
    try:
        ctl.connect()
    except Exception as exc:  # noqa: BLE001 - any connect failure is the user's to fix
        msg = str(exc)
        if "cannot connect" not in msg:
            msg = f"cannot connect to {args.controller}: {msg}"
        raise UserError(msg) from None
    realtime = (not is_sim) or args.realtime
    say = print
    result = None
    try:
        fb = ctl.read_feedback()
        start = np.asarray(traj.poses[0])
        here = fb.meas_pose if fb.meas_pose is not None else start
        gap = float(np.abs(np.asarray(here) - start).max())
        if gap > 1e-3:
            if not args.approach:
                raise UserError(
                    f"the machine is at {np.round(here, 4).tolist()}, the trajectory starts at "
                    f"{start.tolist()} (differs by {gap:.4g} mm/deg): pass --approach to move "
                    "there first")
            say(f"approaching the start pose ({gap:.4g} mm/deg away) …", file=sys.stderr)
            ap = approach(ctl, start, rate_hz=min(rate, 100.0), realtime=realtime)
            if not ap.completed:
                say(f"hexview stream: approach stopped: {ap.summary()}", file=sys.stderr)
                return 1
        meta = {"source": str(args.trajectory)}
        if args.geometry:
            meta["geometry"] = geometry_metadata(args.geometry, args.out)
        result = ctl.stream(vt, rate_hz=rate, out=args.out, metadata=meta, realtime=realtime,
                            watchdog_timeout=args.watchdog, feedback_every=feedback_every)
    except ControllerFault as exc:
        say(f"hexview stream: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # outside the loop (approach / connect): still an e-stop
        fault = ctl.estop("interrupted by Ctrl-C")
        say(f"hexview stream: e-stop: {fault.describe()}", file=sys.stderr)
        return 130
    finally:
        ctl.disconnect()
    rec = f"; recording {args.out} ({result.rows} rows)" if args.out else ""
    if result.interrupted:
        say(f"hexview stream: e-stop (Ctrl-C): {result.summary()}{rec}", file=sys.stderr)
        return 130
    if not result.completed:
        say(f"hexview stream: {result.summary()}{rec}", file=sys.stderr)
        return 1
    say(f"{result.summary()}{rec}")
    return 0
