"""Design a hexapod from the classic 6-6 parameters and compare it with the bundled one.

Run:  .venv/bin/python examples/design_compare.py

Fits the classic layout to the bundled geometry, widens the base by 10 mm, and prints both
side by side (limits, volume, worst condition number) and how much of the workspace only one
of them reaches. Then saves the new geometry with a comment saying how it was made. The same
table comes from ``hexview compare A.toml B.toml``; the viewer's Design panel does this live.
"""

from __future__ import annotations

from pathlib import Path

from hexview.compare import compare, table_rows
from hexview.design import design_toml, geometry_from_params, params_from_geometry
from hexview.geometry import default_geometry


def main() -> None:
    a = default_geometry()
    fit = params_from_geometry(a)
    print(f"nearest classic fit of {a.name}: residual RMS {fit.rms_mm:.4f} mm\n"
          f"  {fit.params.call_text()}")
    params = fit.params.replace(base_radius=fit.params.base_radius + 10.0)
    b = geometry_from_params(params, name="wider_base")
    sa, sb, diff = compare(a, b)
    print(f"\n{'':24s} {'A':>10s} {'B':>10s} {'B - A':>10s}")
    for q, va, vb, d in table_rows(sa, sb):
        print(f"{q:24s} {va:>10s} {vb:>10s} {d:>10s}")
    print(f"\nA only {diff.a_only_mm3 / 1e3:.1f} cm³, B only {diff.b_only_mm3 / 1e3:.1f} cm³, "
          f"both {diff.both_mm3 / 1e3:.1f} cm³")
    out = Path("hexview_out/wider_base.toml")
    out.parent.mkdir(exist_ok=True)
    out.write_text(design_toml(b, f"examples/design_compare.py: {params.call_text()}"))
    print(f"saved {out}")


if __name__ == "__main__":
    main()
