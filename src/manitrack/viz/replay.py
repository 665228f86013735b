"""Browser replay of saved runs with meshcat: a self-contained HTML file (:func:`write_html`)
or a live viewer (:func:`serve`), of a results folder, one ``.npz`` log or Rollouts of any case,
side by side on one timeline. Nothing is written or served until every log has been checked.
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import string
import subprocess
import time
import warnings
import webbrowser
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from manitrack.errors import ManitrackError
from manitrack.rollout import write_bytes_atomic

if TYPE_CHECKING:  # meshcat (about 0.3 s to import) only once a replay is drawn
    from manitrack.model import RobotModel
    from manitrack.viz.results import Results
    from manitrack.viz.scene import ReplayScene

__all__ = ["LiveViewer", "ReplayWarning", "build_replay", "serve", "static_page", "write_html"]

#: the arrays an arm run's replay reads (:mod:`manitrack.viz.hooks`); the others may be dropped
REPLAYED = ("t", "q", "r", "ee_pos", "ee_pos_ref", "ee_quat_ref")


class ReplayWarning(UserWarning):
    """Something the replay shows differently than asked (e.g. simple shapes for missing meshes)."""


def static_page(commands: Sequence[dict], *, title: str = "manitrack replay", legend: str = "",
                replay: dict | None = None) -> str:
    """A self-contained HTML page (``page.html``): meshcat's viewer script plus ``commands``
    (lowered dicts, msgpack-encoded as the server sends them, applied in order when the page
    loads), ``legend`` HTML at the top left, and ``replay`` (``zoom``, ``t0``, ``speed``,
    ``paused_at``): the camera zoom for the window, the clock and an opening pause."""
    import meshcat
    import umsgpack

    script = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    try:
        viewer = script.read_text(encoding="utf-8")
    except OSError as exc:  # pragma: no cover - a broken meshcat install
        raise ManitrackError(f"cannot read meshcat's viewer script {script}: {exc}; reinstall "
                             "meshcat (pip install --force-reinstall meshcat)") from exc
    encoded = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands]
    page = string.Template((Path(__file__).parent / "page.html").read_text(encoding="utf-8"))
    return page.substitute(title=html.escape(title), legend=legend, meshcat=viewer,
                           commands=json.dumps(encoded), replay=json.dumps(replay))


def _legend(scene: ReplayScene) -> str:
    """The legend: the title with the clock, a colour swatch per run, what the case shows."""
    from manitrack.viz.hooks import HOOKS

    rows = "".join(f'<div><span class="swatch" style="background:#{c:06x}"></span>'
                   f"{html.escape(label)}</div>"
                   for label, c in zip(scene.labels, scene.colors, strict=True))
    case = "arm" if scene.kind == "joint" else scene.kind
    return (f'<div id="manitrack-legend"><b>manitrack {case} replay</b> '
            f'<span id="manitrack-time"></span>{rows}<div>{HOOKS[scene.kind][1]}</div>'
            f"<div>speed x{scene.speed:g}; play / pause / drag time: Open Controls, Animations"
            "</div></div>")


def build_replay(results: Results, *, fps: float = 30.0, speed: float = 1.0, loop: bool = False,
                 play: bool = True, robot: RobotModel | None = None) -> ReplayScene:
    """Load and check ``results`` and build the replay scene (no file, no server): one scene
    for a file and a live viewer, as :func:`write_html` and :func:`serve` take it for ``results``
    (with its own options) and issue its ``notes`` (e.g. simple shapes) as ReplayWarning."""
    from manitrack.viz.results import load_runs
    from manitrack.viz.scene import ReplayScene, build_scene

    if isinstance(results, ReplayScene):
        return results
    return build_scene(load_runs(results, robot=robot), fps=fps, speed=speed, play=play,
                       loop=loop)


def write_html(
    results: Results | ReplayScene,  # or a scene of build_replay
    path: str | Path,
    *,
    fps: float = 30.0,  # [frames/s] of playback stored in the file
    speed: float = 1.0,  # simulated seconds per second of playback (1 = real time)
    loop: bool = False,
    paused_at: float | None = None,  # [s] simulated time to open paused at (None: play)
    robot: RobotModel | None = None,
) -> Path:
    """Write a self-contained HTML replay of ``results`` atomically and return its path.

    The file needs no server and no network: meshcat's viewer script, each mesh once, one pose
    per moving part per frame (the nearest logged sample). ``robot`` overrides the robot named in
    arm logs. Bad input raises ResultsError / ManitrackError before anything is written.
    """
    path = Path(path)
    if path.is_dir():
        raise ManitrackError(f"{path} is a folder; pass a file name such as {path / 'replay.html'}")
    scene = build_replay(results, fps=fps, speed=speed, loop=loop, robot=robot)
    t_last = scene.t0 + scene.sim_duration
    if paused_at is not None and not (scene.t0 <= paused_at <= t_last):
        raise ManitrackError(f"paused_at = {paused_at} s is outside the runs' time span "
                             f"[{scene.t0:g}, {t_last:g}] s")
    from manitrack.viz.scene import FILL

    replay = {"zoom": scene.zoom, "fill": FILL, "t0": scene.t0, "speed": scene.speed,
              "paused_at": None if paused_at is None else (paused_at - scene.t0) / scene.speed}
    page = static_page(scene.commands, title="manitrack replay: " + ", ".join(scene.labels),
                       legend=_legend(scene), replay=replay)
    for note in scene.notes:
        warnings.warn(note, ReplayWarning, stacklevel=2)
    return write_bytes_atomic(path, page.encode("utf-8"))


@dataclass
class LiveViewer:
    """A running meshcat server showing a replay. Close it with :meth:`close` (or ``with``)."""

    url: str  # the page to open, e.g. http://127.0.0.1:7000/static/
    visualizer: Any = field(repr=False)  # the meshcat.Visualizer
    scene: ReplayScene = field(repr=False)
    server: subprocess.Popen | None = field(default=None, repr=False)  # ours, or None

    def close(self) -> None:
        """Stop the meshcat server this viewer started (a no-op for an external server)."""
        with contextlib.suppress(AttributeError):  # (None: serve failed before it connected)
            self.visualizer.window.zmq_socket.close(linger=0)  # (a no-op once closed)
        if self.server is not None:
            with self.server as proc:  # closes both pipes (server.start opens them) and waits
                proc.kill()  # (a no-op once it exited) the server keeps nothing to save

    def wait(self) -> None:
        """Block until Ctrl-C (raised on, for exit 130) or the server exits, then close."""
        try:
            while self.server is None or self.server.poll() is None:
                time.sleep(0.5)
        finally:
            self.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def serve(results: Results | ReplayScene, *, fps: float = 30.0, speed: float = 1.0,
          loop: bool = False, robot: RobotModel | None = None, zmq_url: str | None = None,
          open_browser: bool = False) -> LiveViewer:
    """Serve the scene of :func:`write_html` in meshcat's live viewer (it plays at once; a
    browser opened later receives all of it) and return the running viewer: on a server of its
    own (:mod:`manitrack.viz.server`) unless ``zmq_url`` names one. Bad input raises first."""
    import meshcat

    from manitrack.viz import server as loopback

    scene = build_replay(results, fps=fps, speed=speed, loop=loop, robot=robot)
    proc, zmq_url, _ = loopback.start() if zmq_url is None else (None, zmq_url, None)
    viewer = LiveViewer(url="", visualizer=None, scene=scene, server=proc)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
            vis = viewer.visualizer = meshcat.Visualizer(zmq_url=zmq_url)
        viewer.url = vis.url()
        for command in scene.commands:  # already lowered: window.send only calls .lower()
            vis.window.send(SimpleNamespace(lower=lambda command=command: command))
    except BaseException:
        viewer.close()
        raise
    for note in scene.notes:
        warnings.warn(note, ReplayWarning, stacklevel=2)
    if open_browser:
        webbrowser.open(viewer.url, new=2)
    return viewer
