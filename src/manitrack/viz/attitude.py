"""meshcat replay of attitude and pointing runs (consumes only a saved :class:`Rollout`).

* attitude: the body (a box) with its frame triad, and the reference triad (grey, longer);
* pointing: the unit sphere, the pointing vector q (blue rod and ball) and its reference r (red);
* pose: the body (a box with its triad) at q, a grey ghost and triad at the reference r, and the
  reference's path.

:func:`attitude_html` / :func:`pointing_html` return a self-contained static HTML page with the
animation (meshcat's ``Animation`` + ``Visualizer.static_html``). :func:`replay` sends the same
scene to a live viewer and returns the visualizer.
"""

from __future__ import annotations

import contextlib
import sys

import numpy as np

from manitrack.errors import ResultsError
from manitrack.rollout import Rollout

__all__ = ["attitude_html", "pointing_html", "pose_html", "replay", "rollout_html"]


def _visualizer(quiet: bool = False):
    import io

    import meshcat

    # meshcat prints its URL on stdout: to stderr for a live viewer, nowhere for a static page
    with contextlib.redirect_stdout(io.StringIO() if quiet else sys.stderr):
        return meshcat.Visualizer()


def _pose(R: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _frames(ro: Rollout, fps: float) -> np.ndarray:
    t = np.asarray(ro.t)
    if len(t) == 0:
        raise ResultsError("the rollout is empty: nothing to replay")
    n = max(1, int(np.floor((t[-1] - t[0]) * fps)) + 1)
    return np.searchsorted(t, t[0] + np.arange(n) / fps).clip(0, len(t) - 1)


def _grey_triad(scale: float):
    import meshcat.geometry as g

    pts = np.array([[0, 0, 0], [scale, 0, 0], [0, 0, 0], [0, scale, 0], [0, 0, 0],
                    [0, 0, scale]], dtype=np.float32).T
    return g.LineSegments(g.PointsGeometry(position=pts), g.LineBasicMaterial(color=0x777777))


def _rod_pose(u: np.ndarray) -> np.ndarray:
    """Pose of a unit meshcat cylinder (along its y axis, centred) from the origin to u."""
    from manitrack.geometry.so3 import exp

    y = np.array([0.0, 1.0, 0.0])
    a = np.cross(y, u)
    s = float(np.linalg.norm(a))
    R = np.eye(3) if s < 1e-12 else exp(a / s * np.arctan2(s, float(y @ u)))
    if s < 1e-12 and u[1] < 0:
        R = np.diag([1.0, -1.0, -1.0])
    return _pose(R, 0.5 * u)


def _build(ro: Rollout, kind: str, vis, fps: float):
    import meshcat.animation as anim
    import meshcat.geometry as g

    if ro.meta.get("kind") != kind:
        raise ResultsError(f"this rollout is a {ro.meta.get('kind')!r} run, not {kind!r}; "
                           f"replay it with the matching command")
    idx = _frames(ro, fps)
    A = anim.Animation(default_framerate=fps)
    if kind == "attitude":
        vis["body"].set_object(g.Box([0.8, 0.5, 0.25]),
                               g.MeshPhongMaterial(color=0xC8A060, opacity=0.6, transparent=True))
        vis["body_frame"].set_object(g.triad(0.9))
        vis["reference_frame"].set_object(_grey_triad(1.3))
        for f, i in enumerate(idx):
            with A.at_frame(vis, f) as fr:
                fr["body"].set_transform(_pose(ro.q[i]))
                fr["body_frame"].set_transform(_pose(ro.q[i]))
                fr["reference_frame"].set_transform(_pose(ro.r[i]))
    elif kind == "pose":
        # the body (a box and its triad) at q, a ghost of it and a grey triad at the reference
        # r, and the reference's path
        vis["body"].set_object(g.Box([0.3, 0.2, 0.1]),
                               g.MeshPhongMaterial(color=0xC8A060, opacity=0.8, transparent=True))
        vis["body_frame"].set_object(g.triad(0.3))
        vis["reference_ghost"].set_object(
            g.Box([0.3, 0.2, 0.1]), g.MeshPhongMaterial(color=0x909090, opacity=0.3,
                                                        transparent=True))
        vis["reference_frame"].set_object(_grey_triad(0.45))
        path = np.asarray(ro.r)[:, :3, 3].T.astype(np.float32)
        vis["reference_path"].set_object(g.Line(g.PointsGeometry(path),
                                                g.LineBasicMaterial(color=0x777777)))
        for f, i in enumerate(idx):
            with A.at_frame(vis, f) as fr:
                fr["body"].set_transform(ro.q[i])
                fr["body_frame"].set_transform(ro.q[i])
                fr["reference_ghost"].set_transform(ro.r[i])
                fr["reference_frame"].set_transform(ro.r[i])
    else:
        vis["sphere"].set_object(g.Sphere(1.0), g.MeshPhongMaterial(color=0xDDDDDD, opacity=0.25,
                                                                   transparent=True))
        vis["q_rod"].set_object(g.Cylinder(1.0, 0.015), g.MeshLambertMaterial(color=0x2060D0))
        vis["q_tip"].set_object(g.Sphere(0.05), g.MeshLambertMaterial(color=0x2060D0))
        vis["r_rod"].set_object(g.Cylinder(1.0, 0.01), g.MeshLambertMaterial(color=0xD03020))
        vis["r_tip"].set_object(g.Sphere(0.04), g.MeshLambertMaterial(color=0xD03020))
        for f, i in enumerate(idx):
            with A.at_frame(vis, f) as fr:
                fr["q_rod"].set_transform(_rod_pose(ro.q[i]))
                fr["q_tip"].set_transform(_pose(np.eye(3), ro.q[i]))
                fr["r_rod"].set_transform(_rod_pose(ro.r[i]))
                fr["r_tip"].set_transform(_pose(np.eye(3), ro.r[i]))
    vis.set_animation(A, play=True, repetitions=1)
    return vis


def replay(ro: Rollout, fps: float = 30.0, vis=None):
    """Send the animated scene of an attitude or pointing rollout to a meshcat viewer."""
    vis = vis if vis is not None else _visualizer()
    return _build(ro, str(ro.meta.get("kind")), vis, fps)


def _html(ro: Rollout, kind: str, fps: float) -> str:
    vis = _visualizer(quiet=True)
    try:
        _build(ro, kind, vis, fps)
        return vis.static_html()
    finally:
        with contextlib.suppress(Exception):
            proc = getattr(vis.window, "server_proc", None)
            if proc is not None:
                proc.kill()
                proc.wait()


def attitude_html(ro: Rollout, fps: float = 30.0) -> str:
    """Self-contained HTML replay of an attitude rollout (body, body triad, reference triad)."""
    return _html(ro, "attitude", fps)


def pointing_html(ro: Rollout, fps: float = 30.0) -> str:
    """Self-contained HTML replay of a pointing rollout (sphere, q and r)."""
    return _html(ro, "pointing", fps)


def pose_html(ro: Rollout, fps: float = 30.0) -> str:
    """Self-contained HTML replay of a pose rollout (body, ghost at the reference, its path)."""
    return _html(ro, "pose", fps)


def rollout_html(ro: Rollout, fps: float = 30.0) -> str:
    """Static HTML replay of an attitude, pointing or pose rollout, chosen by ``meta['kind']``."""
    kind = ro.meta.get("kind")
    if kind not in ("attitude", "pointing", "pose"):
        raise ResultsError(f"rollout kind {kind!r} is not 'attitude', 'pointing' or 'pose'")
    return _html(ro, str(kind), fps)
