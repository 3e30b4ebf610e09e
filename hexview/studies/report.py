"""Terminal tables and PNG figures of the studies."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hexview.limits import AXES, AXIS_UNITS

__all__ = ["print_batch", "print_sweep", "print_tolerance", "tolerance_histograms"]

_UNITS = {"volume_mm3": "mm³", "pose_error_mm": "mm", "pose_error_deg": "deg"}


def _fmt(v: float | None, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _console():
    from rich.console import Console

    con = Console()
    # piped output: a fixed width wide enough for the tables (rich would wrap at 80)
    return con if con.is_terminal else Console(width=150)


def print_tolerance(summary: dict) -> None:
    """Percentiles of every result and its most influential input."""
    from rich.table import Table

    t = Table(title=f"{summary.get('geometry', '')}: {summary['samples']} samples, joints "
              f"σ {summary['joints_sigma_um']:g} µm, strokes σ {summary['stroke_sigma_mm']:g} mm")
    for col in ("result", "nominal", "p5", "p50", "p95", "p95−p5", "unit", "moved most by"):
        t.add_column(col, justify="left" if col in ("result", "unit", "moved most by")
                     else "right")
    rows = [(f"{a} {e}", summary[a][e], f"{a}_{e}", u)
            for a, u in zip(AXES, AXIS_UNITS, strict=True) for e in ("min", "max")]
    rows += [(r, summary[r], r, _UNITS[r]) for r in _UNITS]
    for label, d, key, unit in rows:
        sens = summary["sensitivity"][key]["top"]
        big = "" if not sens else (f"{sens[0]['input']} ({sens[0]['per_sigma']:+.3g} {unit}/σ, "
                                   f"{100 * sens[0]['variance_share']:.0f}% of var)")
        digits = 1 if key == "volume_mm3" else 4
        spread = None if d["p5"] is None else d["p95"] - d["p5"]
        t.add_row(label, _fmt(d["nominal"], digits), _fmt(d["p5"], digits),
                  _fmt(d["p50"], digits), _fmt(d["p95"], digits), _fmt(spread, digits), unit, big)
    _console().print(t)


def tolerance_histograms(table: dict, summary: dict, path: str | Path) -> Path:
    """One histogram per result (4 × 4 panels), nominal and p5/p95 marked; PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [f"{a}_{e}" for a in AXES for e in ("min", "max")] + list(_UNITS)
    units = {f"{a}_{e}": u for a, u in zip(AXES, AXIS_UNITS, strict=True) for e in ("min", "max")}
    units.update(_UNITS)
    fig, axs = plt.subplots(4, 4, figsize=(14, 11), constrained_layout=True)
    for ax, key in zip(axs.flat, keys, strict=False):
        v = np.asarray(table[key], float)
        v = v[np.isfinite(v)]
        a, _, e = key.partition("_")
        d = summary[a][e] if a in AXES else summary[key]
        ax.hist(v, bins=30, color="#4c78a8")
        if d["nominal"] is not None:
            ax.axvline(d["nominal"], color="k", lw=1.5, label="nominal")
        for p in ("p5", "p95"):
            if d[p] is not None:
                ax.axvline(d[p], color="#e45756", ls="--", lw=1)
        ax.set_title(key)
        ax.set_xlabel(units[key])
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.tick_params(axis="x", labelrotation=30)
    for ax in list(axs.flat)[len(keys):]:
        ax.axis("off")
    fig.suptitle(f"{summary.get('geometry', '')}: {summary['samples']} samples, joints σ "
                 f"{summary['joints_sigma_um']:g} µm, strokes σ {summary['stroke_sigma_mm']:g} mm "
                 "(black: nominal, red: p5 / p95)")
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def print_sweep(table: dict, front: np.ndarray, cfg: dict, show: int = 15) -> None:
    """The Pareto front (parameters and the chosen metrics)."""
    from rich.table import Table

    n = len(table["design"])
    valid = int(np.sum(table["valid"]))
    metrics = [p.partition(":")[2] for p in cfg["pareto"]]
    params = list(cfg.get("vary", {})) or ["file"]
    t = Table(title=f"{cfg['name']}: {n} designs, {valid} valid; Pareto front of "
              f"{', '.join(cfg['pareto'])}: {len(front)} designs")
    for col in ["design", *params, *metrics]:
        t.add_column(col, justify="right")
    for i in front[:show]:
        cells = [str(int(table["design"][i]))]
        cells += [str(table[p][i]) if p == "file" else f"{table[p][i]:.4g}" for p in params]
        cells += [f"{table[m][i]:.6g}" for m in metrics]
        t.add_row(*cells)
    _console().print(t)
    if len(front) > show:
        print(f"… {len(front) - show} more on the front (see the table)")


def print_batch(result: dict) -> None:
    """One findings table per machine, then the lot's outliers."""
    from rich.table import Table

    con = _console()
    for machine, rows in result["machines"].items():
        t = Table(title=f"machine {machine}", title_justify="left")
        for col in ("recording", "effect", "legs", "params"):
            t.add_column(col)
        for r in rows:
            params = ", ".join(f"{k}={v:.4g}" for k, v in r["params"].items())
            t.add_row(r["recording"], r["effect"] or ("error: " + r["error"] if "error" in r
                                                      else "none"),
                      ",".join(map(str, r["legs"])), params)
        con.print(t)
    lot = result["lot"]
    con.print(f"lot: {lot['machines']} machines, {lot['recordings']} recordings; outliers beyond "
              f"{lot['k_sigma']:g}σ of the other machines:")
    if not lot["outliers"]:
        con.print("  none")
    for o in lot["outliers"]:
        con.print(f"  {o['machine']}: {o['effect']} {o['param']} = {o['value']:.4g} "
                  f"(others {o['lot_mean_others']:.4g} ± {o['lot_std_others']:.3g}, "
                  f"z = {o['z']:+.1f})")
    if lot["rare"]:
        con.print("found on one machine only (the others all agree, no σ to compare with):")
    for r in lot["rare"]:
        con.print(f"  {r['machine']}: {r['effect']} {r['param']} = {r['value']:.4g}")
