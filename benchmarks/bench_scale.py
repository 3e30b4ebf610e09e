"""Throughput of the studies on dask.distributed: evaluations/s with 1 and 2 workers.

Run: ``.venv/bin/python benchmarks/bench_scale.py [--samples 1200] [--designs 800] [--repeats 3]``.

For each study (tolerance samples, sweep designs) it times a serial in-process loop and a
LocalCluster of 1 and of 2 single-threaded worker processes (started before the clock starts),
each writing its Parquet parts to a fresh folder, interleaved and repeated (best of N), and
prints evaluations/s and the scaling efficiency ``rate(2 workers) / (2 · rate(1 worker))``.
It also prints the CPU time per evaluation (this process for the serial loop, the sum over the
worker processes for a cluster), which does not depend on the machine's load, and the load
average: on a shared machine the other processes take their share of the cores, and the wall
clock rates and their ratio show that share, not the engine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import hexview as hv
from hexview.studies import Execution, run_study
from hexview.studies.sweep import evaluate_sweep, load_sweep_spec
from hexview.studies.tolerance import evaluate_tolerance, tolerance_config

ROOT = Path(__file__).resolve().parent.parent


def _cpu(ex: Execution) -> float:
    """CPU seconds used so far by the processes that evaluate (this one, or the workers)."""
    if ex.client is None:
        return time.process_time()
    return sum(ex.client.run(time.process_time).values())


def _timed(name, evaluate, cfg, n, ex) -> tuple[float, float]:
    """(evaluations per wall second, CPU ms per evaluation)."""
    with tempfile.TemporaryDirectory() as d:
        c0, t0 = _cpu(ex), time.perf_counter()
        run_study(name, evaluate, cfg, n, d, ex)
        wall = time.perf_counter() - t0
        return n / wall, (_cpu(ex) - c0) / n * 1e3


def main() -> None:
    from dask.distributed import Client, LocalCluster

    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1200, help="tolerance samples per run")
    ap.add_argument("--designs", type=int, default=800, help="random designs per run")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = ap.parse_args()
    geom = hv.default_geometry()
    tol = tolerance_config(geom, joints_sigma_um=10, stroke_sigma_mm=0.05, workspace_step=1.0)
    sweep = load_sweep_spec(ROOT / "examples" / "data" / "sweep_classic.toml")
    sweep = {**sweep, "mode": "random", "samples": args.designs,
             "vary": {k: v[:2] for k, v in sweep["vary"].items()}}
    print(f"cores: {os.cpu_count()}, load average before: "
          + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    kw = {"threads_per_worker": 1, "processes": True, "host": "127.0.0.1",
          "dashboard_address": None}
    with LocalCluster(n_workers=1, **kw) as k1, Client(k1) as c1, \
            LocalCluster(n_workers=2, **kw) as k2, Client(k2) as c2:
        for name, ev, cfg, n in (("tolerance", evaluate_tolerance, tol, args.samples),
                                 ("sweep", evaluate_sweep, sweep, args.designs)):
            ev(cfg, 0, 3)  # compile / load the kernel cache here too
            t0 = time.process_time()
            ev(cfg, 0, 20)
            per = (time.process_time() - t0) / 20
            chunk = max(1, round(1.0 / per))  # tasks of ~1 s of CPU, as the engine picks them
            for c in (c1, c2):  # warm the workers (imports, kernel cache) outside the clock
                c.run(ev, cfg, 0, 2)
            runs = {"serial": Execution(scheduler="serial", chunk=chunk, progress=False),
                    "1 worker": Execution(client=c1, chunk=chunk, progress=False),
                    "2 workers": Execution(client=c2, chunk=chunk, progress=False)}
            best = dict.fromkeys(runs, 0.0)
            cpu = dict.fromkeys(runs, float("inf"))
            for _ in range(args.repeats):  # interleaved, so a load change hits all three
                for label, ex in runs.items():
                    rate, ms = _timed(name, ev, cfg, n, ex)
                    best[label], cpu[label] = max(best[label], rate), min(cpu[label], ms)
            print(f"{name:9s}: {n} evaluations, chunk {chunk} ({per * 1e3:.1f} ms CPU each), best "
                  f"of {args.repeats}: " + " | ".join(f"{k} {v:6.1f}/s" for k, v in best.items())
                  + f" | scaling efficiency {best['2 workers'] / (2 * best['1 worker']):.2f}")
            print("           CPU per evaluation: " + " | ".join(
                f"{k} {v:5.1f} ms" for k, v in cpu.items()))
    print("load average after: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
