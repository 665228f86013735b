"""manitrack: trajectory tracking for fully actuated mechanical systems.

Implements F. Bullo, "Trajectory tracking for fully actuated mechanical systems" (1996): tracking
laws built from an error function and a transport map (Theorem 4.1), on robot arms (R^n, with
Pinocchio dynamics and a MuJoCo plant), rigid-body attitude (SO(3)), pointing (S^2) and the
pose of a free rigid body (SE(3); its error functions and transports in manitrack.geometry.se3).

The public surface is the names below, each imported from its module on first use (PEP 562:
``import manitrack`` loads numpy only); everything else is reachable through its module.
"""

import importlib

from manitrack import _omp  # noqa: F401 - first: OpenMP's wait policy, before pinocchio loads
from manitrack.simulate import Realism, simulate  # at once: "simulate" also names a module

__version__ = "0.2.0"

#: each public name's module, imported when the name is first used
_WHERE = {
    # the paper's ingredients (Sections 3, 5, 6, 7)
    "manitrack.geometry.base": ("ConfigurationSpace", "ErrorFunction", "TransportMap"),
    "manitrack.geometry.euclidean": ("JointSpace", "JointSpaceError", "IdentityTransport"),
    "manitrack.geometry.so3": ("SO3", "TraceError", "ScaledAngleError", "TauL", "TauR"),
    "manitrack.geometry.s2": ("S2", "HalfSquaredDistance", "SphereTransport"),
    "manitrack.geometry.se3": ("SE3",),
    # arms: models, plants, laws, references, runner, metrics
    "manitrack.model": ("RobotModel", "load_robot"),
    "manitrack.plants.mujoco_plant": ("MujocoPlant",),
    "manitrack.plants.pinocchio_plant": ("PinocchioPlant",),
    "manitrack.controllers.gains": ("Gains", "natural_frequency_gains",
                                    "check_discrete_stability"),
    "manitrack.controllers.joint": ("AugmentedPD", "ComputedTorque", "PDGravity"),
    "manitrack.controllers.adaptive": ("AdaptivePD", "AugmentedPID"),
    "manitrack.controllers": ("make_controller",),
    "manitrack.trajectories": ("make_reference", "check_limits"),
    "manitrack.rollout": ("Rollout",),
    "manitrack.metrics": ("compute_metrics",),
    # end-effector tasks: pose paths turned into joints by IK, and the task-space law
    "manitrack.trajectories.ee": ("EETrajectory", "make_ee_reference"),
    "manitrack.controllers.task_space": ("TaskSpacePD",),
    "manitrack.cases.arm": ("Experiment", "run_experiment"),
    # SO(3) attitude (Section 6) and S^2 pointing (Section 7)
    "manitrack.controllers.attitude": ("AttitudeController",),
    "manitrack.trajectories.attitude": ("AttitudeReference", "attitude_reference"),
    "manitrack.plants.rigid_body": ("NumpyRigidBody", "MujocoRigidBody"),
    "manitrack.controllers.pointing": ("PointingController", "lemma2_condition"),
    "manitrack.trajectories.sphere": ("SphereReference", "sphere_reference"),
    "manitrack.plants.sphere": ("NumpySphere", "MujocoSphere"),
    # SE(3) pose of a free rigid body
    "manitrack.controllers.pose": ("PoseController",),
    "manitrack.trajectories.pose": ("PoseReference", "pose_reference"),
    "manitrack.plants.free_body": ("NumpyFreeBody", "MujocoFreeBody", "spatial_inertia"),
    # errors
    "manitrack.errors": ("ManitrackError", "DivergenceError"),
}
_MODULE = {name: module for module, names in _WHERE.items() for name in names}
__all__ = [*_MODULE, "Realism", "simulate", "__version__"]


def __getattr__(name: str):
    """A public name from its module, or a subpackage (``manitrack.geometry``), imported now."""
    if name in _MODULE:
        value = globals()[name] = getattr(importlib.import_module(_MODULE[name]), name)
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f"manitrack.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"manitrack.{name}":
                raise
    raise AttributeError(f"module 'manitrack' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
