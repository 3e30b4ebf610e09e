"""The workspace cloud's colour map and its legend image (matplotlib, Agg; no pyplot).

The map is viridis (perceptually uniform, colour-blind safe) cut at 0.85: its last, pale
yellow 15 % disappear on a white background, the rest keeps a WCAG contrast ratio ≥ 1.7 to white.
Low values (boundary, small tilt) are dark, high values light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CMAP", "CMAP_TOP", "Legend", "cloud_colors", "legend", "legend_image",
           "value_range"]

CMAP = "viridis"
#: Top of the colour map used (of 0..1).
CMAP_TOP = 0.85


def _cmap():
    import matplotlib
    from matplotlib.colors import ListedColormap

    base = matplotlib.colormaps[CMAP]
    return ListedColormap(base(np.linspace(0.0, CMAP_TOP, 256)), name=f"{CMAP}_white")


def value_range(value_name: str, values: np.ndarray) -> tuple[float, float]:
    """Colour range of a cloud: from 0 (the boundary for a margin, no tilt for a tilt) to its
    largest finite value. The top follows the cloud, so compare clouds through the legend."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    hi = float(v.max()) if v.size else 1.0
    return 0.0, hi if hi > 0 else 1.0


def cloud_colors(values: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    """(N, 3) uint8 colours of ``values`` on ``[vmin, vmax]`` (clipped; NaN → mid grey)."""
    v = np.asarray(values, dtype=float).reshape(-1)
    span = vmax - vmin
    t = (v - vmin) / span if span > 0 else np.zeros_like(v)
    rgb = _cmap()(np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0))[:, :3]
    out = np.rint(rgb * 255).astype(np.uint8)
    out[~np.isfinite(v)] = 128
    return out


@dataclass(frozen=True)
class Legend:
    """What the colour legend says: the value's name, range and unit(s).

    For ``margin`` the cloud's value is the normalised min margin (0 on the boundary): the
    binding constraint's margin divided by the stroke (mm) or by the inclination limit (deg),
    so one colour reads as ``v·stroke`` mm when a stroke binds and ``v·θ_max`` deg when an
    inclination binds; the legend carries both scales.
    """

    value_name: str
    vmin: float
    vmax: float
    title: str
    unit: str
    scales: tuple[tuple[str, float], ...]
    """(axis label, factor): tick value = normalised value × factor."""


def legend(value_name: str, vmin: float, vmax: float, stroke: float,
           max_inclination: float) -> Legend:
    """The legend of a cloud coloured by ``value_name`` ("margin" or "tilt")."""
    if value_name == "margin":
        return Legend(value_name, vmin, vmax, "distance to the nearest limit", "mm / deg",
                      (("stroke margin, mm", float(stroke)),
                       ("inclination margin, deg", float(max_inclination))))
    if value_name == "tilt":
        return Legend(value_name, vmin, vmax, "tilt reachable in every direction", "deg",
                      (("max tilt, deg", 1.0),))
    raise ValueError(f"unknown cloud value {value_name!r}: expected 'margin' or 'tilt'")


def legend_image(leg: Legend, width: int = 300, dpi: int = 100) -> np.ndarray:
    """The legend as an (H, W, 3) uint8 image on white: a colour bar with one tick scale per
    unit (mm below, deg above for the margin), the title naming the unit(s)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    two = len(leg.scales) > 1
    h_in = 1.25 if two else 0.95
    fig = Figure(figsize=(width / dpi, h_in), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.05, 0.42 if two else 0.5, 0.9, 0.2 if two else 0.24))
    grad = np.linspace(0.0, 1.0, 256)[None, :]
    lo, hi = leg.vmin, leg.vmax if leg.vmax > leg.vmin else leg.vmin + 1e-9
    ax.imshow(grad, aspect="auto", cmap=_cmap(), extent=(lo, hi, 0.0, 1.0))
    ax.set_yticks([])
    name0, f0 = leg.scales[0]
    ticks = _ticks(lo * f0, hi * f0)
    ax.set_xticks(ticks / f0, [f"{t:g}" for t in ticks], fontsize=7)
    ax.set_xlim(lo, hi)
    ax.set_xlabel(name0, fontsize=7, labelpad=1)
    if two:
        name1, f1 = leg.scales[1]
        top = ax.secondary_xaxis("top", functions=(lambda v, f=f1: v * f,
                                                   lambda v, f=f1: v / f))
        top.set_xticks(_ticks(lo * f1, hi * f1))
        top.tick_params(labelsize=7)
        top.set_xlabel(name1, fontsize=7, labelpad=1)
    fig.suptitle(f"colour: {leg.title} ({leg.unit})", fontsize=7.5, y=0.99)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def _ticks(lo: float, hi: float) -> np.ndarray:
    from hexview.viewer._framing import nice_ticks

    return nice_ticks(lo, hi, 4)
