"""manitrack: trajectory tracking for fully actuated mechanical systems.

Implements F. Bullo, "Trajectory tracking for fully actuated mechanical systems" (1996): tracking
laws built from an error function and a transport map (Theorem 4.1), on robot arms (R^n, with
Pinocchio dynamics and a MuJoCo plant), rigid-body attitude (SO(3)), pointing (S^2) and the
pose of a free rigid body (SE(3); its error functions and transports in manitrack.geometry.se3).

The public surface is the names below; everything else is reachable through its module.
"""

from manitrack import _omp  # noqa: F401 - first: OpenMP's wait policy, before pinocchio loads
from manitrack.controllers.adaptive import AdaptivePD, AugmentedPID
from manitrack.controllers.attitude import AttitudeController
from manitrack.controllers.gains import Gains, check_discrete_stability, natural_frequency_gains
from manitrack.controllers.joint import AugmentedPD, ComputedTorque, PDGravity, make_controller
from manitrack.controllers.pointing import PointingController, lemma2_condition
from manitrack.controllers.pose import PoseController
from manitrack.controllers.task_space import TaskSpacePD
from manitrack.errors import DivergenceError, ManitrackError
from manitrack.experiment import Experiment, run_experiment
from manitrack.geometry.base import ConfigurationSpace, ErrorFunction, TransportMap
from manitrack.geometry.euclidean import IdentityTransport, JointSpace, JointSpaceError
from manitrack.geometry.s2 import S2, HalfSquaredDistance, SphereTransport
from manitrack.geometry.se3 import SE3
from manitrack.geometry.so3 import SO3, ScaledAngleError, TauL, TauR, TraceError
from manitrack.metrics import compute_metrics
from manitrack.model import RobotModel, load_robot
from manitrack.plants.free_body import MujocoFreeBody, NumpyFreeBody, spatial_inertia
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.plants.rigid_body import MujocoRigidBody, NumpyRigidBody
from manitrack.plants.sphere import MujocoSphere, NumpySphere
from manitrack.rollout import Rollout
from manitrack.simulate import Realism, simulate
from manitrack.trajectories.attitude import AttitudeReference, attitude_reference
from manitrack.trajectories.ee import EETrajectory, make_ee_reference
from manitrack.trajectories.joint import check_limits, make_reference
from manitrack.trajectories.pose import PoseReference, pose_reference
from manitrack.trajectories.sphere import SphereReference, sphere_reference

__version__ = "0.2.0"

__all__ = [
    # the paper's ingredients (Sections 3, 5, 6, 7)
    "ConfigurationSpace", "JointSpace", "SO3", "S2", "SE3",
    "ErrorFunction", "TransportMap", "JointSpaceError", "IdentityTransport",
    "TraceError", "ScaledAngleError", "TauL", "TauR", "HalfSquaredDistance", "SphereTransport",
    # arms: models, plants, laws, references, runner, metrics
    "RobotModel", "load_robot", "MujocoPlant", "PinocchioPlant",
    "Gains", "natural_frequency_gains", "check_discrete_stability",
    "AugmentedPD", "ComputedTorque", "PDGravity", "AdaptivePD", "AugmentedPID", "make_controller",
    "make_reference", "check_limits", "Realism", "simulate", "Rollout", "compute_metrics",
    # end-effector tasks: pose paths turned into joints by IK, and the task-space law
    "EETrajectory", "make_ee_reference", "TaskSpacePD",
    "Experiment", "run_experiment",
    # SO(3) attitude (Section 6) and S^2 pointing (Section 7)
    "AttitudeController", "AttitudeReference", "attitude_reference", "NumpyRigidBody",
    "MujocoRigidBody", "PointingController", "lemma2_condition", "SphereReference",
    "sphere_reference", "NumpySphere", "MujocoSphere",
    # SE(3) pose of a free rigid body
    "PoseController", "PoseReference", "pose_reference", "NumpyFreeBody", "MujocoFreeBody",
    "spatial_inertia",
    # errors
    "ManitrackError", "DivergenceError",
    "__version__",
]
