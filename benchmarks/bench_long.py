"""Long recordings: an hour at 2 kHz through plan → simulate → (convert) → diagnose.

Run: ``.venv/bin/python benchmarks/bench_long.py [--hours 1] [--out DIR] [--skip-diagnose]``;
``--reuse`` keeps the plan, recording and CSV already in ``--out``; ``--diagnose-csv`` also
diagnoses the CSV copy; ``--excerpt-s 120`` diagnoses the first two minutes (in memory) and
compares the findings with the whole recording's (parameters within their uncertainties).

Every step is the ``hexview`` command in its own child process, one at a time, so its wall
time and peak RSS (``ru_maxrss`` of a helper process's only child) are its own. The workload:
random waypoints inside the default geometry's workspace (stopping at each, ~1.4 s per
segment) until the plan lasts ``--hours``; 6 legs at 2 kHz; the external pose on every 10th
sample; two injected effects (backlash on leg 3, thermal drift). Targets (issue 14): plan
≤ 30 s, simulate ≤ 60 s, diagnose ≤ 120 s, peak RSS ≤ 2 GB per step, Parquet ≤ 1/4 of the
CSV. The diagnosis is run with a memory cap (``--diagnose-cap-gb``, address space) and a
time limit, so a step that would not fit reports that instead of swamping a shared machine.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HEXVIEW = [sys.executable, "-m", "hexview.cli"]
#: Planning velocity limits (mm/s, deg/s) slow enough that no leg exceeds 10 mm/s.
MAX_VELOCITY = (3.0, 3.0, 3.0, 1.2, 1.2, 1.2)
EFFECTS = """# injected effects of the benchmark (ground truth)
[[effect]]
name = "backlash"
params = { L3 = 0.002 }

[[effect]]
name = "thermal_drift"
params = { strain = 3e-6, tau_s = 1200.0 }
"""


def waypoints_for(hours: float, seed: int = 1) -> np.ndarray:
    """Random feasible waypoints whose stop-at-each plan lasts at least ``hours``."""
    from hexview.constraints import feasible
    from hexview.geometry import default_geometry
    from hexview.trajectory import MotionLimits, plan_chain

    geom = default_geometry()
    rng = np.random.default_rng(seed)
    box = np.array([6.0, 6.0, 4.0, 1.5, 1.5, 2.0])
    target = hours * 3600.0
    m = int(target / 1.0) + 50
    w = rng.uniform(-1, 1, (int(m * 1.5), 6)) * box
    w = w[feasible(geom, w)][:m]
    w[0] = 0.0
    chain = plan_chain(w, MotionLimits(velocity=MAX_VELOCITY))
    times = chain.waypoint_indices / chain.rate_hz
    k = int(np.searchsorted(times, target)) + 1
    if k > len(w):
        raise RuntimeError("not enough waypoints for the requested duration")
    return w[:k]


def run_step(name: str, args: list[str], cap_gb: float | None = None,
             timeout_s: float | None = None) -> dict:
    """Run one command as a child; its wall time, peak RSS and exit status."""
    def limit() -> None:
        if cap_gb:
            cap = int(cap_gb * 2**30)
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    t0 = time.perf_counter()
    proc = subprocess.Popen(HEXVIEW + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=limit, text=True)
    timed_out = False
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        timed_out = True
    wall = time.perf_counter() - t0
    # this process (see _isolated) has had no other child: the largest RSS of its children
    # is the step's own peak
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    rss = ru.ru_maxrss / 2**20  # kB → GB
    return {"step": name, "wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
            "peak_rss_gb": rss, "returncode": proc.returncode,
            "timed_out": timed_out, "stdout": out[-2000:], "stderr": err[-2000:]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--out", type=Path, help="keep the files here (default: a temp dir)")
    ap.add_argument("--skip-diagnose", action="store_true")
    ap.add_argument("--skip-convert", action="store_true",
                    help="do not write the CSV copy (no size comparison)")
    ap.add_argument("--diagnose-cap-gb", type=float, default=6.0)
    ap.add_argument("--diagnose-timeout", type=float, default=900.0)
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--reuse", action="store_true",
                    help="skip plan/simulate/convert when their outputs exist in --out")
    ap.add_argument("--diagnose-csv", action="store_true", help="also diagnose rec.csv")
    ap.add_argument("--excerpt-s", type=float, default=0.0,
                    help="also diagnose the first this many seconds and compare the findings")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = args.out or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        from hexview.trajectory import save_waypoints_csv

        if not (args.reuse and (d / "wp.csv").exists()):
            w = waypoints_for(args.hours)
            save_waypoints_csv(d / "wp.csv", w, comment=f"bench_long: {len(w)} waypoints")
            (d / "effects.toml").write_text(EFFECTS)
        n_wp = sum(1 for ln in (d / "wp.csv").read_text().splitlines()
                   if ln and not ln.startswith("#")) - 1
        print(f"{n_wp} waypoints; load {_load()} on {os.cpu_count()} cores", flush=True)
        steps = [
            ("plan", ["plan", str(d / "wp.csv"), "--out", str(d / "traj.parquet"),
                      "--max-velocity", ",".join(map(str, MAX_VELOCITY))], {}),
            ("simulate", ["simulate", str(d / "traj.parquet"), "--effects",
                          str(d / "effects.toml"), "--ext-every", "10", "--seed", "1",
                          "--out", str(d / "rec.parquet")], {}),
        ]
        if not args.skip_convert:
            steps.append(("convert to CSV", ["convert", str(d / "rec.parquet"),
                                             str(d / "rec.csv")], {}))
        if args.reuse:
            outs = {"plan": "traj.parquet", "simulate": "rec.parquet",
                    "convert to CSV": "rec.csv"}
            steps = [s for s in steps if not (d / outs[s[0]]).exists()]
        cap = {"cap_gb": args.diagnose_cap_gb, "timeout_s": args.diagnose_timeout}
        if not args.skip_diagnose:
            steps.append(("diagnose", ["diagnose", str(d / "rec.parquet"), "--json",
                                       str(d / "diag.json")], cap))
        if args.diagnose_csv:
            steps.append(("diagnose CSV", ["diagnose", str(d / "rec.csv"), "--json",
                                           str(d / "diag_csv.json")], cap))
        if args.excerpt_s > 0:
            _excerpt(d / "rec.parquet", d / "excerpt.parquet", args.excerpt_s)
            steps.append(("diagnose excerpt", ["diagnose", str(d / "excerpt.parquet"),
                                               "--json", str(d / "diag_excerpt.json")], cap))
        results = []
        for name, cmd, kw in steps:
            r = _isolated(name, cmd, **kw)
            results.append(r)
            status = "ok" if r["returncode"] == 0 else (
                "TIMEOUT" if r["timed_out"] else f"exit {r['returncode']}")
            r["load_after"] = _load()
            print(f"{name:16s} {r['wall_s']:8.1f} s wall {r['cpu_s']:8.1f} s CPU  peak RSS "
                  f"{r['peak_rss_gb']:.2f} GB  {status}  (load {r['load_after']})", flush=True)
            if r["returncode"] != 0:
                print("   " + r["stderr"].strip().replace("\n", "\n   ")[-1500:], flush=True)
                if name in ("plan", "simulate"):
                    break
        sizes = {p.name: p.stat().st_size for p in (d / "rec.parquet", d / "rec.csv",
                                                    d / "traj.parquet") if p.exists()}
        for k, v in sizes.items():
            print(f"{k:15s} {v / 1e6:8.1f} MB")
        if "rec.csv" in sizes:
            print(f"Parquet / CSV   {sizes['rec.parquet'] / sizes['rec.csv']:8.3f}")
        diags = {}
        for name in ("diag", "diag_csv", "diag_excerpt"):
            if (d / f"{name}.json").exists() and any(r["step"].startswith("diagnose")
                                                      for r in results):
                diags[name] = json.loads((d / f"{name}.json").read_text())
                print(f"{name}:", [(e["name"], e.get("params"), e.get("uncertainty"))
                                   for e in diags[name]["effects"]])
        compare = {}
        if "diag" in diags and "diag_excerpt" in diags:
            compare = compare_findings(diags["diag"], diags["diag_excerpt"])
            for k, v in compare.items():
                print(f"  {k}: {v}")
        if args.json:
            args.json.write_text(json.dumps({"waypoints": n_wp, "steps": results,
                                             "sizes": sizes, "compare": compare}, indent=2))


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _excerpt(src: Path, dst: Path, seconds: float) -> None:
    """The first ``seconds`` of a 2 kHz recording, written as Parquet (metadata kept)."""
    from hexview.recording import read_recording, write_recording

    rec = read_recording(src, rows=(0, int(round(seconds * (rec_rate(src))))))
    write_recording(dst, rec.data, rec.metadata, rec.columns)


def rec_rate(path: Path) -> float:
    from hexview.recording import recording_info

    return float(recording_info(path)[0].get("rate_hz", 2000.0))


def compare_findings(whole: dict, excerpt: dict) -> dict:
    """Each effect of either diagnosis: its parameters in both and the difference in units
    of the combined 1σ (None where one of them does not report it)."""
    a = {e["name"]: e for e in whole["effects"]}
    b = {e["name"]: e for e in excerpt["effects"]}
    out = {}
    for name in sorted(set(a) | set(b)):
        if name not in a or name not in b:
            out[name] = f"only in the {'whole recording' if name in a else 'excerpt'}"
            continue
        row = {}
        for k, va in a[name]["params"].items():
            vb = b[name]["params"].get(k)
            sa, sb = a[name]["uncertainty"].get(k), b[name]["uncertainty"].get(k)
            z = (abs(va - vb) / np.hypot(sa, sb)) if None not in (vb, sa, sb) else None
            row[k] = {"whole": va, "excerpt": vb, "sigma_whole": sa, "sigma_excerpt": sb,
                      "diff_in_sigma": z}
        out[name] = row
    return out


def _isolated(name: str, cmd: list[str], **kw) -> dict:
    """Run the step from a fresh helper process, so RUSAGE_CHILDREN is that step's alone."""
    here = str(Path(__file__).parent)
    code = (f"import json, sys; sys.path.insert(0, {here!r}); import bench_long as b; "
            f"print(json.dumps(b.run_step({name!r}, {cmd!r}, **{kw!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
