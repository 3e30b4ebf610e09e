"""Blind diagnosis of recordings from the independent simulator in tests/foreign_sim.py.

    .venv/bin/python benchmarks/bench_diagnose_foreign.py --seeds 20:30

Per case type: recordings, detection (exactly the right effect on the right legs/joints and
nothing else), false alarms on nulls, parameters within 25 %, median/max parameter error,
median held-out RMS gain, the servo baseline chosen, and what was found. Amplitudes: servo_lag
1–4 ms, backlash 0.08–0.25 µm ("small", ±2–7 σ) and 0.3–0.8 µm ("large") on one random leg;
survey leg_offset 0.2–0.6 µm, leg_scale 10–30 ppm, joint_position base dx 2–5 µm,
approach_hysteresis 0.3–0.8 µm full width, cyclic_error 0.3–0.6 µm at a 1–4 mm period.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import foreign_sim as fs  # noqa: E402

from hexview.diagnose import diagnose  # noqa: E402
from hexview.geometry import default_geometry  # noqa: E402


def cases(seed: int) -> list[tuple[str, str, dict | None]]:
    rng = np.random.default_rng(seed + 31337)
    leg = int(rng.integers(1, 7))
    sign = float(rng.choice([-1.0, 1.0]))
    return [
        ("tracking", "null", None),
        ("tracking", "servo_lag", {"name": "servo_lag", "tau_s": float(rng.uniform(1e-3, 4e-3))}),
        ("tracking", "backlash_small",
         {"name": "backlash", f"L{leg}": float(rng.uniform(0.08e-3, 0.25e-3))}),
        ("tracking", "backlash_large",
         {"name": "backlash", f"L{leg}": float(rng.uniform(0.3e-3, 0.8e-3))}),
        ("survey", "null", None),
        ("survey", "leg_offset", {"name": "leg_offset", f"L{leg}": sign * rng.uniform(2e-4, 6e-4)}),
        ("survey", "leg_scale", {"name": "leg_scale", f"L{leg}": sign * rng.uniform(10, 30)}),
        ("survey", "joint_position",
         {"name": "joint_position", f"base{leg}_dx": sign * rng.uniform(2e-3, 5e-3)}),
        ("survey", "approach_hysteresis",
         {"name": "approach_hysteresis", f"L{leg}": float(rng.uniform(3e-4, 8e-4))}),
        ("survey", "cyclic_error",
         {"name": "cyclic_error", "period_mm": float(rng.uniform(1.0, 4.0)),
          f"L{leg}": float(rng.uniform(3e-4, 6e-4)),
          f"L{leg}_phase_deg": float(rng.uniform(0, 360))}),
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="20:30")
    a, b = map(int, ap.parse_args().seeds.split(":"))
    geom = default_geometry()
    rows: dict[str, list] = {}
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(a, b):
            for kind, label, eff in cases(seed):
                path = Path(tmp) / f"{kind}_{label}_{seed}.csv"
                make = fs.tracking if kind == "tracking" else fs.survey
                d = diagnose(make(geom, path, eff, seed))
                j = d.to_json()
                names = [e["name"] for e in j["effects"]]
                if eff is None:
                    ok, err = None, None
                    fa = bool(names) or j["mismatch"]["detected"]
                else:
                    key, true = next((k, v) for k, v in eff.items()
                                     if k not in ("name", "period_mm") and "phase" not in k)
                    where = key.split("_")[0] if eff["name"] == "joint_position" else None
                    e0 = j["effects"][0] if len(names) == 1 else None
                    ok = (names == [eff["name"]] and
                          (e0["joints"] == [where] if where else
                           eff["name"] == "servo_lag" or e0["legs"] == [int(key[1:])]))
                    err = abs(e0["params"].get(key, np.nan) / true - 1) if ok else None
                    if ok and "period_mm" in eff:
                        err = max(err, abs(e0["params"]["period_mm"] / eff["period_mm"] - 1))
                    fa = None
                gain = j["fit"]["heldout_rms_before"] / j["fit"]["heldout_rms_after"]
                rows.setdefault(f"{kind}:{label}", []).append(
                    (ok, fa, err, gain, j.get("servo_baseline", "-"), tuple(names)))
    print(f"{'case':26s} {'n':>3s} {'det':>5s} {'FA':>5s} {'p<25%':>6s} {'med err':>8s} "
          f"{'max err':>8s} {'HO gain':>8s}  baseline        found")
    for case, rs in rows.items():
        n = len(rs)
        dets = [r[0] for r in rs if r[0] is not None]
        fas = [r[1] for r in rs if r[1] is not None]
        errs = np.array([r[2] for r in rs if r[2] is not None])
        det = f"{np.mean(dets):.2f}" if dets else "-"
        fa = f"{np.mean(fas):.2f}" if fas else "-"
        p25 = str(int(np.sum(errs < 0.25))) if errs.size else "-"
        med = f"{np.median(errs):.4f}" if errs.size else "-"
        mx = f"{np.max(errs):.4f}" if errs.size else "-"
        gain = np.median([r[3] for r in rs])
        base = dict(Counter(r[4] for r in rs))
        found = dict(Counter(x for r in rs for x in r[5]))
        print(f"{case:26s} {n:3d} {det:>5s} {fa:>5s} {p25:>6s} {med:>8s} {mx:>8s} "
              f"{gain:8.2f}  {base}  {found}")
    print(f"{sum(map(len, rows.values()))} recordings in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
