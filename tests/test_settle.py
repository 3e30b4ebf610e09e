"""Move-and-settle analysis on synthetic recordings with known figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexview.recording import Recording
from hexview.settle import analyze_settle, detect_moves

RATE = 1000.0


def make_rec(cmd: np.ndarray, meas: np.ndarray, ext: np.ndarray | None = None) -> Recording:
    t = np.arange(len(cmd)) / RATE
    axes = ("x", "y", "z", "rx", "ry", "rz")
    data = {"t": t, **{f"cmd_{a}": np.zeros(len(t)) for a in axes}}
    data.update({f"cmd_L{i + 1}": cmd[:, i] for i in range(6)})
    data.update({f"meas_L{i + 1}": meas[:, i] for i in range(6)})
    if ext is not None:
        data.update({f"ext_{a}": ext[:, j] for j, a in enumerate(axes)})
    return Recording(metadata={"kind": "tracking"}, columns=list(data), data=data)


def ramp_case():
    """Leg 1 ramps +1 mm over 100 samples at k=100..200, then a decaying 3 µm overshoot."""
    n = 1000
    c = np.zeros(n)
    c[100:200] = np.linspace(0, 1, 101)[1:]
    c[200:] = 1.0
    cmd = 300 + np.tile(c[:, None], (1, 6))
    meas = cmd.copy()
    meas[100:200, 0] -= 0.002  # 2 µm following error during the move
    k = np.arange(n - 200)
    meas[200:, 0] += 0.003 * np.exp(-k / 50.0)  # 3 µm overshoot, tau 50 ms
    meas[900:, 0] += 0.0001  # 0.1 µm static error at the end
    return cmd, meas


def test_detect_moves() -> None:
    cmd, _ = ramp_case()
    t = np.arange(len(cmd)) / RATE
    assert detect_moves(t, cmd) == [(99, 199, 999)]  # end = first sample at the target
    two = cmd.copy()
    two[600:, :] += 0.5
    assert len(detect_moves(t, two)) == 2


def test_known_figures() -> None:
    cmd, meas = ramp_case()
    rep = analyze_settle(make_rec(cmd, meas), window_um=0.25)
    l1 = rep.legs[0]
    assert l1.peak_following_error == pytest.approx(2.0, abs=1e-6)
    assert l1.overshoot == pytest.approx(3.0, abs=1e-6)
    # 3 exp(-t/50ms) = 0.25 µm at 50 ln 12 = 124.2 ms after sample 200 = 1 ms after the end
    assert l1.settling_time_s == pytest.approx(0.001 + 0.050 * math.log(12), abs=1.5e-3)
    # last 20 % of the 801-sample dwell (samples 840..999): tail + 0.1 µm from sample 900
    k = np.arange(840, 1000)
    expect = (3 * np.exp(-(k - 200) / 50.0) + 0.1 * (k >= 900)).mean()
    assert l1.steady_state_error == pytest.approx(expect, rel=1e-6)
    l2 = rep.legs[1]
    assert l2.overshoot == 0 and l2.settling_time_s == 0 and l2.steady_state_error == 0
    s = rep.summary_legs
    assert s["overshoot"]["channel"] == "L1" and s["settling_time_s"]["move"] == 1
    js = rep.to_json()
    assert js["n_moves"] == 1 and js["window_um"] == 0.25


def test_not_settled_and_negative_direction() -> None:
    cmd, meas = ramp_case()
    cmd2, meas2 = 600 - cmd, 600 - meas  # mirrored: moving in, overshoot below the target
    meas2[:, 2] = cmd2[:, 2]
    meas2[950:, 2] += 0.001  # leg 3 leaves a 1 µm window near the end: not settled
    rep = analyze_settle(make_rec(cmd2, meas2), window_um=0.25)
    assert rep.legs[0].overshoot == pytest.approx(3.0, abs=1e-6)
    assert math.isnan(rep.legs[2].settling_time_s)
    assert rep.summary_legs["not_settled"] == 1


def test_axes_from_ext() -> None:
    cmd, meas = ramp_case()
    ext = np.zeros((len(cmd), 6))
    ext[:, 0] = meas[:, 0] - 300  # pretend x follows leg 1, but the cmd pose is 0: all "error"
    rec = make_rec(cmd, meas, ext)
    rec.data["cmd_x"] = cmd[:, 0] - 300
    rep = analyze_settle(rec, window_um=0.25)
    x = next(a for a in rep.axes if a.channel == "x")
    assert x.overshoot == pytest.approx(3.0, abs=1e-6)
    rx = next(a for a in rep.axes if a.channel == "rx")
    assert math.isnan(rx.overshoot) and rx.settling_time_s == 0
