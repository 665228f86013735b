r"""The replay scene as a list of meshcat commands, shared by the live viewer and the HTML file.

Layout (meshcat paths under ``/meshcat/manitrack``):

* ``robots``: one object holding, for every run k, the robot at q(t) (coloured per run) and a
  translucent ghost at the reference r(t), plus markers at the actual and reference end-effector
  positions. Every mesh is stored **once** in this object's ``geometries`` and referenced by
  uuid from each instance, so a comparison of three controllers carries one copy of the meshes.
* ``paths/run<k>/actual`` and ``paths/run<k>/reference``: the end-effector paths [m] as lines.
* ``labels/run<k>``: the run's label above its robot.
* for a run along an end-effector reference, a target frame (x, y, z axes in red, green, blue)
  moving along the target path, inside ``robots`` like the markers.
* one animation on ``robots`` whose tracks move the instances (position + quaternion per frame;
  the meshes are never re-sent).

Runs stand side by side across the view, ``spacing`` apart. The camera frames whatever is shown:
a 3/4 view (:func:`view_axes`) of everything moved so that its bounding box is centred where
the camera looks, at the distance where it fills 95% of the view (:func:`camera_position`).

Time. Animation frame k (of ``n_frames``, played at ``fps`` frames per second) shows the logged
sample nearest to simulated time ``t0 + k * speed / fps``: at ``speed = 1`` the replay runs in
real time and the meshcat time scrubber reads simulated seconds since ``t0``; at ``speed = 2``
it plays twice as fast. Runs that end early (diverged) hold their last finite pose.
"""

from __future__ import annotations

import itertools
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from meshcat.commands import SetObject, SetProperty, SetTransform
from meshcat.geometry import (
    Line,
    LineBasicMaterial,
    LineSegments,
    MeshBasicMaterial,
    MeshPhongMaterial,
    PointsGeometry,
    triad,
)
from meshcat.path import Path as MeshcatPath
from scipy.spatial.transform import Rotation

from manitrack.errors import ManitrackError
from manitrack.geometry.se3 import pose
from manitrack.geometry.so3 import quat_to_matrix
from manitrack.viz import palette
from manitrack.viz.results import ReplayRun
from manitrack.viz.visual import RobotVisual, robot_visual, sphere_geometry

ROOT = ("meshcat", "manitrack")
GHOST_COLOR = palette.GHOST  # near-white glass: no law is drawn in it
GHOST_OPACITY = 0.3  # translucent enough to see the solid, coloured robot through it
REFERENCE_PATH_COLOR = palette.REFERENCE  # reference end-effector path: dark grey
#: the replay camera: a 3/4 view from azimuth 35 deg (from +x towards +y), 20 deg above the
#: horizon, looking at the centre of everything shown; meshcat's vertical field of view
VIEW_AZIMUTH, VIEW_ELEVATION, VERTICAL_FOV = np.radians(35.0), np.radians(20.0), np.radians(75.0)
DESIGN_ASPECT = 4.0 / 3.0  # width / height the framing is computed for (wider windows: more room)
FILL = 0.95  # fraction of the view the content may fill
EE_MARKER_RADIUS = 0.018  # [m]
TARGET_FRAME_SIZE = 0.08  # [m] axes of the end-effector target frame (x red, y green, z blue)
MAX_FPS = 120.0  # [frames/s] above this the file grows with no visible gain


@dataclass(frozen=True)
class ReplayScene:
    """meshcat commands (lowered dicts, in order) and what they show."""

    commands: tuple[dict, ...]
    labels: tuple[str, ...]
    colors: tuple[int, ...]  # RGB per run
    notes: tuple[str, ...]  # e.g. "drawing simple shapes: meshes not found"
    fps: float  # [frames/s] of the animation
    speed: float  # simulated seconds per second of playback
    n_frames: int
    t0: float  # [s] simulated time of frame 0
    sim_duration: float  # [s] simulated time covered
    zoom: tuple[float, float] = (1.0, 0.75)  # (k_v, k_h) of :func:`zoom_limits`

    def animation_time(self, t_sim: float) -> float:
        """Playback time [s] at which simulated time ``t_sim`` [s] is shown."""
        return (t_sim - self.t0) / self.speed


def _path(*entries: str) -> MeshcatPath:
    return MeshcatPath(ROOT + entries)


def path_string(*entries: str) -> str:
    """The meshcat path of a scene element, e.g. ``path_string("robots")``."""
    return _path(*entries).lower()


def sample_indices(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the logged sample nearest to each requested time (clamped to the log)."""
    if len(t) == 1:
        return np.zeros(len(times), int)
    hi = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    lo = hi - 1
    return np.where(np.abs(times - t[lo]) <= np.abs(t[hi] - times), lo, hi)


def _joint_poses(model: pin.Model, qs: np.ndarray) -> np.ndarray:
    """World poses of every joint, shape (n, njoints, 4, 4)."""
    data = model.createData()
    out = np.empty((len(qs), model.njoints, 4, 4))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        out[i] = [M.homogeneous for M in data.oMi]
    return out


def _quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotations (n, 3, 3), sign-continuous along n: each is
    flipped as often as its predecessors turned by more than pi (a negative dot product)."""
    quats = Rotation.from_matrix(R).as_quat()
    turned = np.einsum("ni,ni->n", quats[1:], quats[:-1]) < 0
    return quats * np.cumprod(np.r_[1.0, np.where(turned, -1.0, 1.0)])[:, None]


def _f32(a: np.ndarray):
    from umsgpack import Ext

    return Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())  # meshcat's Float32Array


def _track(node: str, frames: np.ndarray, poses: np.ndarray) -> list[dict]:
    """Position and quaternion keyframe tracks of one node, as three.js animation JSON."""
    times = _f32(frames)
    return [{"name": f"{node}.position", "type": "vector3", "times": times,
             "values": _f32(poses[:, :3, 3].reshape(-1))},
            {"name": f"{node}.quaternion", "type": "quaternion", "times": times,
             "values": _f32(_quaternions_xyzw(poses[:, :3, :3]).reshape(-1))}]


def _matrix(T: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(T).T.reshape(-1)]  # three.js: column-major


def _instance(name: str, geometry: str, material: str, pose: np.ndarray, type: str = "Mesh",
              **extra) -> dict:
    """A three.js object of the replay group: a ``type`` instance of a stored geometry and
    material (by uuid) at ``pose`` (4, 4)."""
    return {"uuid": str(uuid.uuid4()), "type": type, "name": name, "geometry": geometry,
            "material": material, "matrix": _matrix(pose), **extra}


def _label_object(text: str, position: np.ndarray, width: float) -> dict:
    """A camera-facing text sprite (meshcat's ``_text`` canvas texture)."""
    tex = {"uuid": str(uuid.uuid4()), "type": "_text", "text": text, "font_size": 44,
           "font_face": "sans-serif"}
    mat = {"uuid": str(uuid.uuid4()), "type": "SpriteMaterial", "map": tex["uuid"],
           "transparent": True, "depthTest": False}
    T = np.diag([width, width, width, 1.0])
    T[:3, 3] = position
    sprite = {"uuid": str(uuid.uuid4()), "type": "Sprite", "name": "label",
              "material": mat["uuid"], "matrix": _matrix(T)}
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [], "materials": [mat],
            "textures": [tex], "object": sprite}


def _target_frames(run: ReplayRun, idx: np.ndarray) -> np.ndarray | None:
    """Poses (n, 4, 4) of the end-effector target at the frames, for a run along an
    end-effector reference (arrays ``ee_pos_ref``, ``ee_quat_ref`` (qw, qx, qy, qz)); else None."""
    arrays = run.rollout.arrays
    if "ee_quat_ref" not in arrays or "ee_pos_ref" not in arrays:
        return None
    quat = np.asarray(arrays["ee_quat_ref"], float)[idx]
    return pose(quat_to_matrix(quat), np.asarray(arrays["ee_pos_ref"], float)[idx])  # normalised


def view_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors of the replay view (world, z up): towards the camera, right and up."""
    az, el = VIEW_AZIMUTH, VIEW_ELEVATION
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(-d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return d, right, np.cross(right, -d)


def camera_position(points: np.ndarray, *, pad: float = 0.0, aspect: float = DESIGN_ASPECT,
                    fill: float = FILL) -> np.ndarray:
    r"""Camera position [m] (world, z up) that frames ``points`` (n, 3) about the origin.

    The camera looks at the origin from the unit direction d (:func:`view_axes`). A point p is
    at depth D - p.d from a camera at distance D, and at x = p.right, y = p.up across the
    view; it is inside the fraction ``fill`` of the view when (|y| + pad) <= fill tan(fov/2)
    (D - p.d), and likewise across with aspect tan(fov/2). The distance is the smallest D that
    keeps every point inside.
    """
    d, right, up = view_axes()
    tv = fill * np.tan(VERTICAL_FOV / 2)
    th = fill * aspect * np.tan(VERTICAL_FOV / 2)
    need = np.maximum((np.abs(points @ up) + pad) / tv, (np.abs(points @ right) + pad) / th)
    distance = float(np.max(points @ d + pad + need))
    return max(distance, 0.5) * d


def floor_grid(lo: np.ndarray, hi: np.ndarray, *, step: float | None = None,
               margin: float = 0.3) -> dict:
    """A square grid on the floor z = 0 [m] covering [lo, hi] (x, y) and ``margin`` of the
    extent beyond."""
    extent = float(np.max(hi - lo))
    step = step or (0.25 if extent < 4 else 0.5)  # [m]
    a = np.floor((lo - margin * extent - step) / step) * step
    b = np.ceil((hi + margin * extent + step) / step) * step
    segments = []
    for x in np.arange(a[0], b[0] + step / 2, step):
        segments += [[x, a[1], 0.0], [x, b[1], 0.0]]
    for y in np.arange(a[1], b[1] + step / 2, step):
        segments += [[a[0], y, 0.0], [b[0], y, 0.0]]
    lines = LineSegments(PointsGeometry(np.asarray(segments, np.float32).T),
                         LineBasicMaterial(color=0x8C8C8C))
    return SetObject(lines, path=_path("floor")).lower()


def zoom_limits(points: np.ndarray, camera: np.ndarray, *, pad: float = 0.0,
                fill: float = FILL) -> tuple[float, float]:
    r"""(k_v, k_h): the camera zoom keeps ``points`` inside ``fill`` of a view of aspect A
    (width / height) while zoom <= min(k_v, k_h A).

    Zoom k narrows the field of view: a point at depth D_p = |camera| - p.d, at (x, y) across
    the view, stays inside when k (|y| + pad) <= fill tan(fov/2) D_p and
    k (|x| + pad) <= fill A tan(fov/2) D_p. The HTML page sets
    ``camera.zoom = min(k_v, k_h A)`` for its window, so a wide window is filled as well as a
    4:3 one.
    """
    d, right, up = view_axes()
    depth = float(np.linalg.norm(camera)) - points @ d
    t = fill * np.tan(VERTICAL_FOV / 2) * depth
    return (float(np.min(t / (np.abs(points @ up) + pad))),
            float(np.min(t / (np.abs(points @ right) + pad))))


def frame_view(points: np.ndarray, centre: np.ndarray, *, pad: float = 0.0,
               floor_z: float = 0.0, margin: float = 0.3) -> tuple[list[dict], tuple]:
    """Commands that move everything under ``/meshcat/manitrack`` by -``centre`` [m] (meshcat's
    camera looks at the origin), replace meshcat's grid and axes by a floor grid at height
    ``floor_z`` [m] that moves along, and back the camera off until ``points`` (n, 3) fill the
    view (:func:`camera_position`); returns them with the :func:`zoom_limits`."""
    commands = [SetTransform(pose(np.eye(3), -centre), MeshcatPath(ROOT)).lower()]
    for node in ("Grid", "Axes"):
        commands.append(SetProperty("visible", False, MeshcatPath((node,))).lower())
    commands.append(floor_grid(points[:, :2].min(axis=0), points[:, :2].max(axis=0),
                               margin=margin))
    if floor_z:
        commands.append(SetTransform(pose(np.eye(3), [0.0, 0.0, floor_z]), _path("floor")).lower())
    camera = camera_position(points - centre, pad=pad)
    # the camera's position in three.js axes (y up): (x, z, -y) of meshcat's world (z up)
    commands.append(SetProperty("position", [float(camera[0]), float(camera[2]), float(-camera[1])],
                                MeshcatPath(("Cameras", "default", "rotated", "<object>"))).lower())
    return commands, zoom_limits(points - centre, camera, pad=pad)


def _local_corners(geometry: dict) -> np.ndarray:
    """The 8 corners (8, 3) [m] of a part's bounding box in its own frame."""
    kind = geometry.get("type")
    if kind == "BufferGeometry":
        raw = geometry["data"]["attributes"]["position"]["array"]
        v = np.frombuffer(getattr(raw, "data", raw), dtype="<f4").reshape(-1, 3)
        lo, hi = v.min(axis=0), v.max(axis=0)
    elif kind == "SphereGeometry":
        hi = np.full(3, geometry["radius"])
        lo = -hi
    elif kind == "CylinderGeometry":  # three.js: axis along y
        r = max(geometry["radiusTop"], geometry["radiusBottom"])
        hi = np.array([r, geometry["height"] / 2, r])
        lo = -hi
    else:  # BoxGeometry: the parts of viz/visual are of these four kinds
        hi = 0.5 * np.array([geometry["width"], geometry["height"], geometry["depth"]])
        lo = -hi
    return np.array(list(itertools.product(*zip(lo, hi, strict=True))), float)


def _mesh_points(visual: RobotVisual, poses: np.ndarray, max_frames: int = 40) -> np.ndarray:
    """World corners of every part's bounding box at up to ``max_frames`` of the poses."""
    frames = poses[:: max(1, len(poses) // max_frames)]
    out = []
    for part in visual.parts:
        c = np.c_[_local_corners(part.geometry), np.ones(8)]  # (8, 4)
        world = frames[:, part.parent_joint] @ part.placement  # (f, 4, 4)
        out.append(np.einsum("fij,kj->fki", world, c)[..., :3].reshape(-1, 3))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _robot_key(run: ReplayRun) -> tuple:
    robot = run.robot
    return (str(robot.urdf_path), tuple(sorted(robot.locked_joints.items())), robot.package_dirs)


def build_scene(
    runs: Sequence[ReplayRun],
    *,
    fps: float = 30.0,  # [frames/s]
    speed: float = 1.0,  # simulated seconds per second of playback
    play: bool = True,
    loop: bool = False,
) -> ReplayScene:
    """Build the meshcat commands that replay ``runs`` side by side on one timeline."""
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ManitrackError(f"fps must be in (0, {MAX_FPS:g}] [frames/s], got {fps}")
    if not (np.isfinite(speed) and speed > 0):
        raise ManitrackError(f"speed must be a positive factor (1 = real time), got {speed}")
    if not runs:
        raise ManitrackError("nothing to replay: no runs")
    t0 = min(float(run.t[0]) for run in runs)
    t_end = max(float(run.t[-1]) for run in runs)
    step = speed / fps  # [s] simulated time between frames
    n_frames = int(np.floor((t_end - t0) / step + 1e-9)) + 1
    frames = np.arange(n_frames, dtype=float)
    times = t0 + frames * step

    # one visual (so one copy of each mesh) per distinct robot, however many runs show it
    robots = {_robot_key(run): run.robot for run in runs}
    visuals = {key: robot_visual(robot) for key, robot in robots.items()}
    notes = [vis.note for vis in visuals.values() if vis.note]

    # forward kinematics of every run at the frame times, for the actual and reference motion
    per_run = []
    right = view_axes()[1]  # runs stand side by side across the view, all at one depth
    widths = []
    for run in runs:
        idx = sample_indices(run.t, times)
        poses_q = _joint_poses(run.robot.pin_model, run.q[idx])
        poses_r = _joint_poses(run.robot.pin_model, run.r[idx])
        ee, ee_ref = run.ee_paths()
        pts = np.concatenate([_mesh_points(visuals[_robot_key(run)], poses_q),
                              _mesh_points(visuals[_robot_key(run)], poses_r),
                              poses_q[:, :, :3, 3].reshape(-1, 3), ee, ee_ref])
        widths.append(float(np.ptp(pts @ right)))
        per_run.append((idx, poses_q, poses_r, ee, ee_ref, pts))
    # [m] between neighbouring bases: the widest run's extent across the view (every mesh's
    # bounding box at every shown pose), and 5 cm between neighbours
    spacing = max(*widths, 0.1) + 0.05
    offsets = [(k - (len(runs) - 1) / 2) * spacing * right for k in range(len(runs))]

    geometries: dict[str, dict] = {}
    materials: list[dict] = []
    children: list[dict] = []
    tracks: list[dict] = []
    marker = sphere_geometry(EE_MARKER_RADIUS)
    geometries[marker["uuid"]] = marker
    label_top = 0.0  # [m] height of the highest label
    commands: list[dict] = []
    run_colors = palette.colors_for([run.label for run in runs])
    for k, (run, color, (idx, poses_q, poses_r, ee, ee_ref, _)) in enumerate(
            zip(runs, run_colors, per_run, strict=True)):
        vis = visuals[_robot_key(run)]
        mat_robot = MeshPhongMaterial(color=color, shininess=40)
        mat_ghost = MeshPhongMaterial(color=GHOST_COLOR, opacity=GHOST_OPACITY, depthWrite=False,
                                      emissive=0x666666)
        mat_ee = MeshBasicMaterial(color=color)
        mat_ee_ref = MeshBasicMaterial(color=REFERENCE_PATH_COLOR)
        materials += [m.lower(None) for m in (mat_robot, mat_ghost, mat_ee, mat_ee_ref)]
        members = []
        for role, poses, mat in (("robot", poses_q, mat_robot), ("ghost", poses_r, mat_ghost)):
            for part in vis.parts:
                geometries.setdefault(part.geometry["uuid"], part.geometry)
                node = f"run{k}_{role}_{part.name}"
                world = poses[:, part.parent_joint] @ part.placement  # (n_frames, 4, 4)
                members.append(_instance(node, part.geometry["uuid"], mat.uuid, world[0],
                                         renderOrder=int(role == "ghost")))
                if part.parent_joint != 0:  # the base does not move: no track
                    tracks.extend(_track(node, frames, world))
        for name, path, mat in (("ee", ee, mat_ee), ("ee_ref", ee_ref, mat_ee_ref)):
            node = f"run{k}_{name}"
            pos = pose(np.broadcast_to(np.eye(3), (n_frames, 3, 3)), path[idx])
            members.append(_instance(node, marker["uuid"], mat.uuid, pos[0]))
            tracks.extend(_track(node, frames, pos))
        target = _target_frames(run, idx)
        if target is not None:  # an end-effector reference: its target frame, moving
            tri = triad(TARGET_FRAME_SIZE)
            geom, mat = tri.geometry.lower(None), tri.material.lower(None)
            geometries[geom["uuid"]] = geom
            materials.append(mat)
            node = f"run{k}_ee_target"
            members.append(_instance(node, geom["uuid"], mat["uuid"], target[0],
                                     type="LineSegments"))
            tracks.extend(_track(node, frames, target))
        group = pose(np.eye(3), offsets[k])
        children.append({"uuid": str(uuid.uuid4()), "type": "Group", "name": f"run{k}",
                         "matrix": _matrix(group), "children": members})

        # end-effector paths and label: light, separate objects (toggle them in the meshcat menu)
        for name, path, line_color in (("actual", ee, color),
                                       ("reference", ee_ref, REFERENCE_PATH_COLOR)):
            line = Line(PointsGeometry(np.asarray(path, np.float32).T),
                        LineBasicMaterial(color=line_color))
            commands.append(SetObject(line, path=_path("paths", f"run{k}", name)).lower())
        commands.append(SetTransform(group, _path("paths", f"run{k}")).lower())
        top = float(np.max(np.concatenate([poses_q[:, :, 2, 3].ravel(), ee[:, 2]])))
        label_top = max(label_top, top + 0.12)
        commands.append({"type": "set_object", "path": path_string("labels", f"run{k}"),
                         "object": _label_object(run.label, offsets[k] + [0.0, 0.0, top + 0.12],
                                                 min(0.6, 0.45 * spacing))})

    group = {"uuid": str(uuid.uuid4()), "type": "Group", "name": "replay",
             "matrix": _matrix(np.eye(4)), "children": children}
    commands.insert(0, {"type": "set_object", "path": path_string("robots"), "object": {
        "metadata": {"version": 4.5, "type": "Object"}, "geometries": list(geometries.values()),
        "materials": materials, "object": group}})

    # framing: everything shown (every robot and ghost at every frame, the paths, the labels)
    # is moved so that its bounding box is centred on the origin, where meshcat's camera looks,
    # the floor grid and axes with it (so the robots still stand on the floor); the camera then
    # backs off just enough for the box to fill FILL of the view.
    pts = np.concatenate([run_pts + offsets[k] for k, (*_, run_pts) in enumerate(per_run)])
    pts = np.vstack([pts, [[0.0, 0.0, label_top]]])  # + the labels
    view = np.stack(view_axes())  # rows: towards the camera, right, up
    proj = pts @ view.T
    centre = 0.5 * (proj.min(axis=0) + proj.max(axis=0)) @ view  # centred in the view
    size = float(np.max(proj.max(axis=0) - proj.min(axis=0)))
    # the points are the meshes' bounding-box corners: a 1% pad is for rounding only
    framing, zoom = frame_view(pts, centre, pad=0.01 * size)
    commands += framing
    options = {"play": bool(play), "repetitions": 1_000_000 if loop else 1}
    # the viewer ignores the command's path; the meshcat server stores the animation at this
    # node, so a browser that connects later receives it after the objects it animates
    commands.append({"type": "set_animation", "path": path_string("robots"), "options": options,
                     "animations": [{"path": path_string("robots"), "clip": {
                         "fps": float(fps), "name": "default", "tracks": tracks}}]})
    return ReplayScene(commands=tuple(commands), labels=tuple(run.label for run in runs),
                       colors=tuple(run_colors), notes=tuple(notes), fps=float(fps),
                       speed=float(speed), n_frames=n_frames, t0=t0, sim_duration=t_end - t0,
                       zoom=zoom)
