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

Runs are placed side by side along the world y axis, ``spacing`` apart, centred on the origin.

Time. Animation frame k (of ``n_frames``, played at ``fps`` frames per second) shows the logged
sample nearest to simulated time ``t0 + k * speed / fps``: at ``speed = 1`` the replay runs in
real time and the meshcat time scrubber reads simulated seconds since ``t0``; at ``speed = 2``
it plays twice as fast. Runs that end early (diverged) hold their last finite pose.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from meshcat.commands import SetObject, SetProperty, SetTransform
from meshcat.geometry import (
    Line,
    LineBasicMaterial,
    MeshBasicMaterial,
    MeshPhongMaterial,
    PointsGeometry,
    triad,
)
from meshcat.path import Path as MeshcatPath

from manitrack.errors import ManitrackError
from manitrack.viz.results import ReplayRun
from manitrack.viz.visual import RobotVisual, robot_visual, sphere_geometry

ROOT = ("meshcat", "manitrack")
#: robot colours, one per run (RGB hex): orange, blue, green, purple, red, teal
PALETTE = (0xE67E22, 0x2E86C1, 0x27AE60, 0x8E44AD, 0xC0392B, 0x16A085)
GHOST_COLOR = 0xBFC9CA  # light grey-green
GHOST_OPACITY = 0.35  # translucent enough to see the actual robot through it
REFERENCE_PATH_COLOR = 0x222222  # reference end-effector path: near black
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
    spacing: float  # [m] between neighbouring robots along y

    @property
    def duration(self) -> float:
        """Playback length [s]."""
        return self.sim_duration / self.speed

    def animation_time(self, t_sim: float) -> float:
        """Playback time [s] at which simulated time ``t_sim`` [s] is shown."""
        return (t_sim - self.t0) / self.speed


def _path(*entries: str) -> MeshcatPath:
    return MeshcatPath(ROOT + entries)


def path_string(*entries: str) -> str:
    """The meshcat path of a scene element, e.g. ``path_string("robots")``."""
    return _path(*entries).lower()


def _check_rate(fps: float, speed: float) -> None:
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ManitrackError(f"fps must be in (0, {MAX_FPS:g}] [frames/s], got {fps}")
    if not (np.isfinite(speed) and speed > 0):
        raise ManitrackError(f"speed must be a positive factor (1 = real time), got {speed}")


def sample_indices(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the logged sample nearest to each requested time (clamped to the log)."""
    hi = np.clip(np.searchsorted(t, times), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(times))
    hi = hi.astype(int)
    if len(t) == 1:
        return hi
    lo = hi - 1
    return np.where(np.abs(times - t[lo]) <= np.abs(t[hi] - times), lo, hi)


def _joint_poses(model: pin.Model, qs: np.ndarray) -> np.ndarray:
    """World poses of every joint, shape (n, njoints, 4, 4)."""
    data = model.createData()
    out = np.empty((len(qs), model.njoints, 4, 4))
    for i, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        for j in range(model.njoints):
            out[i, j] = data.oMi[j].homogeneous
    return out


def _quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotations (n, 3, 3), sign-continuous along n."""
    quats = np.array([pin.Quaternion(Ri).coeffs() for Ri in R])
    for i in range(1, len(quats)):
        if quats[i] @ quats[i - 1] < 0:
            quats[i] = -quats[i]
    return quats


def _f32(a: np.ndarray):
    from umsgpack import Ext

    return Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())  # meshcat's Float32Array


def _track(node: str, frames: np.ndarray, poses: np.ndarray) -> list[dict]:
    """Position and quaternion keyframe tracks of one node, as three.js animation JSON."""
    times = _f32(frames)
    return [
        {
            "name": f"{node}.position",
            "type": "vector3",
            "times": times,
            "values": _f32(poses[:, :3, 3].reshape(-1)),
        },
        {
            "name": f"{node}.quaternion",
            "type": "quaternion",
            "times": times,
            "values": _f32(_quaternions_xyzw(poses[:, :3, :3]).reshape(-1)),
        },
    ]


def _matrix(T: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(T).T.reshape(-1)]  # three.js: column-major


def _label_object(text: str, position: np.ndarray, width: float) -> dict:
    """A camera-facing text sprite (meshcat's ``_text`` canvas texture)."""
    tex = {
        "uuid": str(uuid.uuid4()),
        "type": "_text",
        "text": text,
        "font_size": 44,
        "font_face": "sans-serif",
    }
    mat = {
        "uuid": str(uuid.uuid4()),
        "type": "SpriteMaterial",
        "map": tex["uuid"],
        "transparent": True,
        "depthTest": False,
    }
    T = np.diag([width, width, width, 1.0])
    T[:3, 3] = position
    return {
        "metadata": {"version": 4.5, "type": "Object"},
        "geometries": [],
        "materials": [mat],
        "textures": [tex],
        "object": {
            "uuid": str(uuid.uuid4()),
            "type": "Sprite",
            "name": "label",
            "material": mat["uuid"],
            "matrix": _matrix(T),
        },
    }


def _target_frames(run: ReplayRun, idx: np.ndarray) -> np.ndarray | None:
    """Poses (n, 4, 4) of the end-effector target at the frames, for a run along an
    end-effector reference (arrays ``ee_pos_ref``, ``ee_quat_ref`` (qw, qx, qy, qz)); else None."""
    arrays = run.rollout.arrays
    if "ee_quat_ref" not in arrays or "ee_pos_ref" not in arrays:
        return None
    quat = np.asarray(arrays["ee_quat_ref"][: run.n_valid], float)[idx]
    T = np.repeat(np.eye(4)[None], len(idx), axis=0)
    T[:, :3, :3] = [pin.Quaternion(*qi).normalized().toRotationMatrix() for qi in quat]
    T[:, :3, 3] = np.asarray(arrays["ee_pos_ref"][: run.n_valid], float)[idx]
    return T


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
    _check_rate(fps, speed)
    if not runs:
        raise ManitrackError("nothing to replay: no runs")
    t0 = min(float(run.t[0]) for run in runs)
    t_end = max(float(run.t[-1]) for run in runs)
    step = speed / fps  # [s] simulated time between frames
    n_frames = int(np.floor((t_end - t0) / step + 1e-9)) + 1
    frames = np.arange(n_frames, dtype=float)
    times = t0 + frames * step

    # one visual (so one copy of each mesh) per distinct robot, however many runs show it
    visuals: dict[tuple, RobotVisual] = {}
    notes: list[str] = []
    for run in runs:
        if _robot_key(run) not in visuals:
            vis = robot_visual(run.robot)
            visuals[_robot_key(run)] = vis
            if vis.note:
                notes.append(vis.note)

    # forward kinematics of every run at the frame times, for the actual and reference motion
    per_run = []
    reach = 0.3  # [m] horizontal extent of the widest robot, at least
    for run in runs:
        idx = sample_indices(run.t, times)
        poses_q = _joint_poses(run.robot.pin_model, run.q[idx])
        poses_r = _joint_poses(run.robot.pin_model, run.r[idx])
        ee, ee_ref = run.ee_paths()
        pts = np.concatenate(
            [poses_q[:, :, :3, 3].reshape(-1, 3), poses_r[:, :, :3, 3].reshape(-1, 3), ee, ee_ref]
        )
        reach = max(reach, float(np.max(np.linalg.norm(pts[:, :2], axis=1))))
        per_run.append((idx, poses_q, poses_r, ee, ee_ref))
    spacing = 2.0 * reach + 0.4  # [m] clearance between neighbouring robots
    offsets = [np.array([0.0, (k - (len(runs) - 1) / 2) * spacing, 0.0]) for k in range(len(runs))]

    geometries: dict[str, dict] = {}
    materials: list[dict] = []
    children: list[dict] = []
    tracks: list[dict] = []
    marker = sphere_geometry(EE_MARKER_RADIUS)
    geometries[marker["uuid"]] = marker
    colors = []
    commands: list[dict] = []
    for k, run in enumerate(runs):
        color = PALETTE[k % len(PALETTE)]
        colors.append(color)
        vis = visuals[_robot_key(run)]
        _, poses_q, poses_r, ee, ee_ref = per_run[k]
        mat_robot = MeshPhongMaterial(color=color, shininess=40)
        mat_ghost = MeshPhongMaterial(color=GHOST_COLOR, opacity=GHOST_OPACITY, depthWrite=False)
        mat_ee = MeshBasicMaterial(color=color)
        mat_ee_ref = MeshBasicMaterial(color=REFERENCE_PATH_COLOR)
        for m in (mat_robot, mat_ghost, mat_ee, mat_ee_ref):
            materials.append(m.lower(None))
        members = []
        for role, poses, mat in (("robot", poses_q, mat_robot), ("ghost", poses_r, mat_ghost)):
            for part in vis.parts:
                geometries.setdefault(part.geometry["uuid"], part.geometry)
                node = f"run{k}_{role}_{part.name}"
                world = poses[:, part.parent_joint] @ part.placement  # (n_frames, 4, 4)
                members.append(
                    {
                        "uuid": str(uuid.uuid4()),
                        "type": "Mesh",
                        "name": node,
                        "geometry": part.geometry["uuid"],
                        "material": mat.uuid,
                        "matrix": _matrix(world[0]),
                        "renderOrder": int(role == "ghost"),
                    }
                )
                if part.parent_joint != 0:  # the base does not move: no track
                    tracks.extend(_track(node, frames, world))
        for name, path, mat in (("ee", ee, mat_ee), ("ee_ref", ee_ref, mat_ee_ref)):
            node = f"run{k}_{name}"
            pos = np.repeat(np.eye(4)[None], n_frames, axis=0)
            pos[:, :3, 3] = path[per_run[k][0]]
            members.append(
                {
                    "uuid": str(uuid.uuid4()),
                    "type": "Mesh",
                    "name": node,
                    "geometry": marker["uuid"],
                    "material": mat.uuid,
                    "matrix": _matrix(pos[0]),
                }
            )
            tracks.extend(_track(node, frames, pos))
        target = _target_frames(run, per_run[k][0])
        if target is not None:  # an end-effector reference: its target frame, moving
            tri = triad(TARGET_FRAME_SIZE)
            geom, mat = tri.geometry.lower(None), tri.material.lower(None)
            geometries[geom["uuid"]] = geom
            materials.append(mat)
            node = f"run{k}_ee_target"
            members.append({"uuid": str(uuid.uuid4()), "type": "LineSegments", "name": node,
                            "geometry": geom["uuid"], "material": mat["uuid"],
                            "matrix": _matrix(target[0])})
            tracks.extend(_track(node, frames, target))
        group = np.eye(4)
        group[:3, 3] = offsets[k]
        children.append(
            {
                "uuid": str(uuid.uuid4()),
                "type": "Group",
                "name": f"run{k}",
                "matrix": _matrix(group),
                "children": members,
            }
        )

        # end-effector paths and label: light, separate objects (toggle them in the meshcat menu)
        for name, path, line_color in (
            ("actual", ee, color),
            ("reference", ee_ref, REFERENCE_PATH_COLOR),
        ):
            line = Line(
                PointsGeometry(np.asarray(path, np.float32).T), LineBasicMaterial(color=line_color)
            )
            commands.append(SetObject(line, path=_path("paths", f"run{k}", name)).lower())
        commands.append(SetTransform(group, _path("paths", f"run{k}")).lower())
        top = float(np.max(np.concatenate([poses_q[:, :, 2, 3].ravel(), ee[:, 2]])))
        label = {
            "type": "set_object",
            "path": path_string("labels", f"run{k}"),
            "object": _label_object(
                run.label, offsets[k] + [0.0, 0.0, top + 0.25], min(0.9, 0.6 * spacing)
            ),
        }
        commands.append(label)

    robots = {
        "type": "set_object",
        "path": path_string("robots"),
        "object": {
            "metadata": {"version": 4.5, "type": "Object"},
            "geometries": list(geometries.values()),
            "materials": materials,
            "object": {
                "uuid": str(uuid.uuid4()),
                "type": "Group",
                "name": "replay",
                "matrix": _matrix(np.eye(4)),
                "children": children,
            },
        },
    }
    commands.insert(0, robots)

    # camera: from +x and above, looking at the origin, far enough to frame every robot (the
    # camera node's coordinates are three.js', y up). meshcat's vertical field of view is 75 deg.
    width = len(runs) * spacing  # [m]
    distance = max(1.6, 0.5 * width + 0.6)  # [m]
    commands.append(
        SetProperty(
            "position",
            [distance, 0.35 * distance, 0.0],
            MeshcatPath(("Cameras", "default", "rotated", "<object>")),
        ).lower()
    )
    options = {"play": bool(play), "repetitions": 1_000_000 if loop else 1}
    commands.append(
        {
            "type": "set_animation",
            # the viewer ignores this path; the meshcat server stores the animation at this node,
            # so a browser that connects later receives it after the objects it animates
            "path": path_string("robots"),
            "animations": [
                {
                    "path": path_string("robots"),
                    "clip": {"fps": float(fps), "name": "default", "tracks": tracks},
                }
            ],
            "options": options,
        }
    )
    return ReplayScene(
        commands=tuple(commands),
        labels=tuple(run.label for run in runs),
        colors=tuple(colors),
        notes=tuple(notes),
        fps=float(fps),
        speed=float(speed),
        n_frames=n_frames,
        t0=t0,
        sim_duration=t_end - t0,
        spacing=spacing,
    )
