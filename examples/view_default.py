"""Open the hexview viewer on the bundled default geometry and jog it from Python.

Run:  .venv/bin/python examples/view_default.py     (then open the printed URL)

The same as ``hexview view``, plus a scripted move: the platform circles in x/y while you
watch; sliders, readouts and the workspace cloud follow. Ctrl-C to stop.
"""

from __future__ import annotations

import math
import time

from hexview.geometry import build_classic_6_6, default_geometry_path, load_geometry
from hexview.viewer import run_viewer


def main() -> None:
    path = default_geometry_path()
    geom = load_geometry(path) if path.exists() else build_classic_6_6(107, 150, 10, 30, 270, 25)
    app = run_viewer(geom, host="127.0.0.1", port=8080, block=False)
    try:
        t0 = time.monotonic()
        while True:
            t = time.monotonic() - t0
            # 20 mm circle at 0.2 Hz with a gentle rz wobble (which also refreshes the cloud)
            app.set_pose([20 * math.cos(0.4 * math.pi * t), 20 * math.sin(0.4 * math.pi * t),
                          0.0, 0.0, 0.0, 3.0 * math.sin(0.2 * math.pi * t)])
            time.sleep(1 / 30)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


if __name__ == "__main__":
    main()
