"""Diagnosis by channels, the honesty rule, the new named effects and the signature search.

Recordings come from hexview's simulator (the diagnosis never sees the injected key) with
seeds below 1000; the thresholds were tuned on seeds 1000–1999 (benchmarks/).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("hexview.sim")

from hexview.diagnose import diagnose  # noqa: E402
from hexview.diagnose.gram import FoldGram  # noqa: E402
from hexview.diagnose.honesty import explained_fraction, material  # noqa: E402
from hexview.diagnose.injection import draw_case, run_case  # noqa: E402
from hexview.effects_file import EffectSpec, save_effects  # noqa: E402
from hexview.geometry import default_geometry  # noqa: E402


@pytest.fixture(scope="module")
def geom():
    return default_geometry()


def test_fold_gram_equals_direct_least_squares_over_chunks():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3000, 7))
    b = a @ rng.normal(size=7) + rng.normal(size=3000)
    fold = np.repeat(np.arange(5), 600)
    g = FoldGram(7, 5)
    for s in range(0, 3000, 512):  # chunk boundaries that cut folds
        g.add(a[s:s + 512], b[s:s + 512], fold[s:s + 512])
    coef, rss, _ = g.fit([0, 2, 5])
    ref, *_ = np.linalg.lstsq(a[:, [0, 2, 5]], b, rcond=None)
    assert np.allclose(coef, ref, rtol=1e-12, atol=1e-12)
    assert rss == pytest.approx(float(np.sum((b - a[:, [0, 2, 5]] @ ref) ** 2)), rel=1e-10)
    held = g.heldout_rss([1, 3])
    for f in range(5):
        tr = fold != f
        c, *_ = np.linalg.lstsq(a[tr][:, [1, 3]], b[tr], rcond=None)
        assert held[f] == pytest.approx(float(np.sum((b[~tr] - a[~tr][:, [1, 3]] @ c) ** 2)),
                                        rel=1e-9)


def test_materiality_rule():
    # a gain that is significant but leaves most of a large excess is not material
    ok, share = material(gain_heldout=200.0, excess_left=20000.0, infl=1.0, margin=10.0)
    assert ok and share < 0.1
    ok, share = material(gain_heldout=5000.0, excess_left=100.0, infl=1.0, margin=10.0)
    assert ok and share > 0.9
    ok, _ = material(gain_heldout=40.0, excess_left=0.0, infl=5.0, margin=10.0)
    assert not ok  # 8 χ² units after the autocorrelation correction
    assert explained_fraction(1100.0, 1000.0, 1000.0) == pytest.approx(1.0)
    assert explained_fraction(900.0, 800.0, 1000.0) == 0.0  # no excess: nothing explained


def test_plan_simulate_diagnose_finds_both_static_effects_through_ext(tmp_path, geom):
    """The README pipeline: a tracking recording with ext on every sample shows a leg offset
    and thermal growth through the external channel, fitted ≥ 2× better on held-out data."""
    from hexview.cli import main

    wp = tmp_path / "wp.csv"
    wp.write_text("x,y,z,rx,ry,rz\n0,0,0,0,0,0\n8,0,3,0,0,0\n0,6,-3,1,0,2\n0,0,0,0,0,0\n")
    eff = tmp_path / "E.toml"
    save_effects([EffectSpec("leg_offset", {"L3": 0.012}),
                  EffectSpec("thermal_drift", {"strain": 3e-6, "tau_s": 5.0})], eff)
    assert main(["plan", str(wp), "--dwell", "1", "--out", str(tmp_path / "traj.csv")]) == 0
    assert main(["simulate", str(tmp_path / "traj.csv"), "--effects", str(eff), "--out",
                 str(tmp_path / "rec.csv")]) == 0
    d = diagnose(tmp_path / "rec.csv", geom)
    by = {f.name: f for f in d.effects}
    assert set(by) == {"leg_offset", "thermal_drift"}, d.mismatch["summary"]
    assert by["leg_offset"].legs == [3]
    assert by["leg_offset"].params["L3"] == pytest.approx(0.012, rel=0.05)
    assert by["thermal_drift"].extra["channel"] == "ext"
    assert d.fit["heldout_rms_before"] / d.fit["heldout_rms_after"] >= 2.0
    assert "explained by" in d.mismatch["summary"]


@pytest.mark.parametrize("label", ["coulomb_friction", "backlash"])
def test_friction_and_backlash_are_told_apart(geom, label):
    o = run_case(geom, draw_case("tracking", label, 3))
    other = {"coulomb_friction": "backlash", "backlash": "coulomb_friction"}[label]
    assert o.detected, o.found
    assert other not in o.found, o.found


@pytest.mark.parametrize("kind,label", [("tracking", "servo_loop"),
                                        ("survey", "approach_hysteresis"),
                                        ("survey", "cyclic_error"),
                                        ("survey", "compliance_com"),
                                        ("tracking_ext", "leg_offset+servo_lag")])
def test_new_effects_recovered(geom, kind, label):
    o = run_case(geom, draw_case(kind, label, 4))
    assert o.detected, o.found
    assert max(o.param_error.values()) <= 0.25, o.param_error


@pytest.mark.parametrize("label", ["tracking_student_t", "survey_drift", "survey_short"])
def test_noisy_nulls_stay_silent(geom, label):
    o = run_case(geom, draw_case("nulls", label, 5))
    assert o.found == [], o.found


def test_cross_coupling_is_reported_as_unmodelled_with_its_signature(geom):
    case = draw_case("unmodelled", "cross_coupling", 6)
    o = run_case(geom, case, keep=True)
    i, j, _ = case.sim_kw["coupling"]
    assert o.detected, [(f.name, f.legs, f.extra.get("covariate")) for f in o.diagnosis.effects]
    assert o.heldout_gain >= 2.0
    js = o.diagnosis.to_json()
    um = next(e for e in js["effects"] if e["name"] == "unmodelled")
    assert um["channel"] == "encoders" and um["legs"] == [i]
    assert um["covariate"] == f"other_leg:{j}:acceleration"
    assert "cross-coupling" in um["explanation"]


def test_explanation_that_explains_nothing_is_not_claimed(tmp_path, geom):
    """A large slow common-mode residual plus a tiny backlash: the summary must not say the
    backlash explains it; the slow drift is what is reported."""
    from hexview.diagnose.synth import smooth_moves
    from hexview.sim import simulate_tracking

    rng = np.random.default_rng(9)
    t, poses = smooth_moves(rng, 4.0, 2000.0)
    res = simulate_tracking(geom, t, poses, [EffectSpec("backlash", {"L2": 2e-5})], seed=9,
                            ext=False)
    cols = res.columns()
    drift = 4e-4 * np.sin(2 * np.pi * res.t / res.t[-1])  # 0.4 µm, common to every leg
    for i in range(1, 7):
        cols[f"meas_L{i}"] = np.round((cols[f"meas_L{i}"] + drift) / 5e-5) * 5e-5
    for k in [c for c in cols if c.startswith("ext_")]:
        cols.pop(k)
    from hexview.recording import Recording

    d = diagnose(Recording(metadata={k: str(v) for k, v in res.metadata.items()},
                           columns=list(cols), data=cols), geom)
    names = [f.name for f in d.effects]
    assert "backlash" not in names or "only" in d.mismatch["summary"], d.mismatch["summary"]
    um = [f for f in d.effects if f.name == "unmodelled"]
    assert um and um[0].extra["covariate"] == "time" and um[0].legs == [1, 2, 3, 4, 5, 6]


def test_mount_tilt_is_continuous_at_zero_and_fits(geom):
    from hexview.diagnose.effects import limits_geometry
    from hexview.diagnose.injection import _tilted
    from hexview.limits import axis_limits
    from hexview.recording import Recording

    nominal = axis_limits(geom)
    zero = axis_limits(limits_geometry(geom, "joint_mount_tilt", {"tilt_deg": 0.0}))
    for a in nominal:
        assert zero[a].min == pytest.approx(nominal[a].min, abs=1e-9)
        assert zero[a].max == pytest.approx(nominal[a].max, abs=1e-9)
    for tilt in (-1.56, 1.56):
        lim = axis_limits(_tilted(geom, tilt))
        rng = np.random.default_rng(2)
        axis, direc, val = [], [], []
        for a, al in lim.items():
            for dd, v in (("+", al.max), ("-", al.min)):
                axis.append(a)
                direc.append(dd)
                val.append(v + rng.normal(0, 0.05))
        data = {"axis": np.array(axis, object), "direction": np.array(direc, object),
                "limit": np.array(val)}
        d = diagnose(Recording(metadata={"kind": "limits", "stroke": str(geom.stroke)},
                               columns=list(data), data=data), geom)
        f = d.effects[0]
        if tilt < 0:
            assert f.name == "joint_mount_tilt"
            assert f.params["tilt_deg"] == pytest.approx(tilt, rel=0.25)
        else:  # toward the legs: bound-only, and a tie with the inclination limit is named
            names = {f.name} | {n for t in f.extra["indistinguishable_from"] for n in t["effects"]}
            assert "joint_mount_tilt" in names
            assert all("chi2" in t for t in f.extra["indistinguishable_from"])


def test_named_term_that_stood_in_for_a_coupling_is_dropped(geom):
    """A pure cross-coupling: a backlash chosen before the signature search only stood in for
    part of it, so once the coupling is found it is re-tested and dropped (tuning seed 1001:
    backlash + coupling + a compensating velocity-sign term before)."""
    o = run_case(geom, draw_case("unmodelled", "cross_coupling", 1001), keep=True)
    js = o.diagnosis.to_json()
    assert [(e["name"], e["covariate"]) for e in js["effects"]] == [
        ("unmodelled", "other_leg:5:acceleration")]
    why = {c["name"]: c.get("dropped", "") for c in js["candidates"]}
    assert why["backlash:L1"].startswith("not needed once the unmodelled term(s) are fitted")


def test_real_backlash_beside_a_coupling_keeps_its_name(geom):
    case = draw_case("unmodelled", "cross_coupling", 1001)
    i, _, _ = case.sim_kw["coupling"]
    case.effects = [EffectSpec("backlash", {f"L{i}": 8e-5})]
    o = run_case(geom, case, keep=True)
    names = [(f.name, f.legs) for f in o.diagnosis.effects]
    assert ("backlash", [i]) in names, names
    assert any(f.name == "unmodelled" and f.extra.get("covariate") == "other_leg:5:acceleration"
               for f in o.diagnosis.effects), names


def test_ext_ties_are_listed_and_the_simpler_offset_kept(geom):
    """Three effects with ext on every 10th sample (seed 5001): a shift of platform joint 3
    beat the leg-3 offset by ΔBIC 21 of 2.2e5, a tie; the one-parameter offset is kept and the
    joint shifts are listed as indistinguishable."""
    o = run_case(geom, draw_case("tracking_ext", "leg_offset+coulomb_friction+thermal_drift",
                                 5001), keep=True)
    assert o.detected, o.found
    lo = next(f for f in o.diagnosis.effects if f.name == "leg_offset")
    ties = lo.extra["indistinguishable_from"]
    assert {"joint_position"} <= {t["effects"][0] for t in ties}
    for t in ties:
        # either way: a tie may fit a little better, within the tolerance, and is not chosen
        assert abs(t["delta_bic_vs_selected"]) < max(6.0, 1e-3 * abs(lo.delta_bic))
