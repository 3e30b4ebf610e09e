"""The three studies as plain functions (the CLI commands are thin shells over these)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hexview.geometry import Geometry
from hexview.studies._engine import Execution, StudyError, run_study

__all__ = ["run_diagnose_batch", "run_sweep", "run_tolerance"]


def run_tolerance(geom: Geometry, *, joints_sigma_um: float, stroke_sigma_mm: float,
                  samples: int, workdir: str | Path, seed: int = 0,
                  workspace_step: float = 1.0, poses: np.ndarray | None = None,
                  execution: Execution | None = None) -> tuple[dict, dict]:
    """Monte Carlo tolerance study (:mod:`hexview.studies.tolerance`).

    Returns
    -------
    summary : dict
        The ``--json`` object (percentiles per axis limit, volume, pose error; sensitivities).
    table : dict
        column → array, one row per sample: inputs (µm / mm) and results.
    """
    from hexview.studies.tolerance import evaluate_tolerance, summarize_tolerance, tolerance_config

    if samples < 1:
        raise StudyError(f"--samples must be at least 1, got {samples}")
    try:
        cfg = tolerance_config(geom, joints_sigma_um=joints_sigma_um,
                               stroke_sigma_mm=stroke_sigma_mm, seed=seed,
                               workspace_step=workspace_step, poses=poses)
    except ValueError as exc:
        raise StudyError(str(exc)) from None
    table = run_study("tolerance", evaluate_tolerance, cfg, samples, workdir, execution)
    summary = summarize_tolerance(table, cfg)
    summary["geometry"] = geom.name
    return summary, table


def run_sweep(spec: str | Path | dict, *, workdir: str | Path,
              execution: Execution | None = None) -> tuple[dict, np.ndarray, dict]:
    """Evaluate a design sweep (:mod:`hexview.studies.sweep`).

    Returns
    -------
    table : dict
        column → array, one row per design.
    front : (K,) int array
        Rows of the Pareto front of ``metrics.pareto`` (within ``[constraints]``).
    config : dict
        The checked spec.
    """
    from hexview.studies.sweep import evaluate_sweep, load_sweep_spec, n_designs, pareto_front

    cfg = spec if isinstance(spec, dict) else load_sweep_spec(spec)
    table = run_study("sweep", evaluate_sweep, cfg, n_designs(cfg), workdir, execution)
    return table, pareto_front(table, cfg["pareto"], cfg["constraints"]), cfg


def run_diagnose_batch(paths: list[str | Path], *, workdir: str | Path,
                       geometry: str | Path | None = None, k_sigma: float = 3.0,
                       execution: Execution | None = None) -> dict:
    """Diagnose many recordings (:mod:`hexview.studies.batch`), one task per recording.

    Returns
    -------
    dict
        ``{"machines": {serial: [finding rows]}, "lot": lot statistics}``.
    """
    from hexview.studies.batch import evaluate_batch, findings_by_machine, lot_statistics

    files = sorted(str(Path(p).resolve()) for p in paths)
    if not files:
        raise StudyError("no recordings given")
    cfg = {"recordings": files, "geometry": str(geometry) if geometry else None}
    ex = execution or Execution()
    if ex.chunk is None:  # a diagnosis is already about a second or more: one per task
        ex = Execution(**{**ex.__dict__, "chunk": 1})
    table = run_study("diagnose-batch", evaluate_batch, cfg, len(files), workdir, ex)
    machines = findings_by_machine(table)
    return {"machines": machines, "lot": lot_statistics(machines, k_sigma)}
