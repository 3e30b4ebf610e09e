"""Monte Carlo tolerance study: how joint (CMM) and stroke uncertainty spread the axis limits,
the workspace volume and the pose error.

Sample *i* perturbs every joint coordinate of the nominal geometry by an independent normal
draw of σ = ``joints_sigma_um`` and each leg's two stroke ends (its shortest and longest length)
by σ = ``stroke_sigma_mm``; the draw comes from ``numpy.random.default_rng([seed, i])``, so a
sample does not depend on how the run is chunked or where it runs. For each perturbed machine:

- the axis limits (:func:`hexview.limits.axis_limits`, moving one axis alone from home);
- the translational workspace volume at home orientation (exact method, ``workspace_step``);
- the pose error when the *nominal* model drives the perturbed machine: the controller
  commands ``IK_nominal(pose)``, the real platform sits at ``FK_perturbed`` of those lengths;
  the largest translation error (mm) and rotation error (deg) over a pose set.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field

import numpy as np

from hexview.geometry import Geometry, geometry_from_dict, geometry_to_toml
from hexview.kinematics import forward_kinematics, leg_lengths
from hexview.limits import AXES, axis_limits

__all__ = [
    "INPUTS",
    "LIMIT_RESULTS",
    "RESULTS",
    "PerturbedGeometry",
    "default_pose_set",
    "evaluate_tolerance",
    "summarize_tolerance",
    "tolerance_config",
]

#: Perturbed inputs, in the order of the sample table: joint coordinates in µm, stroke ends in mm.
INPUTS = tuple(
    [f"{side}{j}_d{c}" for side in ("base", "platform") for j in range(1, 7) for c in "xyz"]
    + [f"stroke{j}_{end}" for j in range(1, 7) for end in ("low", "high")]
)
LIMIT_RESULTS = tuple(f"{a}_{end}" for a in AXES for end in ("min", "max"))
RESULTS = LIMIT_RESULTS + ("volume_mm3", "pose_error_mm", "pose_error_deg")


@dataclass(frozen=True, eq=False)
class PerturbedGeometry(Geometry):
    """A geometry whose legs' shortest/longest lengths are shifted individually, mm.

    ``stroke_low_delta[i]`` moves leg *i*'s shortest length, ``stroke_high_delta[i]`` its
    longest (positive: longer); everything that reads ``length_min``/``length_max``
    (constraints, limits, workspace) sees them.
    """

    stroke_low_delta: np.ndarray = field(default_factory=lambda: np.zeros(6))
    stroke_high_delta: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @property
    def length_min(self) -> np.ndarray:
        return self.home_lengths - self.stroke + self.stroke_low_delta

    @property
    def length_max(self) -> np.ndarray:
        return self.home_lengths + self.stroke + self.stroke_high_delta


def default_pose_set(geom: Geometry, fraction: float = 0.5) -> np.ndarray:
    """Home and the 12 poses at ``fraction`` of each nominal axis limit, (13, 6) mm/deg."""
    lims = axis_limits(geom)
    poses = [np.zeros(6)]
    for k, a in enumerate(AXES):
        for v in (lims[a].min, lims[a].max):
            p = np.zeros(6)
            p[k] = fraction * v
            poses.append(p)
    return np.array(poses)


def tolerance_config(geom: Geometry, *, joints_sigma_um: float, stroke_sigma_mm: float,
                     seed: int = 0, workspace_step: float = 1.0,
                     poses: np.ndarray | None = None) -> dict:
    """The JSON-able settings of a run (they identify it for restarts)."""
    if joints_sigma_um < 0 or stroke_sigma_mm < 0:
        raise ValueError("the sigmas must not be negative")
    if not workspace_step > 0:
        raise ValueError(f"workspace step must be positive, got {workspace_step}")
    poses = default_pose_set(geom) if poses is None else np.atleast_2d(np.asarray(poses, float))
    if poses.shape[1:] != (6,):
        raise ValueError(f"poses must be (N, 6), got {poses.shape}")
    return {
        "geometry_toml": geometry_to_toml(geom),
        "joints_sigma_um": float(joints_sigma_um),
        "stroke_sigma_mm": float(stroke_sigma_mm),
        "seed": int(seed),
        "workspace_step": float(workspace_step),
        "poses": poses.tolist(),
    }


@functools.lru_cache(maxsize=8)
def _nominal(toml_text: str) -> Geometry:
    return geometry_from_dict(tomllib.loads(toml_text), source="<tolerance nominal>")


def perturbation(config: dict, i: int) -> np.ndarray:
    """Sample *i*'s input vector in :data:`INPUTS` order (µm for joints, mm for strokes)."""
    rng = np.random.default_rng([int(config["seed"]), int(i)])
    joints = rng.normal(0.0, config["joints_sigma_um"], 36)
    strokes = rng.normal(0.0, config["stroke_sigma_mm"], 12)
    return np.concatenate([joints, strokes])


def perturbed_geometry(nominal: Geometry, delta: np.ndarray) -> PerturbedGeometry:
    d_joint = delta[:36].reshape(2, 6, 3) * 1e-3  # µm -> mm
    d_stroke = delta[36:].reshape(6, 2)
    return PerturbedGeometry(
        base_joints=nominal.base_joints + d_joint[0],
        platform_joints=nominal.platform_joints + d_joint[1],
        home_z=nominal.home_z, stroke=nominal.stroke, max_inclination=nominal.max_inclination,
        home_offset=nominal.home_offset, base_axes=nominal.base_axes,
        platform_axes=nominal.platform_axes, name=f"{nominal.name} (perturbed)",
        source="tolerance sample", stroke_low_delta=d_stroke[:, 0],
        stroke_high_delta=d_stroke[:, 1],
    )


def _results(nominal: Geometry, geom: Geometry, poses: np.ndarray, step: float) -> np.ndarray:
    from hexview.workspace import translational_workspace

    out = np.full(len(RESULTS), np.nan)
    try:
        lims = axis_limits(geom)
    except ValueError:  # home infeasible for this machine: no limits
        lims = None
    if lims is not None:
        out[:12] = [getattr(lims[a], end) for a in AXES for end in ("min", "max")]
    # max_points=1: only the volume is wanted, not the cloud
    ws = translational_workspace(geom, step=step, error_bound=False, exact_extents=False,
                                 max_points=1)
    out[12] = ws.volume_mm3
    fk = forward_kinematics(geom, leg_lengths(nominal, poses), seed=poses, tol=1e-10)
    if fk.all_converged:
        err = fk.poses - poses
        out[13] = float(np.linalg.norm(err[:, :3], axis=1).max())
        out[14] = float(np.abs(err[:, 3:]).max())
    return out


def evaluate_tolerance(config: dict, start: int, stop: int) -> dict[str, np.ndarray]:
    """Rows ``start..stop-1`` of the sample table: index, inputs, results (NaN: not found)."""
    nominal = _nominal(config["geometry_toml"])
    poses = np.asarray(config["poses"], dtype=float)
    idx = np.arange(start, stop)
    inputs = np.array([perturbation(config, i) for i in idx]).reshape(len(idx), len(INPUTS))
    res = np.array([_results(nominal, perturbed_geometry(nominal, d), poses,
                             config["workspace_step"]) for d in inputs])
    res = res.reshape(len(idx), len(RESULTS))
    cols: dict[str, np.ndarray] = {"sample": idx}
    cols.update({k: inputs[:, j] for j, k in enumerate(INPUTS)})
    cols.update({k: res[:, j] for j, k in enumerate(RESULTS)})
    return cols


def nominal_results(config: dict) -> dict[str, float]:
    """The results of the unperturbed machine (same settings)."""
    nominal = _nominal(config["geometry_toml"])
    res = _results(nominal, nominal, np.asarray(config["poses"], float), config["workspace_step"])
    return dict(zip(RESULTS, res.tolist(), strict=True))


def _pcts(v: np.ndarray) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if not len(v):
        return {"p5": None, "p50": None, "p95": None, "std": None}
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    return {"p5": float(p5), "p50": float(p50), "p95": float(p95), "std": float(np.std(v))}


def sensitivities(table: dict[str, np.ndarray], config: dict, top: int = 3) -> dict[str, dict]:
    """Which inputs move each result most, from a linear least-squares fit over the samples.

    Each result is regressed on all inputs in units of their σ (plus an intercept); with fewer
    than twice as many samples as inputs, each input's marginal slope is used instead (the
    inputs are independent, so it estimates the same coefficient, only noisier). For the
    ``top`` inputs by |coefficient|: ``per_sigma`` (the result's change per 1σ of that input)
    and ``variance_share`` (coefficient² / (Σ coefficients² + the residual variance), the
    input's share of the modelled variance). ``r2`` is the joint fit's.
    """
    sig = np.array([config["joints_sigma_um"]] * 36 + [config["stroke_sigma_mm"]] * 12)
    used = sig > 0
    names = [n for n, u in zip(INPUTS, used, strict=True) if u]
    x = np.column_stack([table[n] for n in names]) / sig[used] if used.any() else None
    out = {}
    for r in RESULTS:
        y = np.asarray(table[r], float)
        ok = np.isfinite(y)
        if x is None or ok.sum() < 3 or np.var(y[ok]) == 0:
            out[r] = {"r2": None, "method": None, "top": []}
            continue
        xs, ys = x[ok], y[ok]
        var = float(np.var(ys))
        if ok.sum() > 2 * xs.shape[1]:  # enough samples for the joint fit
            a = np.column_stack([np.ones(len(ys)), xs])
            coef, *_ = np.linalg.lstsq(a, ys, rcond=None)
            b, method = coef[1:], "joint least squares"
            resid = float(np.var(ys - a @ coef))
            r2 = 1 - resid / var
        else:  # independent inputs: each marginal slope estimates its coefficient
            xc = xs - xs.mean(axis=0)
            b = xc.T @ (ys - ys.mean()) / np.maximum((xc ** 2).sum(axis=0), 1e-300)
            method, r2, resid = "marginal slopes", None, max(var - float(np.sum(b**2)), 0.0)
        # the model's variance (Σ b² + residual) as the whole, so that the shares add up to
        # at most 1 even where the limit is a kinked function (another leg takes over)
        total = float(np.sum(b ** 2)) + resid
        order = np.argsort(-np.abs(b))[:top]
        out[r] = {
            "r2": r2,
            "method": method,
            "top": [{"input": names[k], "per_sigma": float(b[k]),
                     "variance_share": float(b[k] ** 2 / total)} for k in order],
        }
    return out


def summarize_tolerance(table: dict[str, np.ndarray], config: dict,
                        nominal: dict[str, float] | None = None) -> dict:
    """The ``--json`` object: per axis ``{"min": {"p5", "p50", "p95", …}, "max": …}``,
    ``volume_mm3``, ``pose_error_mm``, ``pose_error_deg`` and the sensitivities."""
    nominal = nominal if nominal is not None else nominal_results(config)
    out: dict = {
        "samples": int(len(table["sample"])),
        "seed": config["seed"],
        "joints_sigma_um": config["joints_sigma_um"],
        "stroke_sigma_mm": config["stroke_sigma_mm"],
        "workspace_step_mm": config["workspace_step"],
        "pose_set": config["poses"],
    }
    for a in AXES:
        out[a] = {end: {**_pcts(np.asarray(table[f"{a}_{end}"], float)),
                        "nominal": nominal[f"{a}_{end}"]} for end in ("min", "max")}
    for r in ("volume_mm3", "pose_error_mm", "pose_error_deg"):
        out[r] = {**_pcts(np.asarray(table[r], float)), "nominal": nominal[r]}
    out["failed"] = {r: int(np.sum(~np.isfinite(np.asarray(table[r], float)))) for r in RESULTS}
    out["sensitivity"] = sensitivities(table, config)
    return out
