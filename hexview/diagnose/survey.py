"""Survey recordings (channel C2): settled poses with an external pose measurement.

Residual ``r = IK(nominal, ext) − meas_L`` per leg (mm); it is mapped to pose space with the
inverse Jacobian and whitened per axis, so that metrology noise (per axis) is the unit. Every
survey effect is linear in its parameters here (compliance in 1/k, thermal drift in the strain
for each tau of a grid), so groups are selected greedily by exact linear least squares.
"""

from __future__ import annotations

import numpy as np

from hexview.diagnose.effects import EFFECTS, survey_columns
from hexview.diagnose.noise import autocorr_inflation, excess_z
from hexview.diagnose.result import Finding
from hexview.geometry import Geometry
from hexview.kinematics import jacobian, leg_lengths

__all__ = ["analyse_survey_arrays"]

AXES = ("x", "y", "z", "rx", "ry", "rz")


def _lstsq(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Column-scaled least squares: coefficients, RSS, covariance factor (AᵀA)⁻¹."""
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    an = a / scale
    coef, *_ = np.linalg.lstsq(an, b, rcond=1e-10)
    res = b - an @ coef
    cov = np.linalg.pinv(an.T @ an, rcond=1e-12) / np.outer(scale, scale)
    return coef / scale, float(res @ res), cov


def analyse_survey_arrays(geom: Geometry, t: np.ndarray, ext: np.ndarray, meas: np.ndarray,
                          payload_kg: np.ndarray, com_mm: np.ndarray, margin: float = 10.0,
                          folds: int = 5, max_groups: int = 14) -> dict:
    """Diagnose one survey. Returns the pieces of a :class:`Diagnosis` as a dict."""
    ok = np.isfinite(ext).all(axis=1) & np.isfinite(meas).all(axis=1)
    t, ext, meas = t[ok], ext[ok], meas[ok]
    payload = np.broadcast_to(np.asarray(payload_kg, float), ok.shape)[ok]
    n = len(t)
    r = leg_lengths(geom, ext) - meas  # (n, 6) mm
    jinv = np.linalg.inv(jacobian(geom, ext))  # pose per leg

    def to_pose(x: np.ndarray) -> np.ndarray:  # (n, 6, k) leg-space -> (n, 6, k) pose-space
        return np.einsum("nij,njk->nik", jinv, x)

    span = max(float(t[-1] - t[0]), 1e-9)
    taus = span * np.array([0.1, 0.3, 1.0, 3.0])
    groups: dict[str, tuple[str, str, list[str], np.ndarray]] = {}
    for k, tau in enumerate(taus):
        g = survey_columns(geom, ext, meas, t, payload, com_mm, tau)
        if k == 0:
            groups.update({kk: v for kk, v in g.items() if kk != "thermal_drift"})
        groups[f"thermal_drift:tau{k}"] = g["thermal_drift"]
    pose_cols = {k: to_pose(v[3]) for k, v in groups.items()}
    e0 = to_pose(r[..., None])[..., 0]  # (n, 6) pose residual (mm, deg)

    # -- noise floor per pose axis: residual of the saturated model ----------------------
    sat = [k for k in groups if not k.startswith("thermal_drift:") or k.endswith("tau1")]
    p_sat = sum(pose_cols[k].shape[2] for k in sat)
    # full 6×6 covariance of the pose residual (leg quantisation and metrology mix the axes),
    # from the saturated fit, dof-corrected and raised by one standard error of a variance
    # estimate so that a chance underestimate does not turn into false alarms
    cov_pose = np.diag(np.maximum(np.var(e0, axis=0), 1e-24))
    dof = max(2.0, n - p_sat / 6.0)
    for _ in range(3):
        linv = np.linalg.inv(np.linalg.cholesky(cov_pose))
        a = np.concatenate([np.einsum("ij,njk->nik", linv, pose_cols[k]).reshape(n * 6, -1)
                            for k in sat], axis=1)
        b = np.einsum("ij,nj->ni", linv, e0).ravel()
        coef, _, _ = _lstsq(a, b)
        res_w = (b - a @ coef).reshape(n, 6)
        res = np.einsum("ij,nj->ni", np.linalg.cholesky(cov_pose), res_w)
        cov_pose = res.T @ res / dof * (1.0 + np.sqrt(2.0 / dof)) + np.eye(6) * 1e-24
    linv = np.linalg.inv(np.linalg.cholesky(cov_pose))
    sig = np.sqrt(np.diag(cov_pose))

    def whiten(x: np.ndarray) -> np.ndarray:
        return np.einsum("ij,nj...->ni...", linv, x)

    noise = {"sigma_pose": dict(zip(AXES, sig.tolist(), strict=True)),
             "correlation_pose": (cov_pose / np.outer(sig, sig)).round(3).tolist(),
             "units": "mm for x, y, z; deg for rx, ry, rz",
             "method": f"residual covariance of the saturated linear model ({p_sat} parameters, "
                       f"{n} poses), raised by one standard error"}

    def design(keys: list[str], rows: np.ndarray | None = None) -> np.ndarray:
        if not keys:
            return np.zeros((n * 6 if rows is None else rows.sum() * 6, 0))
        cols = [whiten(pose_cols[k]) for k in keys]
        a = np.concatenate(cols, axis=2)
        if rows is not None:
            a = a[rows]
        return a.reshape(-1, a.shape[2])

    z0 = whiten(e0)
    b_all = z0.ravel()
    n_obs = b_all.size

    def fit(keys: list[str], rows: np.ndarray | None = None):
        a = design(keys, rows)
        b = (z0[rows] if rows is not None else z0).ravel()
        if a.shape[1] == 0:
            return np.zeros(0), float(b @ b), np.zeros((0, 0)), b
        coef, rss, cov = _lstsq(a, b)
        return coef, rss, cov, b - a @ coef

    # -- greedy forward selection of groups ---------------------------------------------------
    sel: list[str] = []
    _, rss_cur, _, _ = fit(sel)
    ranking: dict[str, float] = {}
    delta: dict[str, float] = {}
    for _ in range(max_groups):
        best = (np.inf, None, None)
        scored = []
        for k in groups:
            if k in sel or (k.startswith("thermal_drift") and any(
                    s.startswith("thermal_drift") for s in sel)):
                continue
            _, rss_k, _, res_k = fit(sel + [k])
            kk = pose_cols[k].shape[2]
            # rank on the plain BIC; the autocorrelation correction (which differs a little
            # from candidate to candidate) is applied to the significance test only
            scored.append((rss_k - rss_cur + kk * np.log(n_obs), k, rss_k, res_k, kk))
        for _, k, rss_k, res_k, kk in sorted(scored, key=lambda x: x[0]):
            infl = autocorr_inflation(res_k.reshape(n, 6))
            dbic = (rss_k - rss_cur) / infl + kk * np.log(n_obs / infl)
            label = k if not k.startswith("thermal") else "thermal_drift"
            ranking[label] = min(ranking.get(label, np.inf), dbic)
            if best[1] is None:
                best = (dbic, k, rss_k)
        if best[1] is None or best[0] > -margin:
            break
        if best[1].startswith("joint_position:"):
            # hierarchy: a joint shift must beat the (1-parameter) offset of its own leg by
            # the margin; its along-leg part is nearly collinear with that offset
            lo_key = f"leg_offset:L{best[1][-1]}"
            if lo_key not in sel:
                _, rss_lo, _, res_lo = fit(sel + [lo_key])
                infl = autocorr_inflation(res_lo.reshape(n, 6))
                dbic_lo = (rss_lo - rss_cur) / infl + np.log(n_obs / infl)
                if dbic_lo < -margin and dbic_lo - best[0] < margin:
                    best = (dbic_lo, lo_key, rss_lo)
        sel.append(best[1])
        delta[best[1]] = best[0]
        rss_cur = best[2]
    # backward pass: a joint shift that a leg offset of its own leg explains within the
    # margin becomes that offset; then drop groups whose removal costs less than the margin
    def bic(keys: list[str]) -> float:
        _, rss_k, _, res_k = fit(keys)
        infl = autocorr_inflation(res_k.reshape(n, 6))
        kk = sum(pose_cols[k].shape[2] for k in keys)
        return rss_k / infl + kk * np.log(n_obs / infl)

    for k in [k for k in sel if k.startswith("joint_position:")]:
        lo_key = f"leg_offset:L{k[-1]}"
        if lo_key in sel:
            continue
        swapped = [lo_key if x == k else x for x in sel]
        if bic(swapped) < bic(sel) + margin:
            delta[lo_key] = delta.pop(k)
            sel = swapped
    changed = True
    while changed and sel:
        changed = False
        b_all_sel = bic(sel)
        for k in list(sel):
            rest = [x for x in sel if x != k]
            if bic(rest) - b_all_sel < margin:
                sel = rest
                delta.pop(k, None)
                changed = True
                break
    if sel:  # evidence of each kept group: the BIC it saves in the final model
        b_final = bic(sel)
        delta = {k: b_final - bic([x for x in sel if x != k]) for k in sel}
    coef, rss_cur, cov, res_w = fit(sel)
    infl_after = autocorr_inflation(res_w.reshape(n, 6))
    cov = cov * max(1.0, infl_after) * max(1.0, rss_cur / max(1, n_obs - len(coef)))

    # leg-space predictions (mm) for the fit block
    def leg_pred(keys: list[str], c: np.ndarray) -> np.ndarray:
        out = np.zeros((n, 6))
        k0 = 0
        for k in keys:
            cols = groups[k][3]
            out += cols @ c[k0:k0 + cols.shape[2]]
            k0 += cols.shape[2]
        return out

    after = r - leg_pred(sel, coef)
    # blocked CV in time order
    order = np.argsort(t)
    edges = np.linspace(0, n, folds + 1).astype(int)
    held_after = np.zeros_like(r)
    for f in range(folds):
        test = np.zeros(n, bool)
        test[order[edges[f]:edges[f + 1]]] = True
        if sel:
            c_f, *_ = fit(sel, ~test)
            held_after[test] = (r - leg_pred(sel, c_f))[test]
        else:
            held_after[test] = r[test]

    # -- findings ------------------------------------------------------------------------------
    findings: list[Finding] = []
    sd = np.sqrt(np.clip(np.diag(cov), 0, None)) if len(coef) else np.zeros(0)
    by_effect: dict[str, dict] = {}
    k0 = 0
    for k in sel:
        name, desc, keys, cols = groups[k]
        w = cols.shape[2]
        c, s = coef[k0:k0 + w], sd[k0:k0 + w]
        k0 += w
        e = by_effect.setdefault(name, {"params": {}, "unc": {}, "legs": set(), "joints": [],
                                        "dbic": 0.0, "groups": {}})
        e["dbic"] += delta[k]
        e["groups"][desc] = delta[k]
        if name == "compliance":
            kval = 1.0 / c[0] if c[0] != 0 else np.inf
            e["params"]["stiffness_N_per_um"] = float(kval)
            e["unc"]["stiffness_N_per_um"] = float(s[0] / c[0] ** 2) if c[0] else np.inf
            e["legs"].update(range(1, 7))
        elif name == "thermal_drift":
            tau = taus[int(k[-1])]
            e["params"].update({"strain": float(c[0]), "tau_s": float(tau)})
            e["unc"].update({"strain": float(s[0]), "tau_s": float(tau)})
            e["legs"].update(range(1, 7))
        else:
            for key, v, u in zip(keys, c, s, strict=True):
                e["params"][key] = float(v)
                e["unc"][key] = float(u)
            if name == "joint_position":
                e["joints"].append(keys[0].split("_")[0])
                e["legs"].add(int(keys[0].split("_")[0][-1]))
            else:
                e["legs"].add(int(keys[0][1:]))
    if "thermal_drift" in by_effect:  # refine tau by a 1-D search around the grid value
        ref = _refine_thermal(geom, ext, meas, t, payload, com_mm, sel, groups, pose_cols,
                              whiten, z0)
        after = r - ref.pop("pred")
        by_effect["thermal_drift"]["params"] = ref["params"]
        by_effect["thermal_drift"]["unc"] = ref["unc"]
    if "thermal_drift" in by_effect:
        th = by_effect["thermal_drift"]
        prof = 1 - np.exp(-t.max() / th["params"]["tau_s"])
        th["strain_at_end"] = float(th["params"]["strain"] * prof)
        th["groups"]["note"] = ("final strain and tau are strongly correlated when tau is not "
                                "short compared with the run; strain_at_end is the well-"
                                "determined combination")
    for name, e in by_effect.items():
        extra = {"delta_bic_per_group": e["groups"]}
        if "strain_at_end" in e:
            extra["strain_at_end"] = e["strain_at_end"]
        findings.append(Finding(name, e["params"], e["unc"], sorted(e["legs"]),
                                sorted(e["joints"]), EFFECTS[name].explanation, e["dbic"], extra))

    # -- localisation ------------------------------------------------------------------------
    infl0 = autocorr_inflation(z0)
    ax_ex = [excess_z(z0[:, a], infl0) for a in range(6)]
    flagged_axes = [AXES[a] for a in range(6)
                    if ax_ex[a] > 5.0 and np.mean(z0[:, a] ** 2) > 1.2]
    leg_rms = np.sqrt(np.mean(r ** 2, axis=0))
    legs_out = sorted({leg for f in findings for leg in f.legs})
    detected = bool(findings) or bool(flagged_axes)
    channels = [f"ext_{a}" for a in flagged_axes] or (
        [f"meas_L{i}" for i in legs_out] if findings else [])
    # pose regions: correlation of |residual| with each commanded coordinate
    regions = {}
    if detected:
        mag = np.linalg.norm(z0, axis=1)
        for a in range(6):
            cc = np.corrcoef(np.abs(ext[:, a]), mag)[0, 1] if np.std(ext[:, a]) > 0 else 0.0
            regions[AXES[a]] = float(cc)
    windows = []
    if detected and "thermal_drift" in by_effect:
        windows = [[float(t.min()), float(t.max())]]
    rms_b, rms_a = float(np.sqrt(np.mean(r ** 2))), float(np.sqrt(np.mean(after ** 2)))
    if not detected:
        summary = ("The external poses match the nominal model within the metrology noise "
                   f"(σ ≈ {sig[:3].mean() * 1e6:.0f} nm, "
                   f"{np.radians(sig[3:].mean()) * 1e9:.0f} nrad); "
                   "no effect is needed.")
    else:
        names = ", ".join(f"{f.name} (legs {f.legs})" if f.name != "joint_position"
                          else f"joint_position ({', '.join(f.joints)})" for f in findings)
        summary = (f"Pose residual above the metrology noise on {', '.join(channels) or 'legs'}"
                   f" (leg-space RMS {rms_b * 1e3:.3f} µm); explained by "
                   f"{names or 'nothing in the library'}; leg-space RMS after "
                   f"{rms_a * 1e3:.3f} µm.")
    mismatch = {"detected": detected, "channels": channels, "legs": legs_out,
                "time_windows": windows, "summary": summary,
                "excess_sigma_per_axis": dict(zip(AXES, ax_ex, strict=True)),
                "leg_rms_before_mm": leg_rms.tolist(), "pose_region_correlation": regions}
    from hexview.diagnose.tracking import _fit_block

    fit_out = _fit_block(r, after, r, held_after, "mm (leg space)")
    pose_after = to_pose(after[..., None])[..., 0]
    fit_out["pose_space"] = {a: {"rms_before": float(np.sqrt(np.mean(e0[:, i] ** 2))),
                                 "rms_after": float(np.sqrt(np.mean(pose_after[:, i] ** 2))),
                                 "unit": "mm" if i < 3 else "deg"}
                             for i, a in enumerate(AXES)}
    unident = []
    if not np.any(payload > 0):
        unident.append({"name": "compliance", "reason": "payload_kg is 0 or missing, so the "
                        "leg forces (and the deflection) are unknown"})
    elif np.ptp(payload) == 0:
        unident.append({"name": "compliance (mean part)", "reason": "a single payload: the "
                        "pose-independent part of the deflection is indistinguishable from leg "
                        "offsets; only its pose dependence is tested"})
    for nm in ("backlash", "servo_lag", "resonance"):
        unident.append({"name": nm, "reason": "settled poses carry no dynamics: needs a "
                        "tracking recording (commanded vs measured legs over time)"})
    unident.append({"name": "joint_mount_tilt", "reason": "joint angle limits only show in a "
                    "limits recording"})
    unident.append({"name": "joint_position (along-leg component)", "reason": "nearly "
                    "collinear with leg_offset in a small workspace; read the offsets and "
                    "the along-leg joint shifts as one combined parameter"})
    cands = [{"name": k, "best_delta_bic": v, "selected": any(
        (s == k) or (k == "thermal_drift" and s.startswith("thermal")) for s in sel)}
        for k, v in sorted(ranking.items(), key=lambda kv: kv[1])]
    return dict(mismatch=mismatch, findings=findings, fit=fit_out, unidentifiable=unident,
                candidates=cands[:25], noise=noise,
                plot_data={"t": t, "before": r, "after": after, "held_after": held_after,
                           "sigma": None, "windows": windows,
                           "channels": [f"L{i}" for i in range(1, 7)], "units": "mm",
                           "pose_before": e0, "pose_after": pose_after})


def _refine_thermal(geom, ext, meas, t, payload, com_mm, sel, groups, pose_cols, whiten, z0
                    ) -> dict:
    from scipy.optimize import minimize_scalar

    n = len(t)
    others = [k for k in sel if not k.startswith("thermal")]
    a_o = np.concatenate([whiten(pose_cols[k]) for k in others], axis=2) \
        if others else np.zeros((n, 6, 0))
    jinv = None

    def rss_for(logtau: float) -> tuple[float, np.ndarray, np.ndarray]:
        nonlocal jinv
        g = survey_columns(geom, ext, meas, t, payload, com_mm, float(np.exp(logtau)))
        if jinv is None:
            jinv = np.linalg.inv(jacobian(geom, ext))
        col = whiten(np.einsum("nij,njk->nik", jinv, g["thermal_drift"][3]))
        a = np.concatenate([a_o, col], axis=2).reshape(n * 6, -1)
        coef, rss, cov = _lstsq(a, z0.ravel())
        return rss, coef, cov

    span = max(float(t[-1] - t[0]), 1e-9)
    res = minimize_scalar(lambda x: rss_for(x)[0], bounds=(np.log(span * 0.02),
                                                           np.log(span * 20)), method="bounded")
    rss, coef, cov = rss_for(res.x)
    tau = float(np.exp(res.x))
    th_cols = survey_columns(geom, ext, meas, t, payload, com_mm, tau)["thermal_drift"][3]
    pred = th_cols[..., 0] * coef[-1]
    k0 = 0
    for k in others:
        cols = groups[k][3]
        pred = pred + cols @ coef[k0:k0 + cols.shape[2]]
        k0 += cols.shape[2]
    # curvature of RSS in log tau gives a rough 1-sigma
    h = 0.05
    c2 = (rss_for(res.x + h)[0] - 2 * rss + rss_for(res.x - h)[0]) / h ** 2
    s_log = np.sqrt(2.0 / c2) if c2 > 0 else np.inf
    return {"pred": pred, "params": {"strain": float(coef[-1]), "tau_s": tau},
            "unc": {"strain": float(np.sqrt(max(cov[-1, -1], 0))), "tau_s": float(tau * s_log)}}
