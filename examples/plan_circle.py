"""Plan a circle fitted to the workspace, validate it at 2 kHz and write the recording CSV.

Run: .venv/bin/python examples/plan_circle.py [OUT.csv]
"""

from __future__ import annotations

import sys

from hexview import patterns
from hexview.geometry import build_classic_6_6, default_geometry
from hexview.trajectory import certify, plan, save_trajectory_csv


def main(out: str = "circle.traj.csv") -> int:
    try:
        geom = default_geometry()
    except Exception:  # the bundled geometry file is not there yet
        geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
    center = [0, 0, 2, 0, 0, 0]
    path = patterns.circle(1.0, n=121, plane="xy", center=center)
    # as large as the workspace allows with 30 % of the stroke / inclination kept in reserve
    path, scale = patterns.fit_to_workspace(geom, path, center=center, margin=0.3)
    traj = plan(path, pass_through=True)  # the paper's design profile, 2 kHz
    vt = certify(geom, traj)
    print(f"circle radius {scale:.2f} mm: {traj}")
    print(vt.report.summary())
    save_trajectory_csv(out, vt)
    print(f"wrote {out}")
    return 0 if vt.feasible else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
