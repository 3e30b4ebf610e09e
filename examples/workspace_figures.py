"""The viewer's report figures from a script: the XY/XZ/YZ projections (PNG + SVG) at a tilted
orientation with a planned path, then the viewer in its workspace view.

Run:  .venv/bin/python examples/workspace_figures.py [OUT_DIR]     (then open the printed URL)

The projections need no browser: they are written at once. The 3D report screenshot needs a
tab, so open the URL and press *Save screenshot (report)* in the View panel. Ctrl-C to stop.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from hexview.viewer import run_viewer


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "hexview_out")
    app = run_viewer(host="127.0.0.1", port=8080, block=False, out_dir=out,
                     initial_view="workspace")
    try:
        traj = app.panels["TrajectoryPanel"]
        traj.set_waypoints([[0, 0, 0, 2, 1, 0], [20, 15, 8, 2, 1, 0], [-20, 15, -8, 2, 1, 0]])
        traj.request_plan()
        app.set_pose([5, -3, 4, 2, 1, 0])
        app.wait_idle(60)
        for path in app.panels["ProjectionsPanel"].save(out):
            print("wrote", path)
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


if __name__ == "__main__":
    main()
