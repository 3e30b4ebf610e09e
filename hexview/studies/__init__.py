"""Studies at scale on dask.distributed: tolerances, design sweeps and lot diagnosis.

Public API::

    run_tolerance(geom, joints_sigma_um=..., stroke_sigma_mm=..., samples=N, workdir=...)
    run_sweep(spec_path, workdir=...)             -> (table, pareto rows)
    run_diagnose_batch(paths, workdir=...)        -> {"machines": …, "lot": …}
    Execution(scheduler=None | "serial" | "tcp://HOST:PORT", workers=…, client=…)

Every study is chunked into tasks of about a second, streamed to Parquet parts in a work folder
as they finish, and restartable (finished parts are skipped). Dask and pyarrow come with the
optional extra ``hexview[scale]``. See docs/scale.md.
"""

from hexview.studies._engine import Execution, ScaleError, StudyError, run_study
from hexview.studies.api import run_diagnose_batch, run_sweep, run_tolerance

__all__ = [
    "Execution",
    "ScaleError",
    "StudyError",
    "run_diagnose_batch",
    "run_study",
    "run_sweep",
    "run_tolerance",
]
