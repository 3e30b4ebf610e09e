"""hexview: kinematics, workspace, trajectories, controllers and diagnosis for 6-6 hexapods.

Units are mm and degrees throughout; a pose is ``(x, y, z, rx, ry, rz)`` with
R = Rz(rz)·Ry(ry)·Rx(rx) about the pivot (see ``docs/conventions.md``).
"""

from hexview.constraints import CONSTRAINTS, ConstraintReport, evaluate_constraints, feasible
from hexview.geometry import (
    Geometry,
    GeometryError,
    build_classic_6_6,
    default_geometry,
    load_geometry,
    save_geometry,
)
from hexview.kinematics import (
    FKResult,
    condition_number,
    forward_kinematics,
    jacobian,
    leg_lengths,
    leg_vectors,
)
from hexview.limits import AXES, PAPER_SETTINGS, AxisLimit, axis_limits

__version__ = "0.1.0"

__all__ = [
    "AXES",
    "CONSTRAINTS",
    "PAPER_SETTINGS",
    "AxisLimit",
    "ConstraintReport",
    "FKResult",
    "Geometry",
    "GeometryError",
    "axis_limits",
    "build_classic_6_6",
    "condition_number",
    "default_geometry",
    "evaluate_constraints",
    "feasible",
    "forward_kinematics",
    "jacobian",
    "leg_lengths",
    "leg_vectors",
    "load_geometry",
    "save_geometry",
]
