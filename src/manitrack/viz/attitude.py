"""meshcat replay of attitude, pointing and pose runs (consumes only a saved :class:`Rollout`).

* attitude: the body (a box, in its law's colour) with its frame triad, and the reference triad
  (dark grey, longer);
* pointing: the unit sphere, the pointing vector q (rod and ball, in the law's colour) and its
  reference r (dark grey);
* pose: the body (a box with its triad) at q, a glass ghost and triad at the reference r, and the
  reference's path.

The body turns about the centre of the view, above a floor grid, with a legend and a clock like
the arm replay. :func:`rollout_html` returns a self-contained static HTML page (no server is
started for it); :func:`replay` sends the same commands to a live viewer on 127.0.0.1.
"""

from __future__ import annotations

import html as html_lib
from types import SimpleNamespace

import meshcat.geometry as g
import numpy as np
from meshcat.animation import Animation
from meshcat.commands import SetAnimation, SetObject
from meshcat.path import Path as MeshcatPath
from scipy.spatial.transform import Rotation

from manitrack.errors import ResultsError
from manitrack.geometry.se3 import pose as _pose
from manitrack.rollout import Rollout
from manitrack.viz import palette
from manitrack.viz.replay import clock_script, framing_script, legend_html, live_viewer, static_page
from manitrack.viz.scene import frame_view

__all__ = ["replay", "rollout_html"]


def _frames(ro: Rollout, fps: float) -> np.ndarray:
    t = np.asarray(ro.t)
    if len(t) == 0:
        raise ResultsError("the rollout is empty: nothing to replay")
    n = max(1, int(np.floor((t[-1] - t[0]) * fps)) + 1)
    return np.searchsorted(t, t[0] + np.arange(n) / fps).clip(0, len(t) - 1)


def _grey_triad(scale: float):
    """meshcat's triad in the reference's dark grey (its vertex colours left unused)."""
    return g.LineSegments(g.triad(scale).geometry,
                          g.LineBasicMaterial(color=palette.REFERENCE, linewidth=2))


def _rod_pose(u: np.ndarray) -> np.ndarray:
    """Pose of a unit meshcat cylinder (along its y axis, centred) from the origin to u: the
    least rotation taking y to u (scipy's ``align_vectors``; by pi if u = -y)."""
    return _pose(Rotation.align_vectors(u, [0.0, 1.0, 0.0])[0].as_matrix(), 0.5 * u)


def _objects(ro: Rollout, kind: str) -> list[tuple]:
    """What a kind shows: (node, geometry, material or None, pose at sample i or None if still)."""
    q, r, color = np.asarray(ro.q), np.asarray(ro.r), _law_color(ro)
    if kind == "attitude":  # the body (a box and its triad) at q, a grey triad at r
        return [("body", g.Box([0.8, 0.5, 0.25]),
                 g.MeshPhongMaterial(color=color, opacity=0.75, transparent=True),
                 lambda i: _pose(q[i])),
                ("body_frame", g.triad(0.9), None, lambda i: _pose(q[i])),
                ("reference_frame", _grey_triad(1.3), None, lambda i: _pose(r[i]))]
    if kind == "pose":  # the body at q, a ghost of it and a grey triad at r, r's path
        return [("body", g.Box([0.3, 0.2, 0.1]),
                 g.MeshPhongMaterial(color=color, opacity=0.8, transparent=True), q.__getitem__),
                ("body_frame", g.triad(0.3), None, q.__getitem__),
                ("reference_ghost", g.Box([0.3, 0.2, 0.1]),
                 g.MeshPhongMaterial(color=palette.GHOST, opacity=0.3, transparent=True,
                                     emissive=0x666666), r.__getitem__),
                ("reference_frame", _grey_triad(0.45), None, r.__getitem__),
                ("reference_path", g.Line(g.PointsGeometry(r[:, :3, 3].T.astype(np.float32)),
                                          g.LineBasicMaterial(color=palette.REFERENCE)),
                 None, None)]
    # pointing: the unit sphere, q and r as rods with a ball at the tip
    return [("sphere", g.Sphere(1.0),
             g.MeshPhongMaterial(color=0xDDDDDD, opacity=0.25, transparent=True), None),
            ("q_rod", g.Cylinder(1.0, 0.015), g.MeshLambertMaterial(color=color),
             lambda i: _rod_pose(q[i])),
            ("q_tip", g.Sphere(0.05), g.MeshLambertMaterial(color=color),
             lambda i: _pose(np.eye(3), q[i])),
            ("r_rod", g.Cylinder(1.0, 0.01), g.MeshLambertMaterial(color=palette.REFERENCE),
             lambda i: _rod_pose(r[i])),
            ("r_tip", g.Sphere(0.04), g.MeshLambertMaterial(color=palette.REFERENCE),
             lambda i: _pose(np.eye(3), r[i]))]


def _build(ro: Rollout, kind: str, fps: float) -> list[dict]:
    """The lowered meshcat commands of the objects of ``kind`` under /meshcat/manitrack and of
    their animation (meshcat's ``Animation``; no visualizer, no server)."""
    root = MeshcatPath(("meshcat", "manitrack"))
    objects = _objects(ro, kind)
    commands = [SetObject(geometry, material, root.append(name)).lower()
                for name, geometry, material, _ in objects]
    A = Animation(default_framerate=fps)
    for f, i in enumerate(_frames(ro, fps)):
        with A.at_frame(SimpleNamespace(path=root), f) as frame:  # at_frame reads .path only
            for name, _, _, pose in objects:
                if pose is not None:
                    frame[name].set_transform(pose(i))
    return commands + [SetAnimation(A, play=True, repetitions=1).lower()]


def _law_color(ro: Rollout) -> int:
    label = str(ro.meta.get("label") or ro.meta.get("controller") or "")
    return palette.colors_for([label])[0]


#: what each kind shows, for the legend: (colour or None for the law's, text)
_LEGEND = {
    "attitude": ((None, "the body R(t): box and RGB triad"),
                 (palette.REFERENCE, "the reference R_ref(t): dark grey triad")),
    "pointing": ((None, "the pointing direction q(t)"),
                 (palette.REFERENCE, "the reference r(t)")),
    "pose": ((None, "the body g(t): box and RGB triad"),
             (palette.GHOST, "the reference g_ref(t): glass box, dark grey triad and path")),
}


def _extent(ro: Rollout, kind: str) -> np.ndarray:
    """Points [m] the view must hold: the body's reach about the origin, or the pose path."""
    if kind == "pose":
        p = np.concatenate([np.asarray(ro.q)[:, :3, 3], np.asarray(ro.r)[:, :3, 3]])
        return np.concatenate([p - 0.45, p + 0.45])
    r = 1.3 if kind == "attitude" else 1.05  # [m] longest triad / the unit sphere
    k = np.arange(64) + 0.5  # a Fibonacci sphere of 64 points, radius r
    z = 1 - 2 * k / 64
    phi = np.pi * (1 + 5**0.5) * k
    rho = np.sqrt(1 - z**2)
    return r * np.c_[rho * np.cos(phi), rho * np.sin(phi), z]


def _commands(ro: Rollout, kind: str, fps: float) -> tuple[list[dict], tuple]:
    """The scene's commands (body at the centre of the view, a floor below, the camera)."""
    commands = _build(ro, kind, fps)
    pts = _extent(ro, kind)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    # the floor just under everything shown; it may run out of the view, the body may not
    framing, zoom = frame_view(pts, centre, floor_z=float(pts[:, 2].min()) - 0.05, margin=0.6)
    return commands + framing, zoom


def replay(ro: Rollout, fps: float = 30.0):
    """Send the animated scene of an attitude / pointing / pose rollout to a live meshcat
    viewer (a server on 127.0.0.1 of its own); return the
    :class:`~manitrack.viz.replay.LiveViewer` (``.url``, ``.wait()``, ``.close()``)."""
    return live_viewer(_commands(ro, _kind(ro), fps)[0])


def _kind(ro: Rollout) -> str:
    kind = ro.meta.get("kind")
    if kind not in _LEGEND:
        raise ResultsError(f"rollout kind {kind!r} is not 'attitude', 'pointing' or 'pose'")
    return str(kind)


def rollout_html(ro: Rollout, fps: float = 30.0) -> str:
    """Static HTML replay of an attitude, pointing or pose rollout, chosen by ``meta['kind']``."""
    kind = _kind(ro)
    commands, zoom = _commands(ro, kind, fps)
    label = str(ro.meta.get("label") or ro.meta.get("controller") or kind)
    rows = [(_law_color(ro) if c is None else c, text) for c, text in _LEGEND[kind]]
    legend = legend_html(f"manitrack {kind} replay: {html_lib.escape(label)}", rows,
                         "play / pause / drag time: Open Controls, Animations")
    t0 = float(np.asarray(ro.t)[0]) if len(ro.t) else 0.0
    return static_page(commands, title=f"manitrack {kind} replay: {label}", legend=legend,
                       script=framing_script(zoom) + clock_script(t0, 1.0))
