"""Design sweeps: a grid or a random set of 6-6 designs, their metrics and the Pareto front.

Spec (TOML)::

    name = "crossed-legs"
    [design]
    mode = "grid"              # "grid": every combination; "random": `samples` uniform draws
    samples = 100              # random only
    seed = 0                   # random only
    [design.fixed]             # build_classic_6_6 arguments held fixed
    stroke = 25.0
    max_inclination = 30.0
    [design.vary]              # grid: [min, max, count]; random: [min, max]
    base_radius = [100.0, 160.0, 4]
    home_z = [240.0, 320.0, 5]
    # or free joint sets instead of the builder: geometries = ["a.toml", "b.toml"]
    [metrics]
    workspace_step = 2.0       # mm, exact workspace volume at home orientation
    condition_samples = 500    # uniform workspace points for the condition-number distribution
    pareto = ["max:volume_mm3", "min:cond_p95"]
    [constraints]              # optional: designs outside these bounds are not on the front
    cond_p95 = { max = 20.0 }

Metrics per design: the twelve axis limits ``x_min … rz_max`` (mm, deg), ``volume_mm3``,
``cond_p50``, ``cond_p95``, ``cond_max`` (Jacobian condition number over the uniform points),
``valid`` and ``error`` (why a design was rejected, e.g. an infeasible home pose).
"""

from __future__ import annotations

import inspect
import math
import tomllib
from pathlib import Path

import numpy as np

from hexview.geometry import (
    Geometry,
    GeometryError,
    build_classic_6_6,
    geometry_from_dict,
)
from hexview.kinematics import condition_number
from hexview.limits import AXES, axis_limits
from hexview.studies._engine import StudyError

__all__ = ["METRICS", "evaluate_sweep", "load_sweep_spec", "n_designs", "pareto_front"]

METRICS = tuple(f"{a}_{e}" for a in AXES for e in ("min", "max")) + (
    "volume_mm3", "cond_p50", "cond_p95", "cond_max")
_BUILDER_ARGS = tuple(inspect.signature(build_classic_6_6).parameters)
_NUMERIC_BUILDER_ARGS = tuple(a for a in _BUILDER_ARGS if a != "name")


def load_sweep_spec(path: str | Path) -> dict:
    """Read and check a sweep spec; returns the JSON-able config the evaluation uses.

    Raises
    ------
    StudyError
        Naming the file and the key.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise StudyError(f"{path}: cannot read sweep spec ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML: {exc}") from None
    design = data.get("design")
    if not isinstance(design, dict):
        raise StudyError(f"{path}: missing table [design]")
    mode = design.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise StudyError(f"{path}: 'design.mode' must be 'grid' or 'random', got {mode!r}")
    cfg: dict = {"name": str(data.get("name", path.stem)), "mode": mode,
                 "seed": int(design.get("seed", 0))}
    if "geometries" in design:
        files = design["geometries"]
        if not isinstance(files, list) or not files:
            raise StudyError(f"{path}: 'design.geometries' must be a list of TOML files")
        # the files' contents travel with the config, so workers need no shared disk
        cfg["geometries"] = []
        for f in files:
            p = (path.parent / f) if not Path(f).is_absolute() else Path(f)
            try:
                cfg["geometries"].append({"file": str(f), "data": tomllib.loads(p.read_text())})
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise StudyError(f"{path}: 'design.geometries': cannot read {f}: {exc}") from None
        cfg["mode"] = "files"
    else:
        fixed = design.get("fixed", {})
        vary = design.get("vary", {})
        if not isinstance(vary, dict) or not vary:
            raise StudyError(f"{path}: [design.vary] must name at least one parameter")
        for key in list(fixed) + list(vary):
            if key not in _NUMERIC_BUILDER_ARGS:
                raise StudyError(f"{path}: unknown design parameter '{key}' (build_classic_6_6 "
                                 f"takes {', '.join(_NUMERIC_BUILDER_ARGS)})")
        n_want = 3 if mode == "grid" else 2
        for key, v in vary.items():
            if (not isinstance(v, list) or len(v) != n_want
                    or not all(isinstance(x, int | float) for x in v)):
                form = "[min, max, count]" if mode == "grid" else "[min, max]"
                raise StudyError(f"{path}: 'design.vary.{key}' must be {form}, got {v!r}")
            if mode == "grid" and (int(v[2]) != v[2] or v[2] < 1):
                raise StudyError(f"{path}: 'design.vary.{key}' count must be a positive integer")
        cfg["fixed"] = {k: float(v) for k, v in fixed.items()}
        cfg["vary"] = {k: [float(x) for x in v] for k, v in vary.items()}
        if mode == "random":
            n = design.get("samples")
            if not isinstance(n, int) or n < 1:
                raise StudyError(f"{path}: 'design.samples' must be a positive integer")
            cfg["samples"] = n
        missing = [a for a in ("base_radius", "platform_radius", "base_pair_angle",
                               "platform_pair_angle", "home_z", "stroke")
                   if a not in cfg["fixed"] and a not in cfg["vary"]]
        if missing:
            raise StudyError(f"{path}: design parameters not given in [design.fixed] or "
                             f"[design.vary]: {', '.join(missing)}")
    metrics = data.get("metrics", {})
    cfg["workspace_step"] = float(metrics.get("workspace_step", 2.0))
    cfg["condition_samples"] = int(metrics.get("condition_samples", 500))
    pareto = metrics.get("pareto", ["max:volume_mm3", "min:cond_p95"])
    for item in pareto:
        sense, _, metric = str(item).partition(":")
        if sense not in ("min", "max") or metric not in METRICS:
            raise StudyError(f"{path}: 'metrics.pareto' entry {item!r} must be 'min:M' or "
                             f"'max:M' with M one of {', '.join(METRICS)}")
    cfg["pareto"] = list(pareto)
    cons = data.get("constraints", {})
    for key, b in cons.items():
        if key not in METRICS or not isinstance(b, dict) or not set(b) <= {"min", "max"}:
            raise StudyError(f"{path}: 'constraints.{key}' must be a metric with min/max bounds")
    cfg["constraints"] = {k: {e: float(v) for e, v in b.items()} for k, b in cons.items()}
    if not cfg["workspace_step"] > 0 or cfg["condition_samples"] < 1:
        raise StudyError(f"{path}: 'metrics.workspace_step' and 'condition_samples' must be > 0")
    return cfg


def n_designs(cfg: dict) -> int:
    if cfg["mode"] == "files":
        return len(cfg["geometries"])
    if cfg["mode"] == "random":
        return cfg["samples"]
    return math.prod(int(v[2]) for v in cfg["vary"].values())


def design_params(cfg: dict, i: int) -> dict[str, float]:
    """Design *i*'s varied parameters (grid: row-major over [design.vary] order)."""
    names = list(cfg["vary"])
    if cfg["mode"] == "grid":
        counts = [int(cfg["vary"][k][2]) for k in names]
        idx = np.unravel_index(i, counts)
        return {k: float(np.linspace(*cfg["vary"][k][:2], int(cfg["vary"][k][2]))[j])
                for k, j in zip(names, idx, strict=True)}
    rng = np.random.default_rng([cfg["seed"], i])
    return {k: float(rng.uniform(*cfg["vary"][k])) for k in names}


def _design(cfg: dict, i: int) -> tuple[Geometry, dict]:
    if cfg["mode"] == "files":
        entry = cfg["geometries"][i]
        return geometry_from_dict(entry["data"], source=entry["file"]), {"file": entry["file"]}
    params = design_params(cfg, i)
    return build_classic_6_6(**cfg["fixed"], **params, name=f"design-{i}"), params


def _metrics(geom: Geometry, cfg: dict, i: int) -> list[float]:
    from hexview.workspace import sample_uniform, translational_workspace

    lims = axis_limits(geom)
    vals = [getattr(lims[a], e) for a in AXES for e in ("min", "max")]
    ws = translational_workspace(geom, step=cfg["workspace_step"], error_bound=False,
                                 exact_extents=False, max_points=1)
    pts = sample_uniform(geom, n=cfg["condition_samples"], seed=int(cfg["seed"]) * 1_000_003 + i)
    if len(pts):
        cond = condition_number(geom, np.column_stack([pts, np.zeros((len(pts), 3))]))
        c = [*np.percentile(cond, [50, 95]), cond.max()]
    else:
        c = [math.nan] * 3
    return vals + [ws.volume_mm3, *c]


def evaluate_sweep(config: dict, start: int, stop: int) -> dict[str, object]:
    """Rows ``start..stop-1`` of the design table: index, parameters, metrics, valid, error."""
    rows_p, rows_m, valid, error = [], [], [], []
    for i in range(start, stop):
        try:
            geom, params = _design(config, i)
            m = _metrics(geom, config, i)
            ok, err = True, ""
        except (GeometryError, ValueError) as exc:
            params = ({"file": config["geometries"][i]["file"]} if config["mode"] == "files"
                      else design_params(config, i))
            m, ok, err = [math.nan] * len(METRICS), False, str(exc)
        rows_p.append(params)
        rows_m.append(m)
        valid.append(ok)
        error.append(err)
    cols: dict[str, object] = {"design": np.arange(start, stop)}
    for k in rows_p[0]:
        vals = [p[k] for p in rows_p]
        cols[k] = vals if isinstance(vals[0], str) else np.array(vals, float)
    m_arr = np.array(rows_m, float).reshape(stop - start, len(METRICS))
    cols.update({k: m_arr[:, j] for j, k in enumerate(METRICS)})
    cols["valid"] = np.array(valid)
    cols["error"] = error
    return cols


def pareto_front(table: dict[str, np.ndarray], objectives: list[str],
                 constraints: dict[str, dict] | None = None) -> np.ndarray:
    """Indices (rows) of the non-dominated valid designs, best first by the first objective.

    ``objectives``: ``"max:metric"`` / ``"min:metric"``. ``constraints``: metric → {min, max};
    rows outside them (or invalid, or with a NaN objective) are not candidates.
    """
    ok = np.asarray(table["valid"], bool).copy()
    cols = []
    for item in objectives:
        sense, _, metric = item.partition(":")
        v = np.asarray(table[metric], float)
        cols.append(-v if sense == "max" else v)  # minimise everything
        ok &= np.isfinite(v)
    for metric, b in (constraints or {}).items():
        v = np.asarray(table[metric], float)
        ok &= np.isfinite(v) & (v >= b.get("min", -np.inf)) & (v <= b.get("max", np.inf))
    cand = np.flatnonzero(ok)
    if not len(cand):
        return cand
    f = np.column_stack(cols)[cand]
    # lexicographic order: a point can only be dominated by one before it, so one pass that
    # checks each point against the front found so far suffices (O(n · front size))
    order = np.lexsort(f.T[::-1])
    front: list[int] = []
    for k in order:
        if front:
            g = f[front]
            if np.any(np.all(g <= f[k], axis=1) & np.any(g < f[k], axis=1)):
                continue
        front.append(int(k))
    return cand[np.array(front, dtype=int)]
