"""Stream a long trajectory file to the simulated controller in bounded memory.

Run: ``.venv/bin/python examples/stream_long_file.py [--seconds 300] [--rate 100] [--out DIR]``.

The trajectory is planned straight to a Parquet file (``plan_to_file``), certified chunk by
chunk (``certify_file``: validated and digested in one pass, bound to the file's size and
mtime) and streamed from the file lazily; the peak RSS printed at the end does not grow with
``--seconds``.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
from pathlib import Path

import numpy as np

from hexview.controllers.simulated import SimulatedController
from hexview.geometry import default_geometry
from hexview.recording import recording_info
from hexview.trajectory import (
    MotionLimits,
    certify_file,
    load_waypoints_csv,
    plan_chain,
    plan_to_file,
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--rate", type=float, default=100.0, help="stream rate, Hz")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp())
    geom = default_geometry()
    square, _ = load_waypoints_csv(Path(__file__).parent / "data" / "waypoints_square.csv")
    lap = plan_chain(square, MotionLimits(velocity=1.0)).duration
    laps = max(1, int(np.ceil(args.seconds / lap)))  # go round the square until long enough
    loop = np.vstack([square[:-1]] * laps + [square[-1:]])
    traj = out / "traj.parquet"
    plan_to_file(geom, plan_chain(loop, MotionLimits(velocity=1.0)), traj)

    cert = certify_file(geom, traj)  # one pass: validation + digests, chunk by chunk
    print(f"{traj}: {cert.report.summary()}; digest {cert.digest[:16]}…, "
          f"{len(cert.chunk_digests)} chunks")
    ctl = SimulatedController(geom, external_metrology=True)
    ctl.connect()
    rec = out / "rec.parquet"
    res = ctl.stream(cert, rate_hz=args.rate, out=rec, realtime=False)
    ctl.disconnect()
    print(res.summary())
    print(f"{rec}: {recording_info(rec)[2]} rows; peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
