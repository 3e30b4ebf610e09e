"""HTML report of a diagnosis, with matplotlib figures embedded as base64 PNGs."""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

from hexview.diagnose.result import Diagnosis

__all__ = ["render_report", "write_report"]


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _series_figures(d: Diagnosis) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = d.plot_data
    t, before, after = p["t"], p["before"], p["after"]
    figs = []
    scale, unit = (1e3, "µm") if d.kind == "survey" else (1e6, "nm")
    fig, axes = plt.subplots(6, 1, figsize=(10, 11), sharex=True)
    marker = "." if d.kind == "survey" else None
    ls = "none" if d.kind == "survey" else "-"
    for i, ax in enumerate(axes):
        ax.plot(t, before[:, i] * scale, marker=marker, ls=ls, lw=0.6, color="tab:red",
                label="before (nominal model)")
        ax.plot(t, after[:, i] * scale, marker=marker, ls=ls, lw=0.6, color="tab:blue",
                label="after (augmented model)")
        if p.get("sigma") is not None:
            s = p["sigma"][i] * scale
            ax.axhspan(-s, s, color="0.85", zorder=0)
        for w in p.get("windows", []):
            ax.axvspan(w[0], w[1], color="gold", alpha=0.25, zorder=0)
        ax.set_ylabel(f"L{i + 1} [{unit}]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    label = f"meas_L − {d.extras.get('servo_baseline', 'nominal servo')}(cmd_L)" \
        if d.kind != "survey" else \
        "IK(nominal, ext pose) − meas_L"
    fig.suptitle(f"Leg residuals {label}; grey: noise floor ±1σ; yellow: located windows")
    figs.append(("Residuals per leg, before and after", _png(fig)))
    if d.kind == "survey" and "pose_before" in p:
        fig, axes = plt.subplots(2, 3, figsize=(11, 5.5))
        names = ("x", "y", "z", "rx", "ry", "rz")
        for i, ax in enumerate(axes.ravel()):
            un = "µm" if i < 3 else "µdeg"
            sc = 1e3 if i < 3 else 1e6
            ax.plot(t, p["pose_before"][:, i] * sc, ".", color="tab:red", ms=3)
            ax.plot(t, p["pose_after"][:, i] * sc, ".", color="tab:blue", ms=3)
            ax.set_title(f"{names[i]} [{un}]", fontsize=9)
        fig.suptitle("Pose-space residual (ext − model) over time: red before, blue after")
        figs.append(("Pose-space residuals", _png(fig)))
    return figs


def _limits_figures(d: Diagnosis) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = d.plot_data
    rows = p["rows"]
    meas, b, a, s = p["measured"], p["pred_before"], p["pred_after"], p["sigma"]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.errorbar(x, np.abs(meas), yerr=s, fmt="ko", ms=4, label="measured ±1σ")
    ax.plot(x, np.abs(b), "rs", mfc="none", label="nominal model")
    ax.plot(x, np.abs(a), "b^", mfc="none", label="augmented model")
    ax.set_xticks(x, rows, rotation=90, fontsize=8)
    ax.set_ylabel("|limit| [mm or deg]")
    ax.legend(fontsize=8)
    ax.set_title("Axis limits: measured vs model")
    figs = [("Limits, measured and predicted", _png(fig))]
    fig, ax = plt.subplots(figsize=(11, 3.5))
    ax.bar(x - 0.2, (meas - b) / s, 0.4, color="tab:red", label="before")
    ax.bar(x + 0.2, (meas - a) / s, 0.4, color="tab:blue", label="after")
    held = p.get("held")
    if held is not None and np.isfinite(held).any():
        ax.plot(x, held / s, "k_", ms=12, label="held-out (leave one axis out)")
    ax.axhspan(-3, 3, color="0.9", zorder=0)
    ax.set_xticks(x, rows, rotation=90, fontsize=8)
    ax.set_ylabel("residual / σ")
    ax.legend(fontsize=8)
    figs.append(("Limit residuals in units of the measurement σ", _png(fig)))
    return figs


def _table(rows: list[list[object]], head: list[str]) -> str:
    def cell(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return html.escape(str(v))

    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>")
    return "".join(out) + "</table>"


def render_report(d: Diagnosis) -> str:
    """The report as one self-contained HTML string."""
    j = d.to_json()
    parts = [f"<h1>hexview diagnose: {html.escape(d.recording)} ({d.kind})</h1>"]
    if not d.effects and not d.mismatch.get("detected"):
        parts.append("<p class='ok'><b>Nothing to report:</b> the recording matches the nominal "
                     "model within the noise floor. No effect is needed.</p>")
    if "servo_baseline" in d.extras:
        ev = d.extras.get("servo_baseline_evidence", {})
        rows = [[k, ev.get("delta_bic", {}).get(k), ev.get("profiled_tau_s", {}).get(k)]
                for k in ev.get("candidates", [])]
        parts.append("<h2>Servo baseline (null hypothesis)</h2><p>The residual is taken "
                     f"against <b>{html.escape(str(d.noise.get('nominal_servo')))}</b> "
                     f"(<code>servo_baseline = {html.escape(d.extras['servo_baseline'])}</code>), "
                     "the zero-parameter baseline with the highest likelihood on this "
                     "recording (one shared servo lag profiled out on each). Effects are "
                     "fitted relative to it.</p>")
        parts.append(_table(rows, ["baseline", "ΔBIC vs chosen", "profiled lag tau_s"]))
    parts.append(f"<h2>Mismatch</h2><p>{html.escape(d.mismatch['summary'])}</p>")
    parts.append(_table([[k, json.dumps(v)] for k, v in j["mismatch"].items()
                         if k in ("detected", "channels", "legs", "time_windows", "axes")],
                        ["key", "value"]))
    parts.append("<h2>Effects (augmented model)</h2>")
    if d.effects:
        rows = []
        for f in d.effects:
            ps = ", ".join(f"{k} = {v:.4g} ± {f.uncertainty.get(k, float('nan')):.2g}"
                           for k, v in f.params.items())
            rows.append([f.name, ", ".join(map(str, f.legs)), ", ".join(f.joints), ps,
                         f.delta_bic, f.explanation])
        parts.append(_table(rows, ["effect", "legs", "joints", "parameters (±1σ)", "ΔBIC",
                                   "physics"]))
    else:
        parts.append("<p>effects: [] — none.</p>")
    fit = d.fit
    parts.append(f"<h2>Fit ({html.escape(str(fit.get('units')))})</h2>")
    parts.append(_table([[k, fit.get(k)] for k in ("rms_before", "rms_after",
                                                    "heldout_rms_before", "heldout_rms_after",
                                                    "max_before", "max_after") if k in fit],
                        ["quantity", "value"]))
    if "per_channel" in fit:
        rows = [[ch, *[v.get(k) for k in ("rms_before", "rms_after", "heldout_rms_after")]]
                for ch, v in fit["per_channel"].items()]
        parts.append(_table(rows, ["channel", "RMS before", "RMS after", "held-out RMS after"]))
    figs = _limits_figures(d) if d.kind == "limits" else _series_figures(d)
    for title, png in figs:
        parts.append(f"<h3>{html.escape(title)}</h3><img src='data:image/png;base64,{png}'>")
    parts.append("<h2>Not identifiable from this data</h2>")
    parts.append(_table([[u["name"], u["reason"]] for u in d.unidentifiable],
                        ["effect", "why"]))
    parts.append("<h2>Candidates tried (ranking)</h2>")
    parts.append(_table([[c.get("name"), c.get("delta_bic", c.get("best_delta_bic")),
                          c.get("selected")] for c in d.candidates[:20]],
                        ["candidate", "ΔBIC", "selected"]))
    parts.append("<h2>Noise floor</h2><pre>" + html.escape(json.dumps(j["noise"], indent=1))
                 + "</pre>")
    if d.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>"
                                                    for n in d.notes) + "</ul>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:"
             "collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 6px;font-size:13px;"
             "vertical-align:top}.ok{background:#e7f7e7;padding:8px}img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>hexview diagnose "
            f"{html.escape(d.recording)}</title><style>{style}</style></head><body>"
            + "\n".join(parts) + "</body></html>")


def write_report(d: Diagnosis, path: str | Path) -> Path:
    """Write the HTML report and record its name in ``d.report``."""
    path = Path(path)
    path.write_text(render_report(d), encoding="utf-8")
    d.report = path.name
    return path
