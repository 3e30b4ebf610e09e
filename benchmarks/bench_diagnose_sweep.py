"""Injection–recovery sweep of ``hexview diagnose`` on the simulated controller (larger than CI).

Usage::

    .venv/bin/python benchmarks/bench_diagnose_sweep.py --seeds 1000:1020      # development set
    .venv/bin/python benchmarks/bench_diagnose_sweep.py --seeds 0:20 --kinds tracking,survey
    .venv/bin/python benchmarks/bench_diagnose_sweep.py --seeds 0:20 --json sweep.json

Thresholds (the ΔBIC margin, the minimum gain) were tuned on the development seeds
1000–1999 only; the CI tests use seeds below 1000. Prints, per (kind, injected effect), the
detection rate (right effect, right legs/joints), false alarms on nulls, the confusion (what was
found), parameters within 25 % and the median held-out RMS gain.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    from hexview.diagnose.injection import CASES, EXTRA_CASES, draw_case, run_case, summarise
    from hexview.geometry import default_geometry

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1000:1010", help="start:stop (default 1000:1010)")
    ap.add_argument("--kinds", default="tracking,survey,limits,tracking_ext,nulls,unmodelled")
    ap.add_argument("--labels", default=None, help="comma-separated subset of case labels")
    ap.add_argument("--json", default=None, help="write the summary here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split(":"))
    geom = default_geometry()
    outs = []
    t0 = time.perf_counter()
    every = {**CASES, **EXTRA_CASES}
    for kind in args.kinds.split(","):
        for label in every[kind]:
            if args.labels and label not in args.labels.split(","):
                continue
            for seed in range(a, b):
                o = run_case(geom, draw_case(kind, label, seed))
                outs.append(o)
                if args.verbose:
                    print(kind, label, seed, [(e.name, e.params) for e in o.case.effects],
                          "->", o.found, o.detected, o.param_error, f"{o.seconds:.1f}s",
                          flush=True)
    table = summarise(outs)
    print(f"{'case':34s} {'n':>3s} {'det':>5s} {'amb':>4s} {'FA':>4s} {'p<25%':>6s} "
          f"{'med err':>8s} {'HO gain':>8s}  found")
    for key, row in table.items():
        n = row["n"]
        null = key.endswith(":null") or key.startswith("nulls:")
        det = "-" if null else f"{row['detected'] / n:.2f}"
        fa = f"{row['false_alarms'] / n:.2f}" if null else "-"
        print(f"{key:34s} {n:3d} {det:>5} {row['ambiguous']:4d} {fa:>4} "
              f"{'-' if null else row['param_within_25pct']:>6} "
              f"{row['median_param_error'] or 0:8.3f} {row['median_heldout_gain'] or 0:8.2f}  "
              f"{row['found']}")
    print(f"{len(outs)} recordings in {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(table, fh, indent=1)


if __name__ == "__main__":
    main()
