"""Screenshots for reports: a 3D render with the colour legend pasted in (pure numpy + PIL)."""

from __future__ import annotations

import numpy as np

__all__ = ["RESOLUTIONS", "compose_report", "parse_resolution"]

#: Offered sizes, ``"W×H"`` (px).
RESOLUTIONS = ("1280×720", "1920×1080", "2560×1440", "3840×2160")


def parse_resolution(text: str) -> tuple[int, int]:
    """``"1920×1080"`` (or ``1920x1080``) → (1920, 1080)."""
    try:
        w, h = (int(v) for v in text.lower().replace("×", "x").split("x"))
    except ValueError:
        raise ValueError(f"resolution must look like 1920x1080, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ValueError(f"resolution {w}x{h} is outside 16..8192 px")
    return w, h


def compose_report(render: np.ndarray, legend: np.ndarray | None,
                   background: str = "white") -> np.ndarray:
    """The render with the legend in its lower-left corner.

    Parameters
    ----------
    render : (H, W, 4) uint8
        viser PNG render (transparent background).
    legend : (h, w, 3) uint8 or None
        The legend image (white background); scaled with the render width (1× at 1280 px).
    background : "white" or "transparent"
        White: an opaque (H, W, 3) image. Transparent: (H, W, 4), the scene's background
        stays transparent and the legend keeps its white box.
    """
    from PIL import Image

    if background not in ("white", "transparent"):
        raise ValueError(f"background must be 'white' or 'transparent', got {background!r}")
    img = np.asarray(render, dtype=np.uint8)
    if img.shape[2] == 3:
        img = np.concatenate([img, np.full(img.shape[:2] + (1,), 255, np.uint8)], axis=2)
    out = img.copy()
    if legend is not None:
        h, w = img.shape[:2]
        s = max(w / 1280.0, 0.5)
        leg = Image.fromarray(np.asarray(legend, np.uint8)).resize(
            (max(1, round(legend.shape[1] * s)), max(1, round(legend.shape[0] * s))),
            Image.LANCZOS)
        la = np.asarray(leg)
        m = round(12 * s)
        y0, x0 = max(h - la.shape[0] - m, 0), m
        y1, x1 = min(y0 + la.shape[0], h), min(x0 + la.shape[1], w)
        out[y0:y1, x0:x1, :3] = la[: y1 - y0, : x1 - x0]
        out[y0:y1, x0:x1, 3] = 255
    if background == "transparent":
        return out
    a = out[..., 3:4].astype(float) / 255.0
    return np.rint(out[..., :3] * a + 255.0 * (1.0 - a)).astype(np.uint8)
