"""Reference trajectories: joint space (R^n) here; attitude and sphere references alongside."""

from manitrack.trajectories.factory import REFERENCE_KINDS, make_reference
from manitrack.trajectories.joint import (
    FourierSeries,
    JointReference,
    JointTrajectory,
    LimitEntry,
    LimitReport,
    Quintic,
    Sinusoid,
    WaypointSpline,
    angles_to_configurations,
    check_limits,
    limit_report,
)

__all__ = [
    "REFERENCE_KINDS",
    "FourierSeries",
    "JointReference",
    "JointTrajectory",
    "LimitEntry",
    "LimitReport",
    "Quintic",
    "Sinusoid",
    "WaypointSpline",
    "angles_to_configurations",
    "check_limits",
    "limit_report",
    "make_reference",
]
