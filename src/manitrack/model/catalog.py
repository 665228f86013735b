"""What example-robot-data holds, read from the library's URDFs (no Pinocchio model is built).

A robot is an **arm** when its moving joints, the gripper and finger joints set aside
(:func:`gripper_joints`), form one serial chain; an arm example-robot-data loads with a free flyer
(6 moving joints or more, one joint on the root link: so100, so101, Bravo 7) is **welded** to the
world. Any other robot with a free flyer is **floating-base**; every other one is **other**.
"""

from __future__ import annotations

import collections
import difflib
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

#: joint names that belong to an end effector (gripper, fingers, jaw), locked by default
GRIPPER_PATTERN = re.compile(r"finger|gripper|jaw|claw|thumb", re.IGNORECASE)


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str  # parent link
    child: str  # child link
    mimic: str | None  # the joint it mimics (URDF <mimic joint=...>), if any


def urdf_joints(root: ET.Element) -> list[UrdfJoint]:
    """Every ``<joint>`` of a parsed URDF, in file order."""
    def attr(j: ET.Element, tag: str, key: str, default: str | None = "") -> str | None:
        el = j.find(tag)  # the child element <tag key=...>
        return default if el is None else el.get(key, default)

    return [UrdfJoint(j.get("name", ""), j.get("type", "fixed"), attr(j, "parent", "link"),
                      attr(j, "child", "link"), attr(j, "mimic", "joint", None))
            for j in root.iter("joint")]


def moving_joints(root: ET.Element) -> list[UrdfJoint]:
    """The joints that move (every type but ``fixed``; ``floating``/``planar`` included)."""
    return [j for j in urdf_joints(root) if j.type != "fixed"]


def _ancestors(joints: list[UrdfJoint], j: UrdfJoint):
    """The joints above ``j`` (fixed ones too), nearest first."""
    parent_joint = {k.child: k for k in joints}  # link -> the joint that moves it
    link = j.parent
    while link in parent_joint:
        yield parent_joint[link]
        link = parent_joint[link].parent


def gripper_joints(root: ET.Element) -> list[str]:
    """Moving joints of the end effector, to lock by default: named like a gripper or finger
    (:data:`GRIPPER_PATTERN`) or mimicking another joint, with only such joints after them.

    None when that would lock every moving joint (a robot that *is* a finger, e.g. finger_edu).
    """
    joints, moving = urdf_joints(root), moving_joints(root)
    effector = {j.name for j in moving if GRIPPER_PATTERN.search(j.name) or j.mimic is not None}
    # a joint with a moving joint of the arm after it is not the effector's
    above_arm = {a.name for j in moving if j.name not in effector for a in _ancestors(joints, j)}
    grip = [j.name for j in moving if j.name in effector and j.name not in above_arm]
    return [] if len(grip) == len(moving) else grip


@dataclass(frozen=True)
class RobotKind:
    name: str
    kind: str  # "arm" | "floating-base" | "other"
    reason: str
    welded: bool = False  # an arm example-robot-data loads with a free flyer


def loader_urdf(loader) -> Path | None:
    """The URDF file of an example-robot-data loader (None for an SDF model)."""
    from example_robot_data.utils import getModelPath

    if not getattr(loader, "urdf_filename", ""):
        return None  # an SDF model
    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    try:
        return Path(getModelPath(rel)) / rel
    except OSError:  # pragma: no cover - a broken install
        return None


def _classify(name: str, loader) -> RobotKind:
    urdf = loader_urdf(loader)
    root = ET.parse(urdf).getroot() if urdf is not None and urdf.is_file() else None
    joints = urdf_joints(root) if root is not None else []
    # one serial chain: among the moving joints (grippers aside), each has at most one moving
    # joint after it, and only one has no moving joint before it
    grip = set(gripper_joints(root)) if joints else set()
    arm = [j for j in joints if j.type != "fixed" and j.name not in grip]
    names = {j.name for j in arm}
    counts = collections.Counter(  # each arm joint's nearest arm joint before it
        next((a.name for a in _ancestors(joints, j) if a.name in names), None) for j in arm)
    chain = bool(counts) and max(counts.values()) == 1
    if getattr(loader, "free_flyer", False):
        on_root = sum(j.parent not in {k.child for k in joints} for j in joints)
        if chain and on_root == 1 and len(moving_joints(root)) >= 6:
            return RobotKind(name, "arm", "one serial chain, given a free-flyer base by "
                             "example-robot-data: welded to the world", welded=True)
        return RobotKind(name, "floating-base",
                         "its example-robot-data loader gives it a free-flyer base")
    if root is None:
        return RobotKind(name, "other", "no URDF (an SDF model)")
    if chain:
        return RobotKind(name, "arm", "fixed base, one serial chain")
    return RobotKind(name, "other", "fixed base, branched (hands, two arms, head or wheels)")


def catalog() -> dict[str, RobotKind]:
    """Every example-robot-data robot, classified (see the module docstring): each call reads
    their URDFs once (nothing is cached)."""
    from example_robot_data.robots_loader import ROBOTS

    return {name: kind_of(name) for name in sorted(ROBOTS)}


def kind_of(name: str) -> RobotKind | None:
    """One example-robot-data robot as :func:`catalog` classifies it (None if unknown)."""
    from example_robot_data.robots_loader import ROBOTS

    return _classify(name, ROBOTS[name]) if name in ROBOTS else None


def arm_names() -> list[str]:
    """The fixed-base arms of example-robot-data."""
    return [n for n, k in catalog().items() if k.kind == "arm"]


def did_you_mean(name: str, candidates: list[str]) -> str:
    """``" Did you mean 'panda'?"`` for a close match (difflib), else ``""``."""
    close = difflib.get_close_matches(name, candidates, n=3, cutoff=0.6)
    return f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
