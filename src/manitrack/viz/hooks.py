"""The scene hook of each case: (run, sample index per frame, colour, dict shared by the runs
of a scene) -> :class:`RunView`, the parts and the points the view must hold (docs/replay.md).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from meshcat import geometry as g
from scipy.spatial import ConvexHull

from manitrack.geometry.se3 import pose
from manitrack.geometry.so3 import quat_to_matrix
from manitrack.viz import palette
from manitrack.viz.results import ReplayRun
from manitrack.viz.visual import along_y, robot_visual

GHOST_OPACITY = 0.3  # translucent enough to see the solid, coloured robot through it
#: the ghost's depth pushed back (three.js polygon offset): where it coincides with the robot,
#: the robot's surface wins the depth test instead of both flickering (z-fighting)
BEHIND = {"polygonOffset": True, "polygonOffsetFactor": 6.0, "polygonOffsetUnits": 8.0}
EE_MARKER_RADIUS = 0.018  # [m]
TARGET_FRAME_SIZE = 0.08  # [m] axes of the end-effector target frame


class Part(NamedTuple):
    """One object of a run: a stored geometry and material at a pose per frame, or still."""

    name: str  # node name within the run: letters, digits and '_'
    geometry: dict  # three.js geometry JSON (with its uuid)
    material: dict  # three.js material JSON (with its uuid)
    poses: np.ndarray  # (n_frames, 4, 4) in the run's frame [m], or (4, 4) if it does not move
    type: str = "Mesh"  # or "Line", "LineSegments"


class RunView(NamedTuple):
    """What one run shows."""

    parts: list[Part]
    points: np.ndarray  # (n, 3) [m] the view must hold, in the run's frame
    floor_z: float  # [m] height of the floor under the run
    notes: tuple[str, ...] = ()


def _phong(color: int, **kw) -> dict:
    return g.MeshPhongMaterial(color=color, **kw).lower(None)


def _glass(side: int = 2) -> dict:
    """The ghost's glass: an arm's shows its front faces only (side 0), a box both (side 2)."""
    return _phong(palette.GHOST, opacity=GHOST_OPACITY, transparent=True, depthWrite=False,
                  emissive=0x666666, side=side, **BEHIND)


def _line(name: str, points: np.ndarray, color: int) -> Part:
    """A still polyline through ``points`` (n, 3) [m]."""
    return Part(name, g.PointsGeometry(np.asarray(points, np.float32).T).lower(None),
                g.LineBasicMaterial(color=color).lower(None), np.eye(4), "Line")


def _triad(name: str, scale: float, poses: np.ndarray, color: int | None = None) -> Part:
    """meshcat's triad (x, y, z in red, green, blue), or all in ``color``."""
    tri = g.triad(scale)
    mat = tri.material if color is None else g.LineBasicMaterial(color=color, linewidth=2)
    return Part(name, tri.geometry.lower(None), mat.lower(None), poses, "LineSegments")


def _joint_poses(model: pin.Model, qs: np.ndarray) -> np.ndarray:
    """World poses of every joint, shape (n, njoints, 4, 4)."""
    data = model.createData()
    out = np.empty((len(qs), model.njoints, 4, 4))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        out[i] = [M.homogeneous for M in data.oMi]
    return out


def _outline(geometry: dict) -> np.ndarray:
    """Points (k, 3) [m] of a part, in its own frame, that hold its extent along any direction:
    a mesh's farthest vertex along each of 64 directions (its hull within ~4% of its radius);
    the corners of a primitive's box (viz/visual's kinds, centred; three.js cylinders along y)."""
    if geometry.get("type") == "BufferGeometry":
        raw = geometry["data"]["attributes"]["position"]["array"]
        v = np.frombuffer(getattr(raw, "data", raw), dtype="<f4").reshape(-1, 3).astype(float)
        return v[np.unique(np.argmax(_ball(1.0) @ v.T, axis=1))]
    r = max(geometry.get(k, 0.0) for k in ("radius", "radiusTop", "radiusBottom"))
    hi = 0.5 * np.array([geometry.get(k, 2 * r) for k in ("width", "height", "depth")])
    return np.array(list(itertools.product(*zip(-hi, hi, strict=True))), float)


def arm(run: ReplayRun, idx: np.ndarray, color: int, shared: dict) -> RunView:
    """The robot at q(t), its ghost at r(t), the end-effector paths (and target frame); the view
    holds every part's outline (:func:`_outline`) at up to 40 of the frames."""
    robot = run.robot
    key = (str(robot.urdf_path), tuple(sorted(robot.locked_joints.items())), robot.package_dirs)
    vis = shared.get(key) or shared.setdefault(key, robot_visual(robot))
    marker = shared.setdefault("marker", g.Sphere(EE_MARKER_RADIUS).lower(None))
    poses_q, poses_r = (_joint_poses(robot.pin_model, x[idx]) for x in (run.q, run.r))
    every = max(1, len(idx) // 40)  # the frames whose outlines the view holds
    parts, points = [], []
    for role, poses, mat in (("robot", poses_q, _phong(color, shininess=40)),
                             ("ghost", poses_r, _glass(side=0))):
        for part in vis.parts:
            world = poses[:, part.parent_joint] @ part.placement  # (n_frames, 4, 4)
            parts.append(Part(f"{role}_{part.name}", part.geometry, mat,
                              world if part.parent_joint else world[0]))  # the base is still
            uid = ("outline", part.geometry["uuid"])
            pts = shared[uid] if uid in shared else shared.setdefault(uid, _outline(part.geometry))
            w = world[::every]
            points.append((pts @ w[:, :3, :3].mT + w[:, None, :3, 3]).reshape(-1, 3))
    ee, ee_ref = run.ee_paths()
    for name, path, c in (("ee", ee, color), ("ee_ref", ee_ref, palette.REFERENCE)):
        parts.append(Part(name, marker, g.MeshBasicMaterial(color=c).lower(None),
                          pose(np.broadcast_to(np.eye(3), (len(idx), 3, 3)), path[idx])))
        parts.append(_line(f"{name}_path", path, c))
    arrays = run.rollout.arrays
    if "ee_quat_ref" in arrays and "ee_pos_ref" in arrays:  # an end-effector reference: its
        quat = np.asarray(arrays["ee_quat_ref"], float)[idx]  # target frame (qw, qx, qy, qz)
        parts.append(_triad("ee_target", TARGET_FRAME_SIZE, pose(
            quat_to_matrix(quat), np.asarray(arrays["ee_pos_ref"], float)[idx])))  # normalised
    points = np.concatenate([*points, poses_q[:, :, :3, 3].reshape(-1, 3), ee, ee_ref])
    # the framing's conditions are linear in a point: its convex hull's vertices decide them
    return RunView(parts, points[ConvexHull(points).vertices], 0.0,
                   (vis.note,) if vis.note else ())


def _ball(radius: float) -> np.ndarray:
    """64 points of a Fibonacci sphere [m]: what the view must hold of a body turning about
    the origin."""
    k = np.arange(64) + 0.5
    z = 1 - 2 * k / 64
    phi = np.pi * (1 + 5**0.5) * k
    rho = np.sqrt(1 - z**2)
    return radius * np.c_[rho * np.cos(phi), rho * np.sin(phi), z]


def attitude(run: ReplayRun, idx: np.ndarray, color: int, shared: dict) -> RunView:
    """The body (a box and its triad) at R(t), a grey triad (longer) at R_ref(t)."""
    q, r = pose(np.asarray(run.q)[idx]), pose(np.asarray(run.r)[idx])
    parts = [Part("body", g.Box([0.8, 0.5, 0.25]).lower(None),
                  _phong(color, opacity=0.75, transparent=True), q),
             _triad("body_frame", 0.9, q), _triad("reference_frame", 1.3, r, palette.REFERENCE)]
    return RunView(parts, _ball(1.3), -1.35)  # [m] the longest triad turns about the origin


def pointing(run: ReplayRun, idx: np.ndarray, color: int, shared: dict) -> RunView:
    """The unit sphere, and a rod with a ball at its tip to q(t) and (dark grey) to r(t)."""
    parts = [Part("sphere", g.Sphere(1.0).lower(None),
                  _phong(0xDDDDDD, opacity=0.25, transparent=True), np.eye(4))]
    for name, u, c, width in (("q", run.q, color, 0.015), ("r", run.r, palette.REFERENCE, 0.01)):
        u = np.asarray(u, float)[idx]
        mat = g.MeshLambertMaterial(color=c).lower(None)
        rods = np.array([along_y(x) for x in u])  # unit cylinders from the origin to u
        parts += [Part(f"{name}_rod", g.Cylinder(1.0, width).lower(None), mat, rods),
                  Part(f"{name}_tip", g.Sphere(3.3 * width).lower(None), mat,
                       pose(np.broadcast_to(np.eye(3), (len(u), 3, 3)), u))]
    return RunView(parts, _ball(1.05), -1.1)  # [m] the unit sphere and the tips


def pose_body(run: ReplayRun, idx: np.ndarray, color: int, shared: dict) -> RunView:
    """The body (a box and its triad) at g(t); a ghost of it, a grey triad and the path at g_ref."""
    q, r = np.asarray(run.q, float), np.asarray(run.r, float)
    box = g.Box([0.3, 0.2, 0.1]).lower(None)
    parts = [Part("body", box, _phong(color, opacity=0.8, transparent=True), q[idx]),
             _triad("body_frame", 0.3, q[idx]),
             Part("reference_ghost", box, _glass(), r[idx]),
             _triad("reference_frame", 0.45, r[idx], palette.REFERENCE),
             _line("reference_path", r[:, :3, 3], palette.REFERENCE)]
    p = np.concatenate([q[:, :3, 3], r[:, :3, 3]])
    points = np.concatenate([p - 0.45, p + 0.45])  # [m] the longest triad about each position
    return RunView(parts, points, float(points[:, 2].min()) - 0.05)


#: the scene hook of each case, by the rollout's ``meta["kind"]``, and what it shows (the legend)
HOOKS: dict[str, tuple[Callable[[ReplayRun, np.ndarray, int, dict], RunView], str]] = {
    "joint": (arm, "solid: the robot q(t); white glass ghost: the reference r(t); lines: "
              "end-effector paths (robot colour: actual, dark grey: reference)"),
    "attitude": (attitude, "box and RGB triad: the body R(t); dark grey triad: the reference "
                 "R_ref(t)"),
    "pointing": (pointing, "rod and ball: the pointing direction q(t); dark grey: the reference "
                 "r(t)"),
    "pose": (pose_body, "box and RGB triad: the body g(t); glass box, dark grey triad and path: "
             "the reference g_ref(t)")}
