"""Exceptions raised by manitrack.

Every error raised on bad input is a :class:`ManitrackError` (a ``ValueError``), and its message
names the problem and how to fix it. Errors are raised before any simulation work starts.
"""

from __future__ import annotations

import math


class ManitrackError(ValueError):
    """Base class of every error manitrack raises on bad input."""


class UnknownRobotError(ManitrackError):
    """A robot name that is neither in the registry, nor an example-robot-data robot, nor a file."""


class URDFError(ManitrackError):
    """A URDF that is missing, unreadable, or unusable for dynamics (e.g. links without inertia)."""


class ConfigurationError(ManitrackError):
    """A configuration, velocity or torque of the wrong size, non-finite, or outside the limits."""


class GainError(ManitrackError):
    """Gains that are not finite, symmetric positive definite, or that make the loop unstable."""


class TrajectoryError(ManitrackError):
    """A reference trajectory that violates the robot's position, velocity or effort limits."""


class ResultsError(ManitrackError):
    """A missing, corrupt or inconsistent results file."""


class DivergenceError(RuntimeError):
    """A closed loop that diverged. The partial rollout is attached as ``rollout``."""

    def __init__(self, message: str, rollout=None):
        super().__init__(message)
        self.rollout = rollout


def positive(value, name: str, unit: str = "", hint: str = "", *,
             error: type[ManitrackError] = ManitrackError, must: str = "",
             zero: bool = False) -> float:
    """``value`` as a float if it is a finite number > 0 (>= 0 with ``zero``); else ``error``
    naming it, what it ``must`` be (default "> 0" or ">= 0"), its ``unit`` and the ``hint``."""
    unit = f" {unit}" if unit else ""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number{unit}, got {value!r}") from None
    if not (math.isfinite(x) and (x >= 0 if zero else x > 0)):
        raise error(f"{name} must be {must or ('>= 0' if zero else '> 0')}{unit}, got {x}{hint}")
    return x
