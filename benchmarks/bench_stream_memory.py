"""Peak memory of ``hexview stream`` to ``sim://`` for trajectories of different lengths.

Run: ``.venv/bin/python benchmarks/bench_stream_memory.py [--minutes 1 10 60] [--rate 100]
[--in-memory [MAX_MIN]] [--out DIR] [--json FILE]``.

For each duration: random feasible waypoints (the workload of ``bench_long.py``), ``hexview
plan`` to a 2 kHz Parquet trajectory, then ``hexview stream TRAJ --controller sim:// --rate R
--out REC`` in its own child process; its wall time, CPU time and peak RSS (``ru_maxrss`` from
``os.wait4`` of that child) are reported. sim:// is not paced by the wall clock (no
``--realtime``): each setpoint advances the simulated servo by ``servo rate / R`` ticks, so
the stream runs as fast as the CPU allows. The trajectory file is read and validated whole
(every 2 kHz sample) whatever ``R``; a lower ``R`` only means fewer setpoints.
``--in-memory`` also streams each trajectory through the in-memory API (``certify`` of
``load_trajectory_csv``, what ``hexview stream`` did before the file was read lazily) for
comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_long import MAX_VELOCITY, waypoints_for  # noqa: E402

HEXVIEW = [sys.executable, "-m", "hexview.cli"]
IN_MEMORY = """
import sys
from hexview.controllers.simulated import SimulatedController
from hexview.geometry import default_geometry
from hexview.trajectory import ValidationLimits, certify, load_trajectory_csv
geom = default_geometry()
vt = certify(geom, load_trajectory_csv(sys.argv[1]), ValidationLimits(leg_velocity=10.0))
ctl = SimulatedController(geom)
ctl.connect()
print(ctl.stream(vt, rate_hz=float(sys.argv[2]), out=sys.argv[3], realtime=False).summary())
"""


def measure(cmd: list[str], log: Path) -> dict:
    """Run ``cmd`` as a child; its wall time, CPU time, peak RSS (GB) and exit status."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
        _, status, ru = os.wait4(proc.pid, 0)  # this child's own resource usage
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": ru.ru_utime + ru.ru_stime,
            "peak_rss_gb": ru.ru_maxrss / 2**20, "returncode": proc.returncode,
            "output": log.read_text()[-600:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0, 60.0])
    ap.add_argument("--rate", type=float, default=100.0, help="stream rate, Hz (default 100)")
    ap.add_argument("--recording", default="parquet", choices=("parquet", "csv"))
    ap.add_argument("--in-memory", type=float, nargs="?", const=float("inf"), metavar="MAX_MIN",
                    help="also stream through the in-memory API, for comparison (only the "
                    "durations up to MAX_MIN minutes: it takes ~1 GB per 10 min)")
    ap.add_argument("--out", type=Path, help="keep the files here (default: a temp dir)")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    args = ap.parse_args()
    from hexview.recording import recording_info
    from hexview.trajectory import save_waypoints_csv

    results = []
    print(f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; stream rate "
          f"{args.rate:g} Hz", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        d = args.out or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        for minutes in args.minutes:
            tag = f"{minutes:g}min"
            wp, traj = d / f"wp_{tag}.csv", d / f"traj_{tag}.parquet"
            save_waypoints_csv(wp, waypoints_for(minutes / 60.0))
            r = measure(HEXVIEW + ["plan", str(wp), "--out", str(traj), "--max-velocity",
                                   ",".join(map(str, MAX_VELOCITY))], d / f"plan_{tag}.log")
            if r["returncode"] != 0:
                raise RuntimeError(r["output"])
            rec = d / f"rec_{tag}.{args.recording}"
            runs = [("hexview stream", HEXVIEW + ["stream", str(traj), "--rate", f"{args.rate:g}",
                                                  "--out", str(rec)])]
            if args.in_memory is not None and minutes <= args.in_memory:
                runs.append(("in-memory API", [sys.executable, "-c", IN_MEMORY, str(traj),
                                               f"{args.rate:g}", str(d / f"mem_{tag}.parquet")]))
            for name, cmd in runs:
                r = measure(cmd, d / f"{name.split()[0]}_{tag}.log")
                r.update(minutes=minutes, how=name, samples=recording_info(traj)[2],
                         rate_hz=args.rate, command=cmd[2:] if name.startswith("hexview")
                         else ["python", "-c", "IN_MEMORY", *cmd[3:]])
                results.append(r)
                status = "ok" if r["returncode"] == 0 else f"exit {r['returncode']}"
                print(f"{minutes:6g} min {r['samples']:>9d} samples  {name:15s} "
                      f"{r['wall_s']:7.1f} s wall {r['cpu_s']:7.1f} s CPU  peak RSS "
                      f"{r['peak_rss_gb']:.3f} GB  {status}", flush=True)
                if r["returncode"] != 0:
                    print("   " + r["output"].strip().replace("\n", "\n   "), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
