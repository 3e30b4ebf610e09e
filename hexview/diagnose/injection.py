"""Injection–recovery: conceal an effect in a simulated recording, diagnose it blind, score.

Recordings come from the project's simulated controller (:mod:`hexview.sim`) — the diagnosis
never sees the injected key. Limits recordings are made from an independent implementation of
the tilted-axis and pivot constraint models written here from DESIGN.md §4 (the simulator does
not produce limits recordings).

Conditions (the "stated conditions" of the tests; amplitudes relative to the noise floor):

* tracking, 3 s of ordinary point-to-point motion at 2 kHz, 50 nm encoders (σ ≈ 14 nm):
  ``servo_lag`` tau 15–60 µs (following error ≈ 1–4 σ per sample), ``backlash`` on one random
  leg 40–120 nm full width (half width 1.4–4 σ), ``resonance`` 15–60 Hz, ζ 0.03–0.2, gain
  0.003–0.02 (ringing of a few σ), and the mix backlash + servo_lag;
* survey, 40 settled random poses (±10 mm, ±3°), metrology σ 50 nm / 0.05 µrad:
  ``leg_offset`` on one leg 0.15–0.4 µm, ``leg_scale`` on one leg 15–40 ppm, ``joint_position``
  of one joint moved sideways 3–8 µm, ``compliance`` k 20–80 N/µm with two payloads (0 and
  10 kg), ``thermal_drift`` strain 0.6–1.5 ppm with tau 0.3–1 × the run (scored on the
  growth reached at the end of the run, the identifiable combination), and the mix
  leg_offset + thermal_drift;
* limits, 12 limits (2 repeats), σ 0.05 mm / 0.05°: ``joint_mount_tilt`` −6…−2° (mount axes
  tilted away from the legs, so the inclination limits bind earlier), ``joint_mount_tilt_toward``
  +2…+6° (toward the legs: the inclination-bound limits grow until the stroke binds, so
  any tilt above ~0.1° gives the same limits — the diagnosis must report the tie with
  ``inclination_limit``; its magnitude is not scored), ``pivot_offset`` dz ±(15–40) mm
  (about 10 mm is the detection edge at this σ).

A case is *detected* when the injected effect is named with the right legs/joints (the
``legs`` or ``joints`` list contains the injected ones) — for limits also when the selected
effect is reported as indistinguishable from the injected one (counted as *ambiguous*, shown
separately); a *false alarm* is any effect on a
null recording; the parameter error is the relative error of the injected parameters
(vector norm for joint shifts).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from hexview.effects_file import EffectSpec
from hexview.geometry import Geometry

__all__ = ["CASES", "Case", "Outcome", "draw_case", "run_case", "summarise"]

CASES = {
    "tracking": ("null", "servo_lag", "backlash", "resonance", "backlash+servo_lag"),
    "survey": ("null", "leg_offset", "leg_scale", "joint_position", "compliance",
               "thermal_drift", "leg_offset+thermal_drift"),
    "limits": ("null", "joint_mount_tilt", "joint_mount_tilt_toward", "pivot_offset"),
}


@dataclass
class Case:
    kind: str
    label: str
    seed: int
    effects: list[EffectSpec]
    sim_kw: dict = field(default_factory=dict)


@dataclass
class Outcome:
    case: Case
    found: list[str]
    detected: bool
    false_alarm: bool
    param_error: dict[str, float]
    heldout_gain: float
    seconds: float
    diagnosis: object = None
    ambiguous: bool = False


def _leg(rng: np.random.Generator) -> int:
    return int(rng.integers(1, 7))


def draw_case(kind: str, label: str, seed: int) -> Case:
    """Draw the hidden key of one case (effect parameters) from the stated conditions."""
    rng = np.random.default_rng([seed, zlib.crc32(f"{kind}:{label}".encode())])
    eff: list[EffectSpec] = []
    kw: dict = {}
    for name in ([] if label == "null" else label.split("+")):
        if name == "servo_lag":
            eff.append(EffectSpec("servo_lag", {"tau_s": float(rng.uniform(15e-6, 60e-6))}))
        elif name == "backlash":
            eff.append(EffectSpec("backlash", {f"L{_leg(rng)}": float(rng.uniform(4e-5,
                                                                                  1.2e-4))}))
        elif name == "resonance":
            eff.append(EffectSpec("resonance", {
                "frequency_hz": float(rng.uniform(15, 60)),
                "damping_ratio": float(rng.uniform(0.03, 0.2)),
                "gain": float(rng.uniform(0.003, 0.02))}))
        elif name == "leg_offset":
            eff.append(EffectSpec("leg_offset", {f"L{_leg(rng)}": float(
                rng.choice([-1, 1]) * rng.uniform(1.5e-4, 4e-4))}))
        elif name == "leg_scale":
            eff.append(EffectSpec("leg_scale", {f"L{_leg(rng)}": float(
                rng.choice([-1, 1]) * rng.uniform(15, 40))}))
        elif name == "joint_position":
            side = str(rng.choice(["base", "platform"]))
            j = _leg(rng)
            a = rng.uniform(0, 2 * np.pi)
            m = rng.uniform(3e-3, 8e-3)
            eff.append(EffectSpec("joint_position", {f"{side}{j}_dx": float(m * np.cos(a)),
                                                     f"{side}{j}_dy": float(m * np.sin(a))}))
        elif name == "compliance":
            eff.append(EffectSpec("compliance", {"stiffness_N_per_um":
                                                 float(rng.uniform(20, 80))}))
            kw["two_payloads"] = True
        elif name == "thermal_drift":
            eff.append(EffectSpec("thermal_drift", {"strain": float(rng.uniform(6e-7, 1.5e-6)),
                                                    "tau_frac": float(rng.uniform(0.3, 1.0))}))
        elif name == "joint_mount_tilt":  # axes tilted away from the legs: identifiable
            eff.append(EffectSpec("joint_mount_tilt", {"tilt_deg": float(-rng.uniform(2, 6))}))
        elif name == "joint_mount_tilt_toward":  # toward the legs: the limits turn stroke-bound
            eff.append(EffectSpec("joint_mount_tilt", {"tilt_deg": float(rng.uniform(2, 6))}))
        elif name == "pivot_offset":
            eff.append(EffectSpec("pivot_offset", {"dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": float(
                rng.choice([-1, 1]) * rng.uniform(15, 40))}))
    return Case(kind, label, seed, eff, kw)


def _tracking_recording(geom: Geometry, case: Case):
    from hexview.diagnose.synth import smooth_moves
    from hexview.recording import Recording
    from hexview.sim import simulate_tracking

    rng = np.random.default_rng([case.seed, 7])
    t, poses = smooth_moves(rng, 3.0, 2000.0)
    res = simulate_tracking(geom, t, poses, case.effects, seed=case.seed, ext=False)
    cols = res.columns()
    for k in [c for c in cols if c.startswith("ext_")]:
        cols.pop(k)
    return Recording(metadata={k: str(v) for k, v in res.metadata.items()},
                     columns=list(cols), data=cols)


def _survey_recording(geom: Geometry, case: Case):
    from hexview.constraints import feasible
    from hexview.recording import Recording
    from hexview.sim import simulate_survey

    rng = np.random.default_rng([case.seed, 11])
    poses = rng.uniform(-1, 1, (60, 6)) * np.array([10, 10, 8, 3, 3, 3])
    poses = poses[feasible(geom, poses)][:40]
    payload = 0.0
    if case.sim_kw.get("two_payloads"):
        payload = np.where(np.arange(len(poses)) % 2 == 0, 0.0, 10.0)
    effects = []
    run_s = len(poses) * 4.0  # ≈ survey duration (move + 0.5 s dwell per pose)
    for e in case.effects:
        if e.name == "thermal_drift":  # tau given as a fraction of the run
            effects.append(EffectSpec("thermal_drift", {
                "strain": e.params["strain"], "tau_s": e.params["tau_frac"] * run_s}))
        else:
            effects.append(e)
    case.effects = effects
    res = simulate_survey(geom, poses, effects, seed=case.seed, payload_kg=payload)
    case.sim_kw["t_end"] = float(res.t[-1])
    cols = res.columns()
    meta = {k: str(v) for k, v in res.metadata.items()}
    return Recording(metadata=meta, columns=list(cols), data=cols)


def _tilted(geom: Geometry, tilt_deg: float) -> Geometry:
    """Independent implementation of DESIGN.md's tilted mount axes (base joints only: the
    tilt adds no platform-side constraint, DESIGN.md §4 clarification)."""
    axes = []
    for b, p in zip(geom.base_joints, geom.platform_joints, strict=True):
        leg = np.array([0.0, 0.0, geom.home_z]) + p - b
        h = leg[:2] / np.hypot(*leg[:2])
        t = np.radians(tilt_deg)
        axes.append([np.sin(t) * h[0], np.sin(t) * h[1], np.cos(t)])
    return geom.replace(base_axes=np.array(axes), platform_inclination=False)


def _limits_recording(geom: Geometry, case: Case):
    from hexview.kinematics import leg_lengths
    from hexview.limits import axis_limits
    from hexview.recording import Recording

    real = geom
    for e in case.effects:
        if e.name == "joint_mount_tilt":
            real = _tilted(real, e.params["tilt_deg"])
        elif e.name == "pivot_offset":
            d = np.array([e.params["dx_mm"], e.params["dy_mm"], e.params["dz_mm"]])
            real = real.replace(platform_joints=real.platform_joints - d,
                                base_joints=real.base_joints - [d[0], d[1], 0.0],
                                home_z=real.home_z + d[2])
            assert np.allclose(leg_lengths(real, np.zeros(6)), leg_lengths(geom, np.zeros(6)))
    rng = np.random.default_rng([case.seed, 13])
    lim = axis_limits(real)
    axis, direc, val = [], [], []
    for a, al in lim.items():
        s = 0.05
        for _ in range(2):
            for d, v in (("+", al.max), ("-", al.min)):
                axis += [a]
                direc += [d]
                val.append(v + rng.normal(0, s))
    data = {"axis": np.array(axis, object), "direction": np.array(direc, object),
            "limit": np.array(val)}
    return Recording(metadata={"kind": "limits", "stroke": str(geom.stroke)},
                     columns=list(data), data=data)


def _param_error(case: Case, d) -> dict[str, float]:
    out = {}
    for e in case.effects:
        got = next((f for f in d.effects if f.name == e.name), None)
        if got is None:
            continue
        if e.name == "joint_position":
            keys = list(e.params)
            tv = np.array([e.params[k] for k in keys])
            gv = np.array([got.params.get(k, 0.0) for k in keys])
            out[e.name] = float(np.linalg.norm(gv - tv) / np.linalg.norm(tv))
        elif e.name == "pivot_offset":
            out[e.name] = abs(got.params["dz_mm"] - e.params["dz_mm"]) / abs(e.params["dz_mm"])
        elif e.name == "thermal_drift":
            # the identifiable combination: the growth reached at the end of the run
            t_end = case.sim_kw.get("t_end", 1.0)
            true = e.params["strain"] * (1 - np.exp(-t_end / e.params["tau_s"]))
            out[e.name] = abs(got.extra.get("strain_at_end", np.nan) - true) / abs(true)
        else:
            errs = [abs(got.params.get(k, 0.0) - v) / abs(v)
                    for k, v in e.params.items() if v != 0 and k != "tau_s"
                    or (k == "tau_s" and e.name == "servo_lag")]
            if e.name == "resonance":  # the gain is an extension; score the DESIGN keys
                errs = [abs(got.params[k] - e.params[k]) / abs(e.params[k])
                        for k in ("frequency_hz", "damping_ratio")]
            out[e.name] = float(max(errs)) if errs else 0.0
    return out


def _tied(e: EffectSpec, d) -> dict | None:
    """The fitted parameters of ``e`` when the diagnosis lists it as indistinguishable."""
    for f in d.effects:
        for alt in f.extra.get("indistinguishable_from", []):
            if alt["effects"] == [e.name]:
                return alt["params"][e.name]
    return None


def _right_place(e: EffectSpec, d) -> bool:
    got = [f for f in d.effects if f.name == e.name]
    if not got:
        return False
    f = got[0]
    if e.name in ("backlash", "leg_offset", "leg_scale"):
        return set(e.legs) <= set(f.legs)
    if e.name == "joint_position":
        joints = {k.split("_")[0] for k in e.params}
        return joints <= set(f.joints)
    return True


def run_case(geom: Geometry, case: Case, keep: bool = False) -> Outcome:
    """Simulate the case, diagnose it blind and score it."""
    import time

    from hexview.diagnose.core import diagnose

    t0 = time.perf_counter()
    rec = {"tracking": _tracking_recording, "survey": _survey_recording,
           "limits": _limits_recording}[case.kind](geom, case)
    d = diagnose(rec, geom)
    found = [f.name for f in d.effects]
    injected = [e.name for e in case.effects]
    detected = bool(injected) and all(_right_place(e, d) for e in case.effects)
    ambiguous = False
    if detected and case.kind == "limits" and any(
            not f.extra.get("identifiable", True) for f in d.effects):
        ambiguous = True  # named, but the data only bound its parameter (reported so)
    if not detected and case.kind == "limits" and len(case.effects) == 1:
        params = _tied(case.effects[0], d)
        if params is not None:  # named, but declared indistinguishable from the selected one
            from hexview.diagnose.result import Finding

            ambiguous = detected = True
            d.effects.append(Finding(case.effects[0].name, params))
    fa = (not injected and bool(found))
    hb, ha = d.fit.get("heldout_rms_before"), d.fit.get("heldout_rms_after")
    gain = float(hb / ha) if hb and ha else float("nan")
    # an ambiguous case has no well-defined parameter (the data bound it only): not scored
    perr = _param_error(case, d) if detected and not ambiguous else {}
    if ambiguous:
        d.effects.pop()
    return Outcome(case, found, detected, fa, perr, gain, time.perf_counter() - t0,
                   d if keep else None, ambiguous)


def summarise(outcomes: list[Outcome]) -> dict:
    """Detection rate, false-alarm rate, confusion and parameter errors per (kind, label)."""
    table: dict[str, dict] = {}
    for o in outcomes:
        key = f"{o.case.kind}:{o.case.label}"
        row = table.setdefault(key, {"n": 0, "detected": 0, "false_alarms": 0, "found": {},
                                     "ambiguous": 0, "param_errors": [], "heldout_gain": []})
        row["n"] += 1
        row["ambiguous"] += int(o.ambiguous)
        row["detected"] += int(o.detected)
        row["false_alarms"] += int(o.false_alarm)
        for f in o.found:
            row["found"][f] = row["found"].get(f, 0) + 1
        if o.param_error:
            row["param_errors"].append(max(o.param_error.values()))
        row["heldout_gain"].append(o.heldout_gain)
    for row in table.values():
        pe = np.array(row.pop("param_errors")) if row["param_errors"] else np.zeros(0)
        row["param_within_25pct"] = int(np.sum(pe <= 0.25))
        row["median_param_error"] = float(np.median(pe)) if pe.size else None
        g = np.array(row.pop("heldout_gain"), float)
        row["median_heldout_gain"] = float(np.nanmedian(g)) if np.isfinite(g).any() else None
    return table
