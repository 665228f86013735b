"""Tracking laws, and their registry: one explicit tuple (no registration by import)."""

from manitrack.controllers.adaptive import AdaptivePD, AugmentedPID
from manitrack.controllers.gains import Gains
from manitrack.controllers.joint import AugmentedPD, ComputedTorque, JointController, PDGravity
from manitrack.controllers.task_space import TaskSpacePD
from manitrack.errors import GainError

#: the arm laws, in the order the CLI lists them
LAWS: tuple[type[JointController], ...] = (
    AugmentedPD, ComputedTorque, PDGravity, AdaptivePD, AugmentedPID, TaskSpacePD)
#: every arm law by CLI name
CONTROLLERS: dict[str, type[JointController]] = {c.name: c for c in LAWS}


def make_controller(name: str, robot, gains: Gains, **options) -> JointController:
    """Build a controller by CLI name (see CONTROLLERS); ``options`` go to its constructor
    (compensate_damping, damping_step, compensate_friction, friction_velocity, ...; ``frame``,
    the end-effector frame, to a task-space law only: the joint-space laws have none)."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise GainError(
            f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}"
        ) from None
    if not getattr(cls, "takes_frame", False):
        options.pop("frame", None)
    return cls(robot, gains, **options)
