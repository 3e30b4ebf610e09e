"""Injection–recovery on the simulated controller (hexview.sim): concealed effects and nulls.

The hidden keys are drawn by hexview.diagnose.injection.draw_case under the conditions stated
in its module docstring (amplitudes about 1–4 σ of the noise per sample, one leg or one joint,
mixed pairs, ordinary motion). Thresholds were tuned on development seeds ≥ 1000 (see
benchmarks/bench_diagnose_sweep.py); these tests use seeds 0–2, never used for tuning.
The larger sweep is the benchmark.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("hexview.sim")

from hexview.diagnose.injection import CASES, Case, draw_case, run_case, summarise  # noqa: E402
from hexview.effects_file import EffectSpec  # noqa: E402
from hexview.geometry import default_geometry  # noqa: E402

SEEDS = (0, 1, 2)
#: the CI subset (the effects added later are covered in test_diagnose_channels.py, one seed
#: each; the full sweep over every case is benchmarks/bench_diagnose_sweep.py)
CI_CASES = {
    "tracking": ("null", "servo_lag", "backlash", "resonance", "backlash+servo_lag"),
    "survey": ("null", "leg_offset", "leg_scale", "joint_position", "compliance",
               "thermal_drift", "leg_offset+thermal_drift"),
    "limits": CASES["limits"],
}


@pytest.fixture(scope="module")
def geom():
    return default_geometry()


@pytest.fixture(scope="module")
def outcomes(geom):
    out = {}
    for kind, labels in CI_CASES.items():
        out[kind] = [run_case(geom, draw_case(kind, label, s)) for label in labels
                     for s in SEEDS]
    return out


@pytest.mark.parametrize("kind", list(CI_CASES))
def test_detection_and_parameters(outcomes, kind):
    eff = [o for o in outcomes[kind] if o.case.label != "null"]
    det = [o for o in eff if o.detected]
    rate = len(det) / len(eff)
    table = summarise(outcomes[kind])
    assert rate >= 0.9, table
    for label in CI_CASES[kind][1:]:
        rows = [o for o in eff if o.case.label == label]
        assert sum(o.detected for o in rows) >= len(rows) - 1, (label, table)
    errs = np.array([max(o.param_error.values()) for o in det if o.param_error])
    assert errs.size == len([o for o in det if not o.ambiguous])
    assert np.mean(errs <= 0.25) >= 0.9, (errs, table)


def test_false_alarms(outcomes):
    nulls = [o for k in outcomes for o in outcomes[k] if o.case.label == "null"]
    fa = sum(o.false_alarm for o in nulls) / len(nulls)
    assert fa <= 0.05, [(o.case.kind, o.case.seed, o.found) for o in nulls if o.false_alarm]
    # a null recording also says so in the mismatch block
    assert all(not o.found for o in nulls)


@pytest.mark.parametrize("kind,effect", [
    ("tracking", EffectSpec("backlash", {"L2": 5e-4})),
    ("survey", EffectSpec("leg_offset", {"L5": 2e-3})),
    ("limits", EffectSpec("pivot_offset", {"dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 30.0})),
])
def test_visible_effect_improves_heldout_fit_2x(geom, kind, effect):
    o = run_case(geom, Case(kind, effect.name, 5, [effect]), keep=True)
    assert o.detected, o.found
    assert o.heldout_gain >= 2.0, o.diagnosis.fit
