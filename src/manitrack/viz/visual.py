"""A robot's visual parts for replay as three.js geometry JSON: its URDF ``<visual>`` meshes as
Pinocchio loads them, or a sphere per joint and a cylinder per link when they cannot be found.
"""

from __future__ import annotations

import re
from typing import NamedTuple

import numpy as np
from meshcat.geometry import Box, Cylinder, Sphere, TriangularMeshGeometry, pack_numpy_array
from scipy.spatial.transform import Rotation

from manitrack.errors import ManitrackError
from manitrack.geometry.se3 import pose
from manitrack.model import RobotModel

FALLBACK_JOINT_RADIUS = 0.045  # [m] sphere drawn at each joint when meshes are missing
FALLBACK_LINK_RADIUS = 0.03  # [m] cylinder drawn along each link when meshes are missing


class VisualPart(NamedTuple):
    """One rigid visual element, attached to a joint of the robot's Pinocchio model."""

    name: str  # unique within the robot, letters, digits and '_' only
    parent_joint: int  # joint index in robot.pin_model (0 = the fixed base)
    placement: np.ndarray  # (4, 4) pose of the part in its parent joint frame [m]
    geometry: dict  # three.js geometry JSON (uuid included), shared by every instance


class RobotVisual(NamedTuple):
    """The visual parts of a robot and where they came from."""

    parts: tuple[VisualPart, ...]
    source: str  # "meshes" or "simple shapes"
    note: str | None = None  # why simple shapes were used, or which parts were skipped


def sanitize(name: str) -> str:
    """A node name three.js animation bindings accept: letters, digits and '_'."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name) or "part"


def mesh_geometry(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """three.js ``BufferGeometry`` JSON for a triangle mesh (vertices (n, 3) [m], faces (m, 3))
    with area-weighted unit vertex normals (zero for unused vertices): meshcat's viewer computes
    none for the parts of a group."""
    vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    corner_n = np.repeat(face_n, 3, axis=0)  # each face's to its 3 corners, summed per vertex
    normals = np.stack([np.bincount(faces.ravel(), w, len(vertices)) for w in corner_n.T], 1)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    geometry = TriangularMeshGeometry(vertices, faces).lower(None)
    geometry["data"]["attributes"]["normal"] = pack_numpy_array(normals.astype(np.float32).T)
    return geometry


#: rotation taking three.js' cylinder axis (meshcat's Cylinder: y) to the URDF / coal axis (z)
Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def mesh_visual(robot: RobotModel) -> RobotVisual:
    """The robot's URDF visual elements as Pinocchio loads them (triangle meshes, each file at one
    scale converted once; boxes, spheres, cylinders, capsules drawn as a cylinder spanning the
    caps); ManitrackError if they cannot be found or none is usable."""
    import coal

    parts: list[VisualPart] = []
    skipped: list[str] = []
    meshes: dict[tuple[str, tuple[float, ...]], dict] = {}  # one geometry per (file, scale)
    for obj in robot.load_geometry("visual").geometryObjects:
        geom, intrinsic = obj.geometry, np.eye(4)
        if isinstance(geom, coal.BVHModelBase) and geom.num_tris > 0:
            key = (obj.meshPath, tuple(np.asarray(obj.meshScale, float)))
            if key not in meshes:  # coal applied the URDF's mesh scale: the vertices are in metres
                faces = [(f[0], f[1], f[2]) for f in map(geom.tri_indices, range(geom.num_tris))]
                meshes[key] = mesh_geometry(np.asarray(geom.vertices(), float), np.array(faces))
            three = meshes[key]
        elif isinstance(geom, coal.Sphere):
            three = Sphere(geom.radius).lower(None)
        elif isinstance(geom, coal.Box):
            three = Box([float(2.0 * h) for h in geom.halfSide]).lower(None)
        elif isinstance(geom, (coal.Capsule, coal.Cylinder)):
            caps = geom.radius if isinstance(geom, coal.Capsule) else 0.0
            three = Cylinder(2 * (geom.halfLength + caps), geom.radius).lower(None)
            intrinsic = Y_TO_Z
        else:
            skipped.append(obj.name)
            continue
        name = sanitize(obj.name)
        name = f"{name}_{len(parts)}" if any(p.name == name for p in parts) else name
        parts.append(VisualPart(name, int(obj.parentJoint), obj.placement.homogeneous @ intrinsic,
                                three))
    if not parts:
        raise ManitrackError(f"{robot.urdf_path}: no usable visual geometry (skipped {skipped})")
    note = f"visual elements not drawn (unsupported geometry): {skipped}" if skipped else None
    return RobotVisual(tuple(parts), "meshes", note)


def along_y(b: np.ndarray) -> np.ndarray:
    """Pose (4, 4) of a meshcat cylinder (along its y axis, centred) of length |b| from the
    origin to b [m]: the least rotation taking y to b (by pi about some axis if b is along -y)."""
    return pose(Rotation.align_vectors(b, [0.0, 1.0, 0.0])[0].as_matrix(), 0.5 * np.asarray(b))


def shape_visual(robot: RobotModel) -> RobotVisual:
    """Simple shapes from the kinematic model: a sphere per joint, a cylinder per link (from its
    parent joint's origin to its joint's, and to the end effector; none of zero length)."""
    m = robot.pin_model
    sphere = Sphere(FALLBACK_JOINT_RADIUS).lower(None)
    ee = m.frames[m.getFrameId(robot.ee_frame)]
    links = [*((f"link_{sanitize(m.names[j])}", int(m.parents[j]), m.jointPlacements[j].translation)
               for j in range(1, m.njoints)),
             ("link_end_effector", int(ee.parentJoint), ee.placement.translation)]
    return RobotVisual((
        *(VisualPart(f"joint_{sanitize(m.names[j])}", j, np.eye(4), sphere)
          for j in range(1, m.njoints)),
        *(VisualPart(name, parent, along_y(b), Cylinder(float(np.linalg.norm(b)),
                                                        FALLBACK_LINK_RADIUS).lower(None))
          for name, parent, b in links if np.linalg.norm(b) >= 1e-6)), "simple shapes")


def robot_visual(robot: RobotModel) -> RobotVisual:
    """The robot's meshes, or simple shapes (with a note saying why) if they cannot be loaded."""
    try:
        return mesh_visual(robot)
    except ManitrackError as exc:
        return shape_visual(robot)._replace(note=(
            f"the visual meshes of {robot.name} cannot be loaded ({exc}); drawing simple shapes "
            "instead (spheres at the joints, cylinders along the links). Pass the folders that "
            "hold the meshes as package directories to see them."))
