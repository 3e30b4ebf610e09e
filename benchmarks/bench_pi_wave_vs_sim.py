"""The PI data-recorder recording (wave mode, loopback GCS mock) against a hexview simulated
recording of the same plan: both diagnosed with ``hexview.diagnose.diagnose()``.

Run:  python benchmarks/bench_pi_wave_vs_sim.py [--tau 0.002 0.0005]

The mock's servo lag is ``y += α (u − y)``, α = dt/(τ + dt) at its 1 ms servo cycle, with 20 nm
Gaussian noise on the recorded real positions; the simulator runs its nominal 2 kHz loop with
the ``servo_lag`` effect of the same τ.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from gcs_server import GCSMockServer  # noqa: E402

from hexview.controllers.pi import PIController  # noqa: E402
from hexview.diagnose import diagnose  # noqa: E402
from hexview.effects_file import EffectSpec  # noqa: E402
from hexview.geometry import build_classic_6_6  # noqa: E402
from hexview.sim import record_tracking  # noqa: E402
from hexview.trajectory import certify, plan  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tau", type=float, nargs="+", default=[2e-3, 5e-4])
    args = ap.parse_args()
    geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
    traj = plan([[0] * 6, [2.0, -1.0, 0.5, 0.3, -0.2, 0.5], [0] * 6])
    vt = certify(geom, traj)
    tmp = Path(tempfile.mkdtemp())
    for tau in args.tau:
        opts = {"servo_tau_s": tau, "noise_mm": 2e-5, "seed": 3}
        with GCSMockServer(velocity=50.0, beamline_options=opts) as srv:
            with PIController(geom, srv.host, srv.port, velocity=50.0, timeout=2.0) as ctl:
                ctl.stream_wave(vt, out=tmp / "mock.csv")
        record_tracking(tmp / "sim.csv", geom, traj.t, traj.poses,
                        [EffectSpec("servo_lag", {"tau_s": tau})], seed=1)
        for name, path in (("mock data recorder, 1 kHz", "mock.csv"),
                           ("hexview simulate, 2 kHz", "sim.csv")):
            t0 = time.monotonic()
            d = diagnose(tmp / path, geom).to_json()
            effects = [(e["name"], {k: round(v, 7) for k, v in e["params"].items()})
                       for e in d["effects"]]
            print(f"tau {tau * 1e3:g} ms, {name}: {effects}; rms "
                  f"{d['fit']['rms_before'] * 1e3:.3g} µm -> {d['fit']['rms_after'] * 1e3:.3g} µm "
                  f"({time.monotonic() - t0:.1f} s)")


if __name__ == "__main__":
    main()
