"""Exports of workspace point clouds (PLY with colours, CSV, NPZ) and meshes (GLB, STL, PLY).

Coordinates are written as given (mm; workspace clouds are pose translations relative to home).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["colors_from_values", "export_cloud", "export_mesh"]

CLOUD_SUFFIXES = (".ply", ".csv", ".npz")
MESH_SUFFIXES = (".glb", ".stl", ".ply")


def colors_from_values(values: np.ndarray, cmap: str = "viridis",
                       vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """Map scalars to RGBA colours, ``(N, 4)`` uint8; NaN becomes mid grey.

    The range defaults to the finite min/max of ``values``.
    """
    import matplotlib

    vals = np.asarray(values, dtype=float).reshape(-1)
    finite = np.isfinite(vals)
    lo = float(vals[finite].min()) if vmin is None and finite.any() else (vmin or 0.0)
    hi = float(vals[finite].max()) if vmax is None and finite.any() else (vmax or 1.0)
    scaled = (vals - lo) / (hi - lo) if hi > lo else np.zeros_like(vals)
    rgba = matplotlib.colormaps[cmap](np.clip(np.nan_to_num(scaled), 0.0, 1.0))
    out = np.round(rgba * 255).astype(np.uint8)
    out[~finite] = (128, 128, 128, 255)
    return out


def export_cloud(path: str | Path, points: np.ndarray, values: np.ndarray | None = None,
                 colors: np.ndarray | None = None) -> Path:
    """Write a point cloud; the format follows the suffix.

    ``.ply``: binary PLY, vertex properties x, y, z (float32), red, green, blue, alpha (uint8;
    from ``colors``, else from ``values`` through :func:`colors_from_values`) and ``value``
    (float32) when values are given. ``.csv``: header ``x,y,z[,value][,r,g,b,a]``.
    ``.npz``: arrays ``points`` and, when given, ``values`` and ``colors``.
    """
    path = Path(path)
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    vals = None if values is None else np.asarray(values, dtype=float).reshape(-1)
    if vals is not None and len(vals) != len(pts):
        raise ValueError(f"{path}: {len(vals)} values for {len(pts)} points")
    if colors is None and vals is not None:
        colors = colors_from_values(vals)
    cols = None if colors is None else _rgba(colors, len(pts), path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        _write_ply(path, pts, vals, cols)
    elif suffix == ".csv":
        _write_csv(path, pts, vals, cols)
    elif suffix == ".npz":
        arrays = {"points": pts}
        if vals is not None:
            arrays["values"] = vals
        if cols is not None:
            arrays["colors"] = cols
        np.savez_compressed(path, **arrays)
    else:
        raise ValueError(f"{path}: unknown point-cloud format {suffix!r}; use one of "
                         + ", ".join(CLOUD_SUFFIXES))
    return path


def export_mesh(path: str | Path, mesh) -> Path:
    """Write a trimesh mesh as GLB, STL or PLY (by suffix)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"{path}: unknown mesh format {suffix!r}; use one of "
                         + ", ".join(MESH_SUFFIXES))
    mesh.export(path, file_type=suffix[1:])
    return path


def _rgba(colors: np.ndarray, n: int, path: Path) -> np.ndarray:
    c = np.asarray(colors)
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
        raise ValueError(f"{path}: colors must be (N, 3) or (N, 4) for N = {n}, got {c.shape}")
    if c.dtype.kind == "f":
        c = np.round(np.clip(c, 0, 1) * 255)
    c = c.astype(np.uint8)
    if c.shape[1] == 3:
        c = np.c_[c, np.full(n, 255, np.uint8)]
    return c


def _write_ply(path, pts, vals, cols) -> None:
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cols is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
    if vals is not None:
        fields += [("value", "<f4")]
    rec = np.empty(len(pts), dtype=fields)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if cols is not None:
        for k, name in enumerate(("red", "green", "blue", "alpha")):
            rec[name] = cols[:, k]
    if vals is not None:
        rec["value"] = vals
    kind = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment hexview workspace, mm",
              f"element vertex {len(pts)}"]
    header += [f"property {kind[t]} {name}" for name, t in fields]
    header.append("end_header")
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(rec.tobytes())


def _write_csv(path, pts, vals, cols) -> None:
    cols_out = [pts]
    names = ["x", "y", "z"]
    fmt = ["%.6f"] * 3
    if vals is not None:
        cols_out.append(vals[:, None])
        names.append("value")
        fmt.append("%.6g")
    if cols is not None:
        cols_out.append(cols.astype(float))
        names += ["r", "g", "b", "a"]
        fmt += ["%d"] * 4
    np.savetxt(path, np.hstack(cols_out), delimiter=",", header=",".join(names), comments="",
               fmt=fmt)
