"""Workspace maps: volume at two orientations, a coloured cloud, a boundary mesh, exports.

Run:  python examples/workspace_export.py [OUTDIR]     (default OUTDIR: ./out)
"""

from __future__ import annotations

import sys
from pathlib import Path

import hexview as hv
from hexview import workspace as ws
from hexview.export import colors_from_values, export_cloud, export_mesh

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
out.mkdir(parents=True, exist_ok=True)
geom = hv.default_geometry()

for orientation in [(0.0, 0.0, 0.0), (3.0, -2.0, 15.0)]:
    m = ws.translational_workspace(geom, orientation=orientation, step=0.5)
    print(f"orientation {orientation}: volume {m.volume_mm3:,.0f} mm³ "
          f"(± {m.volume_error_mm3:,.0f}), x {m.extent['x'][0]:.2f}…{m.extent['x'][1]:.2f} mm, "
          f"{m.seconds * 1e3:.0f} ms")

cloud = ws.live_cloud(geom, orientation=(0, 0, 0), n_points=100_000, color_by="margin")
print(f"live cloud: {len(cloud.points)} points in {cloud.seconds * 1e3:.0f} ms")
ply = export_cloud(out / "workspace.ply", cloud.points, colors=colors_from_values(cloud.values))
mesh = ws.boundary_mesh(geom, step=1.0)
glb = export_mesh(out / "workspace_boundary.glb", mesh)
print(f"wrote {ply} and {glb} (mesh watertight: {mesh.is_watertight}, "
      f"volume {mesh.volume:,.0f} mm³)")

tilt = ws.max_tilt(geom, cloud.points[:5], rz=0.0)
print("max tilt in every direction at the first 5 cloud points (deg):", tilt.round(2))
