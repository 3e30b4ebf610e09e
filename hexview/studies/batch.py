"""Diagnose a production lot: many recordings, one findings table per machine, lot statistics.

Only the public :func:`hexview.diagnose.diagnose` is used, and only the DESIGN.md §4 keys of its
``to_json()``: ``effects[].name``, ``.legs`` and ``.params``.

A recording's machine is its ``serial`` metadata when present, else the name of its folder when
the recordings come from more than one folder, else its file stem.

Lot statistics: for every effect parameter (``leg_offset.L3``, ``pivot_offset.dz_mm``, …) each
machine's value is the mean over its recordings, 0 where the diagnosis found no such effect (no
significant effect is the null hypothesis). A machine is an outlier when its value lies more than
``k_sigma`` standard deviations from the mean of the *other* machines (leave-one-out, so the
outlier does not inflate its own yardstick); when all the others agree exactly (their σ is 0)
any different value is flagged with ``z = inf``.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

__all__ = ["evaluate_batch", "findings_by_machine", "lot_statistics", "machine_ids"]


def machine_ids(paths: list[Path], serials: list[str | None]) -> list[str]:
    """The machine of each recording (see the module docstring)."""
    folders = {p.resolve().parent for p in paths}
    out = []
    for p, s in zip(paths, serials, strict=True):
        if s:
            out.append(str(s))
        elif len(folders) > 1:
            out.append(p.resolve().parent.name)
        else:
            out.append(p.stem)
    return out


def evaluate_batch(config: dict, start: int, stop: int) -> dict[str, object]:
    """Diagnose recordings ``start..stop-1`` of ``config["recordings"]``: one row per recording,
    its effects as the §4 JSON list (name, legs, params) in ``effects_json``."""
    from hexview.diagnose import diagnose
    from hexview.recording import read_recording

    rows: dict[str, list] = {"index": [], "recording": [], "serial": [], "effects_json": [],
                             "error": []}
    for i in range(start, stop):
        path = config["recordings"][i]
        serial, effects, err = "", [], ""
        try:
            rec = read_recording(path)
            serial = str(rec.metadata.get("serial", ""))
            d = diagnose(rec, config.get("geometry"))
            effects = [{"name": e["name"], "legs": list(e.get("legs", [])),
                        "params": {k: float(v) for k, v in e.get("params", {}).items()}}
                       for e in d.to_json()["effects"]]
        except Exception as exc:  # one bad recording must not stop a lot of hundreds
            err = f"{type(exc).__name__}: {exc}"
        rows["index"].append(i)
        rows["recording"].append(path)
        rows["serial"].append(serial)
        rows["effects_json"].append(json.dumps(effects))
        rows["error"].append(err)
    rows["index"] = np.array(rows["index"])  # type: ignore[assignment]
    return rows


def findings_by_machine(table: dict[str, np.ndarray]) -> dict[str, list[dict]]:
    """machine → rows ``{recording, effect, legs, params}`` (an empty effect list gives one row
    with ``effect = None``; a failed diagnosis one with ``error``)."""
    paths = [Path(p) for p in table["recording"]]
    machines = machine_ids(paths, [s or None for s in table["serial"]])
    out: dict[str, list[dict]] = defaultdict(list)
    for m, p, ej, err in zip(machines, paths, table["effects_json"], table["error"], strict=True):
        effects = json.loads(ej)
        if err:
            out[m].append({"recording": p.name, "effect": None, "legs": [], "params": {},
                           "error": err})
        for e in effects:
            out[m].append({"recording": p.name, "effect": e["name"], "legs": e["legs"],
                           "params": e["params"]})
        if not effects and not err:
            out[m].append({"recording": p.name, "effect": None, "legs": [], "params": {}})
    return dict(sorted(out.items()))


def lot_statistics(by_machine: dict[str, list[dict]], k_sigma: float = 3.0) -> dict:
    """Per effect parameter: lot mean/σ over machines and the machines beyond ``k_sigma``."""
    machines = list(by_machine)
    values: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    n_rec = {m: len({r["recording"] for r in rows if "error" not in r})
             for m, rows in by_machine.items()}
    for m, rows in by_machine.items():
        for r in rows:
            for k, v in r["params"].items():
                values[f"{r['effect']}.{k}"][m].append(v)
    params = {}
    outliers = []
    for key in sorted(values):
        # per machine: mean over its recordings, a recording without the effect counting 0
        v = np.array([sum(values[key].get(m, [])) / max(n_rec[m], 1) for m in machines])
        entry = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else None,
                 "machines_with_effect": sorted(m for m in machines if values[key].get(m))}
        params[key] = entry
        if len(v) < 3:
            continue
        for j, m in enumerate(machines):
            rest = np.delete(v, j)
            mu, sd = float(rest.mean()), float(rest.std(ddof=1))
            if sd > 0:
                z = (v[j] - mu) / sd
            else:
                z = math.inf if v[j] != mu else 0.0
            if abs(z) > k_sigma:
                effect, _, p = key.partition(".")
                outliers.append({"machine": m, "effect": effect, "param": p,
                                 "value": float(v[j]), "lot_mean_others": mu,
                                 "lot_std_others": sd, "z": float(z) if math.isfinite(z)
                                 else ("inf" if z > 0 else "-inf")})
    return {"machines": len(machines), "recordings": sum(n_rec.values()), "k_sigma": k_sigma,
            "params": params, "outliers": outliers}
