"""A Bluesky scan of rx on the simulated hexapod, through hexview's ophyd device.

Run:  .venv/bin/python examples/bluesky_scan.py      (needs ``pip install 'hexview[bluesky]'``)

The same device drives a real machine by passing another adapter, e.g.
``connect_url("sym://192.168.0.20", geom)``. A scan that leaves the workspace is refused by
``check_value`` before anything moves; ``bluesky.simulators.check_limits`` finds it offline.
"""

from __future__ import annotations

from bluesky import RunEngine
from bluesky.plans import scan
from bluesky.simulators import check_limits
from ophyd.utils import LimitError

from hexview.controllers import connect_url
from hexview.geometry import default_geometry
from hexview.ophyd import Hexapod


def main() -> int:
    geom = default_geometry()
    hexapod = Hexapod(connect_url("sim://", geom), name="hexapod")
    RE = RunEngine({})
    RE.subscribe(lambda name, doc: print(
        f"{name:10s} rx = {doc['data']['hexapod_rx']:+.4f} deg" if name == "event" else name))
    RE(scan([hexapod], hexapod.rx, -2.0, 2.0, 5))
    too_far = scan([hexapod], hexapod.rx, 0.0, 15.0, 4)  # rx max is about 10.8 deg
    try:
        check_limits(too_far)
    except LimitError as exc:
        print(f"refused before running: {exc}")
    hexapod.adapter.disconnect()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
