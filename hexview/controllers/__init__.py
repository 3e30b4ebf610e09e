"""Controller adapters: a common protocol with latched faults, an independent setpoint checker,
a simulated controller and a PI GCS (C-887 class) adapter, and the streaming loop.

The PI adapter is imported lazily (``hexview.controllers.pi``) because it needs PI's optional
``pipython`` package.
"""

from hexview.controllers.base import (
    ControllerAdapter,
    ControllerFault,
    ControllerState,
    Fault,
    FaultKind,
    Feedback,
)
from hexview.controllers.safety import SafetyLimits, SafetyViolation, SetpointChecker
from hexview.controllers.streaming import (
    Streamer,
    StreamHandle,
    StreamResult,
    Watchdog,
    approach,
    resample,
    stream_in_background,
    stream_trajectory,
)

__all__ = [
    "ControllerAdapter",
    "ControllerFault",
    "ControllerState",
    "Fault",
    "FaultKind",
    "Feedback",
    "SafetyLimits",
    "SafetyViolation",
    "SetpointChecker",
    "StreamHandle",
    "StreamResult",
    "Streamer",
    "Watchdog",
    "approach",
    "connect_url",
    "resample",
    "stream_in_background",
    "stream_trajectory",
]


def connect_url(url: str, geometry, **options):  # noqa: ANN001, ANN201 - thin factory
    """An adapter for ``sim://`` or ``pi://HOST[:PORT]`` (not yet connected).

    Parameters
    ----------
    url : str
    geometry : Geometry
    **options
        Passed to the adapter (``limits``, ``velocity`` …).

    Raises
    ------
    ValueError
        For an unknown scheme or a bad port.
    """
    if url.startswith("sim://") or url == "sim":
        from hexview.controllers.simulated import SimulatedController

        return SimulatedController(geometry, **options)
    if url.startswith("pi://"):
        rest = url[len("pi://"):].strip("/")
        host, _, port = rest.partition(":")
        if not host:
            raise ValueError(f"{url!r}: need pi://HOST[:PORT]")
        try:
            port_n = int(port) if port else 50000
        except ValueError:
            raise ValueError(f"{url!r}: port must be a number") from None
        from hexview.controllers.pi import PIController

        return PIController(geometry, host, port_n, **options)
    raise ValueError(f"unknown controller {url!r}: use sim:// or pi://HOST[:PORT]")
