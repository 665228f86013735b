r"""The replay scene as meshcat commands, shared by the live viewer and the HTML file: frame k
(``fps`` a second) shows the sample nearest to ``t0 + k * speed / fps``. Layout, framing and
meshcat paths: docs/replay.md.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from meshcat.commands import SetObject, SetProperty, SetTransform
from meshcat.geometry import LineBasicMaterial, LineSegments, PointsGeometry, pack_numpy_array
from meshcat.path import Path as MeshcatPath
from scipy.spatial.transform import Rotation

from manitrack.errors import ManitrackError, positive
from manitrack.geometry.se3 import pose
from manitrack.viz import palette
from manitrack.viz.hooks import HOOKS, RunView
from manitrack.viz.results import ReplayRun

ROOT = ("meshcat", "manitrack")
#: the replay camera: a 3/4 view from azimuth 35 deg (from +x towards +y), 20 deg above the
#: horizon, looking at the centre of everything shown; meshcat's vertical field of view
VIEW_AZIMUTH, VIEW_ELEVATION, VERTICAL_FOV = np.radians(35.0), np.radians(20.0), np.radians(75.0)
DESIGN_ASPECT = 4.0 / 3.0  # width / height the framing is computed for (wider windows: more room)
FILL = 0.95  # fraction of the view the content may fill
MAX_FPS = 120.0  # [frames/s] above this the file grows with no visible gain
MAX_FRAMES = 100_000  # frames of one replay (55 min of playback at 30 fps; the page ~ 1 kB each)


@dataclass(frozen=True)
class ReplayScene:
    """meshcat commands (lowered dicts, in order) and what they show."""

    commands: tuple[dict, ...]
    labels: tuple[str, ...]
    colors: tuple[int, ...]  # RGB per run
    notes: tuple[str, ...]  # e.g. "drawing simple shapes: meshes not found"
    speed: float  # simulated seconds per second of playback
    t0: float  # [s] simulated time of frame 0
    sim_duration: float  # [s] simulated time covered
    kind: str = "joint"  # the case shown (:data:`manitrack.viz.hooks.HOOKS`)
    zoom: tuple[float, float] = (1.0, 0.75)  # (k_v, k_h) of :func:`frame_view`


def path_string(*entries: str) -> str:
    """The meshcat path of a scene element, e.g. ``path_string("robots")``."""
    return MeshcatPath(ROOT + entries).lower()


def sample_indices(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the logged sample nearest to each requested time (clamped to the log; the
    earlier of two equally near)."""
    return np.ceil(np.interp(times, t, np.arange(len(t))) - 0.5).astype(int)


def _f32(a: np.ndarray):
    return pack_numpy_array(np.asarray(a, np.float32))["array"]  # meshcat's Float32Array


def _track(node: str, frames: np.ndarray, poses: np.ndarray) -> list[dict]:
    """Position and quaternion (x, y, z, w) keyframe tracks of one node, as three.js animation
    JSON (three.js interpolates a quaternion track along the shorter arc, whatever its signs)."""
    times = _f32(frames)
    return [{"name": f"{node}.position", "type": "vector3", "times": times,
             "values": _f32(poses[:, :3, 3].reshape(-1))},
            {"name": f"{node}.quaternion", "type": "quaternion", "times": times,
             "values": _f32(Rotation.from_matrix(poses[:, :3, :3]).as_quat().reshape(-1))}]


def _matrix(T: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(T).T.reshape(-1)]  # three.js: column-major


def _label_object(text: str, position: np.ndarray, width: float) -> dict:
    """A camera-facing text sprite (meshcat's ``_text`` canvas texture)."""
    tex = {"uuid": str(uuid.uuid4()), "type": "_text", "text": text, "font_size": 44,
           "font_face": "sans-serif"}
    mat = {"uuid": str(uuid.uuid4()), "type": "SpriteMaterial", "map": tex["uuid"],
           "transparent": True, "depthTest": False}
    sprite = {"uuid": str(uuid.uuid4()), "type": "Sprite", "name": "label",
              "material": mat["uuid"], "matrix": _matrix(pose(width * np.eye(3), position))}
    return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [], "materials": [mat],
            "textures": [tex], "object": sprite}


def view_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors of the replay view (world, z up): towards the camera, right and up."""
    az, el = VIEW_AZIMUTH, VIEW_ELEVATION
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(-d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return d, right, np.cross(right, -d)


def frame_view(points: np.ndarray, *, floor_z: float = 0.0,
               margin: float = 0.3) -> tuple[list[dict], tuple[float, float]]:
    r"""Commands that frame ``points`` (n, 3) [m], and the zoom limits (k_v, k_h).

    Everything is moved so that the points' bounding box in view axes (:func:`view_axes`) is
    centred where meshcat's camera looks, over a floor grid at ``floor_z`` [m] (0.25 m squares,
    0.5 m beyond 4 m) covering the points and ``margin`` of their extent beyond. A point p, at
    depth D - p.d from a camera at distance D along d, is inside the fraction FILL of a view of
    aspect A when (|p.up| + pad) <= FILL tan(fov/2) (D - p.d), and likewise across with
    A tan(fov/2): D is the smallest that keeps every point inside for A = 4:3 (pad = 1% of the
    box). Zoom k keeps them inside while k <= min(k_v, k_h A), which the HTML page sets.
    """
    d, right, up = axes = view_axes()
    proj = points @ np.stack(axes).T
    centre = 0.5 * (proj.min(axis=0) + proj.max(axis=0)) @ np.stack(axes)
    pad = 0.01 * float(np.max(np.ptp(proj, axis=0)))
    p = points - centre
    across, tall = np.abs(p @ right) + pad, np.abs(p @ up) + pad
    tan = FILL * np.tan(VERTICAL_FOV / 2)
    distance = max(float(np.max(p @ d + pad + np.maximum(tall / tan,
                                                          across / (DESIGN_ASPECT * tan)))), 0.5)
    depth = tan * (distance - p @ d)
    zoom = (float(np.min(depth / tall)), float(np.min(depth / across)))
    camera = distance * d
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    extent = float(np.max(hi - lo))
    step = 0.25 if extent < 4 else 0.5  # [m]
    a = np.floor((lo - margin * extent - step) / step) * step
    b = np.ceil((hi + margin * extent + step) / step) * step
    xs, ys = np.arange(a[0], b[0] + step / 2, step), np.arange(a[1], b[1] + step / 2, step)
    ends = [[[x, a[1], floor_z], [x, b[1], floor_z]] for x in xs] + [
        [[a[0], y, floor_z], [b[0], y, floor_z]] for y in ys]
    floor = LineSegments(PointsGeometry(np.asarray(ends, np.float32).reshape(-1, 3).T),
                         LineBasicMaterial(color=0x8C8C8C))
    commands = [SetTransform(pose(np.eye(3), -centre), MeshcatPath(ROOT)).lower(),
                *(SetProperty("visible", False, MeshcatPath((node,))).lower()
                  for node in ("Grid", "Axes")),
                SetObject(floor, path=MeshcatPath(ROOT + ("floor",))).lower(),
                # the camera's position in three.js axes (y up): (x, z, -y) of meshcat's (z up)
                SetProperty("position", [float(camera[0]), float(camera[2]), float(-camera[1])],
                            MeshcatPath(("Cameras", "default", "rotated", "<object>"))).lower()]
    return commands, zoom


def _layout(views: Sequence[RunView]) -> tuple[list[np.ndarray], float, int]:
    """Offsets [m] of the runs, their spacing [m] across the view and the number of rows.

    Runs stand side by side, the widest run's extent across the view + 5 cm apart, in r rows
    when that shows them larger by a tenth: c columns of width w and r rows of height h fit a
    4:3 view at the scale min(A / (c w), 1 / (r h)).
    """
    _, right, up = view_axes()
    spacing = max(*(float(np.ptp(view.points @ right)) for view in views), 0.1) + 0.05
    height = max(float(np.ptp(view.points[:, 2])) for view in views) + 0.3  # + the label
    n = len(views)

    def scale(r: int) -> float:
        return min(DESIGN_ASPECT / (-(-n // r) * spacing), 1.0 / (r * height * up[2]))

    best = 1
    for r in range(2, n + 1):
        if scale(r) > 1.1 * scale(best):
            best = r
    ncol = -(-n // best)
    offsets = []
    for k in range(n):
        j, i = divmod(k, ncol)  # row j (0 on top), column i
        in_row = min(ncol, n - j * ncol)
        offsets.append((i - (in_row - 1) / 2) * spacing * right + [0.0, 0.0, -j * height])
    return offsets, spacing, best


def build_scene(
    runs: Sequence[ReplayRun],
    *,
    fps: float = 30.0,  # [frames/s]
    speed: float = 1.0,  # simulated seconds per second of playback
    play: bool = True,
    loop: bool = False,
) -> ReplayScene:
    """Build the meshcat commands that replay ``runs`` (of one case) side by side on one
    timeline, each drawn by its case's hook."""
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise ManitrackError(f"fps must be in (0, {MAX_FPS:g}] [frames/s], got {fps}")
    positive(speed, "speed", must="a positive factor (1 = real time)")
    t0 = min(float(run.t[0]) for run in runs)
    t_end = max(float(run.t[-1]) for run in runs)
    step = speed / fps  # [s] simulated time between frames
    n_frames = int(np.floor((t_end - t0) / step + 1e-9)) + 1
    if n_frames > MAX_FRAMES:  # (each frame is a pose per body in the page)
        raise ManitrackError(f"{t_end - t0:g} s at --speed {speed:g} and --fps {fps:g} is "
                             f"{n_frames} frames, over {MAX_FRAMES}: raise --speed or lower --fps")
    frames = np.arange(n_frames, dtype=float)
    times = t0 + frames * step
    colors = palette.colors_for([run.label for run in runs])
    shared: dict = {}  # one visual (one copy of each mesh) per distinct robot
    views = [HOOKS[run.kind][0](run, sample_indices(run.t, times), c, shared)
             for run, c in zip(runs, colors, strict=True)]
    notes = list(dict.fromkeys(n for view in views for n in view.notes))
    offsets, spacing, rows = _layout(views)  # rows: how many

    geometries: dict[str, dict] = {}
    materials: dict[str, dict] = {}
    children, tracks, commands, pts = [], [], [], []
    for k, (run, view, offset) in enumerate(zip(runs, views, offsets, strict=True)):
        members = []
        for part in view.parts:
            geometries.setdefault(part.geometry["uuid"], part.geometry)
            materials.setdefault(part.material["uuid"], part.material)
            node = f"run{k}_{part.name}"
            moving = part.poses.ndim == 3
            # an instance of the part's stored geometry and material (by uuid)
            members.append({"uuid": str(uuid.uuid4()), "type": part.type, "name": node,
                            "geometry": part.geometry["uuid"], "material": part.material["uuid"],
                            "matrix": _matrix(part.poses[0] if moving else part.poses)})
            if moving:
                tracks.extend(_track(node, frames, part.poses))
        children.append({"uuid": str(uuid.uuid4()), "type": "Group", "name": f"run{k}",
                         "matrix": _matrix(pose(np.eye(3), offset)), "children": members})
        label = offset + [0.0, 0.0, float(view.points[:, 2].max()) + 0.12]
        width = min(0.6, 0.45 * spacing)  # [m] of the label's sprite
        commands.append({"type": "set_object", "path": path_string("labels", f"run{k}"),
                         "object": _label_object(run.label, label, width)})
        pts += [view.points + offset, label[None] + [0.0, 0.0, 0.1 * width]]  # + its text

    group = {"uuid": str(uuid.uuid4()), "type": "Group", "name": "replay",
             "matrix": _matrix(np.eye(4)), "children": children}
    commands.insert(0, {"type": "set_object", "path": path_string("robots"), "object": {
        "metadata": {"version": 4.5, "type": "Object"}, "geometries": list(geometries.values()),
        "materials": list(materials.values()), "object": group}})

    floor_z = min(view.floor_z + offset[2] for view, offset in zip(views, offsets, strict=True))
    framing, zoom = frame_view(np.concatenate(pts), floor_z=floor_z,
                               margin=0.3 if rows == 1 else 0.05)
    commands += framing
    options = {"play": bool(play), "repetitions": 1_000_000 if loop else 1}
    # the viewer ignores the command's path; the meshcat server stores the animation at this
    # node, so a browser that connects later receives it after the objects it animates
    commands.append({"type": "set_animation", "path": path_string("robots"), "options": options,
                     "animations": [{"path": path_string("robots"), "clip": {
                         "fps": float(fps), "name": "default", "tracks": tracks}}]})
    return ReplayScene(commands=tuple(commands), labels=tuple(run.label for run in runs),
                       colors=tuple(colors), notes=tuple(notes), speed=float(speed), t0=t0,
                       sim_duration=t_end - t0, zoom=zoom, kind=runs[0].kind)
