"""The self-contained replay HTML, rendered by a real browser (headless Chromium, software GL).

Screenshots are compared with meshcat's empty scene (same viewer, same camera defaults, no
commands): the robot must be drawn where it stands (the middle of the view), in its run colour,
and two animation times must give different pictures. A missing ``chromium`` fails the test;
set MANITRACK_ALLOW_NO_BROWSER=1 to skip it instead (only where chromium cannot be installed).
"""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from manitrack.viz.replay import static_page, write_html

pytestmark = pytest.mark.browser

WIDTH, HEIGHT = 800, 600  # [px] browser window

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--disable-gpu-compositing",  # WebGL still draws with SwiftShader; the page is composited
    "--disable-gpu-rasterization",  # and rastered on the CPU: a third less CPU (docs/testing.md)
    "--in-process-gpu",  # SwiftShader in the browser process: no GPU process to start and feed
    "--webgl-antialiasing-mode=none",  # no MSAA: a frame 4x faster, only the edges differ
)


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        reason = (
            "headless chromium is not installed, so the replay HTML is NOT tested in a browser. "
            "Install it (Debian: apt-get install -y chromium)"
        )
        if os.environ.get("MANITRACK_ALLOW_NO_BROWSER") == "1":
            pytest.skip("!!! BROWSER TEST SKIPPED (MANITRACK_ALLOW_NO_BROWSER=1): " + reason)
        pytest.fail(reason + ", or set MANITRACK_ALLOW_NO_BROWSER=1 where that is impossible")
    return exe


def sheet(chromium: str, pages: dict, sizes: dict, png) -> tuple:
    """Start one headless Chromium that renders every HTML file (name -> path) as an iframe of
    its window size (``sizes``, default WIDTH x HEIGHT; inside, a page sees that size as its
    window), rows at most 2 x 1280 px wide, in one screenshot ``png`` (a fresh profile: no state
    to load), logging every console message; :func:`screenshots` cuts it apart again."""
    boxes, x, y, row_h = {}, 0, 0, 0
    for name in sorted(pages, key=lambda n: -sizes.get(n, (WIDTH, HEIGHT))[0]):  # wide first
        w, h = sizes.get(name, (WIDTH, HEIGHT))
        if x and x + w > 2 * FRAME[0]:
            x, y, row_h = 0, y + row_h, 0
        boxes[name] = (x, y, w, h)
        x, row_h = x + w, max(row_h, h)
    html = png.with_suffix(".html")
    html.write_text('<html><body style="margin:0">' + "".join(
        f'<iframe src="{pages[n].as_uri()}" style="position:absolute; left:{bx}px; '
        f'top:{by}px; width:{w}px; height:{h}px; border:0"></iframe>'
        for n, (bx, by, w, h) in boxes.items()) + "</body></html>")
    window = (max(b[0] + b[2] for b in boxes.values()), max(b[1] + b[3] for b in boxes.values()))
    cmd = [chromium, *CHROMIUM_FLAGS, "--enable-logging=stderr", "--v=0",
           f"--window-size={window[0]},{window[1]}", f"--user-data-dir={png.with_suffix('')}",
           f"--screenshot={png}", html.as_uri()]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE), png, boxes, window


def screenshots(sheets: list[tuple]) -> tuple[dict[str, np.ndarray], str]:
    """Wait for the Chromium processes of :func:`sheet`; return (name -> screenshot, Chromium's
    stderr: every console message, naming its page)."""
    images, log_text = {}, ""
    for proc, png, boxes, window in sheets:
        try:
            _, err = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        log_text += err.decode(errors="replace")
        assert png.is_file(), f"chromium wrote no screenshot of {list(boxes)}: {log_text[-2000:]}"
        img = np.asarray(Image.open(png).convert("RGB"), dtype=int)
        assert img.shape == (window[1], window[0], 3)
        images.update({n: img[by : by + h, bx : bx + w] for n, (bx, by, w, h) in boxes.items()})
    return images, log_text


def scene_region(img: np.ndarray) -> np.ndarray:
    """Everything below the HTML legend and meshcat's menu bar (top 30 % of the window)."""
    return img[int(0.3 * HEIGHT) :]


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # 40 of 255 on some channel: far above antialiasing / dithering noise between two renders
    return np.max(np.abs(a - b), axis=2) > 40


def orange(img: np.ndarray) -> np.ndarray:
    """Pixels of computed torque's colour (0xFF7F0E, shaded: green about 0.5 red, little blue).

    The empty scene is blue and grey, with a pure red x axis (green = 0), which this excludes.
    """
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 100) & (g > 0.35 * r) & (g < 0.75 * r) & (b < 0.6 * g)


def green(img: np.ndarray) -> np.ndarray:
    """Pixels of PD + gravity's colour (0x2CA02C, shaded): green-dominant."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (g > 90) & (g - r > 50) & (g - b > 30)


FRAME = (1280, 800)  # [px] the window of the framing checks


@pytest.fixture(scope="module")
def shots(chromium, tmp_path_factory, panda):
    """Every page of this file, rendered once: the empty scene; one Panda (computed torque:
    orange) at two times 0.5 s apart, 800 x 600; the framing pages (one and three robots, a UR3
    and a Panda, 1280 x 800); the pose pages. Two contact sheets (:func:`sheet`), one Chromium
    each (one per core): the first renders the Panda's pages while the rest are written.
    Returns (name -> screenshot, Chromium's stderr with the pages' console messages)."""
    from test_viz import CONTROLLERS, synthetic_rollout

    from manitrack.cli import main
    from manitrack.model import load_robot
    from manitrack.viz.replay import build_replay

    work = tmp_path_factory.mktemp("browser")
    pages, sizes, sheets = {}, {}, []
    for spec, robot in (("panda", panda), ("ur3", load_robot("ur3"))):
        # a 1.1 m arm and the smallest here (about 0.7 m); a 0.5 Hz, 0.5 rad sinusoid
        runs = [synthetic_rollout(robot, c, spec=spec, lag=0.1 * (k + 1), amp=0.5)
                for k, c in enumerate(CONTROLLERS)]  # fmt: skip
        one = build_replay(runs[1:2])  # one scene for its pages
        pages[f"{spec}-one"] = write_html(one, work / f"{spec}-one.html", paused_at=0.5)
        pages[f"{spec}-three"] = write_html(runs, work / f"{spec}-three.html", paused_at=0.5)
        sizes.update({f"{spec}-one": FRAME, f"{spec}-three": FRAME})
        if spec == "panda":  # the same page in the default window, and 0.5 s earlier
            pages["one"] = pages["panda-one"]
            pages["one-earlier"] = write_html(one, work / "earlier.html", paused_at=0.0)
            sheets.append(sheet(chromium, pages, sizes, work / "panda.png"))
            pages = {}
    # a pose page plays its animation from load and cannot be opened paused, so "start" is a
    # 0.05 s run (2 frames at 30 fps): the body stays 0.5 m and 120 deg off its ghost at any
    # screenshot time; "run" is a 2 s stretch of manitrack pose's default tumble, caught
    # wherever it is
    pages["empty"] = work / "empty.html"
    pages["empty"].write_text(static_page([]))
    for name, extra in (("start", ["--reference", "rest", "--duration", "0.05"]),
                        ("run", ["--duration", "2"])):
        pages[name] = work / f"{name}.html"
        assert main(["pose", "--plant", "mujoco", *extra, "--no-plot", "--out",
                     str(work / name), "--html", str(pages[name])]) == 0
    sheets.append(sheet(chromium, pages, sizes, work / "rest.png"))
    return screenshots(sheets)


@pytest.fixture(scope="module")
def rendered(shots):
    return shots[0]


def test_robot_is_drawn_where_it_stands(rendered):
    empty, shot = scene_region(rendered["empty"]), scene_region(rendered["one"])
    assert np.std(shot) > 5  # not a blank page
    diff = changed(shot, empty)
    # the Panda fills over half the height of the 800 x 420 px region; 1 % is a safe floor
    assert diff.mean() > 0.01, f"only {diff.mean():.4f} of the pixels differ from the empty scene"
    robot = orange(shot)
    assert orange(empty).sum() < 20  # the empty scene has no robot colour
    assert robot.sum() > 500, f"{robot.sum()} robot-coloured pixels"
    assert diff[robot].mean() > 0.95  # robot-coloured pixels are new pixels
    # the robot stands at the origin, which the camera looks at: the middle of the view
    cols = np.nonzero(robot)[1]
    assert 0.3 * WIDTH < np.median(cols) < 0.7 * WIDTH


def test_two_animation_times_differ(rendered):
    a, b = scene_region(rendered["one-earlier"]), scene_region(rendered["one"])
    moved = changed(a, b)
    # 0.5 s apart the joints have turned by up to 0.5 rad: hundreds of pixels change
    assert moved.sum() > 500, f"only {moved.sum()} pixels differ between t = 0 and 0.5 s"
    assert (orange(a) ^ orange(b)).sum() > 300


def test_comparison_stands_side_by_side(rendered):
    shot = scene_region(rendered["panda-three"])
    second, third = orange(shot), green(shot)
    assert second.sum() > 300 and third.sum() > 300
    # run 1 (computed torque, orange) stands in the middle, run 2 (PD + gravity, green) right
    width = shot.shape[1]
    assert 0.35 * width < np.median(np.nonzero(second)[1]) < 0.65 * width
    assert np.median(np.nonzero(third)[1]) > 0.65 * width


# ------------------------------------------------------------------ framing, whatever is shown


def height_span(mask: np.ndarray) -> float:
    """Fraction of the frame height between the highest and the lowest pixel of ``mask``."""
    rows = np.nonzero(mask.any(axis=1))[0]
    return 0.0 if len(rows) == 0 else (rows.max() - rows.min()) / mask.shape[0]


def without_legend(img: np.ndarray) -> np.ndarray:
    """The frame with the legend's corner (its colour swatches) blanked."""
    out = img.copy()
    out[: int(0.17 * out.shape[0]), : out.shape[1] // 2] = 0
    return out


@pytest.fixture(scope="module")
def framed(rendered):
    return {**rendered, "small": rendered["one"]}  # the Panda's page, 800 x 600


@pytest.mark.parametrize("name", ["ur3-one", "panda-one"])
def test_one_robot_fills_the_frame(framed, name):
    robot = orange(without_legend(framed[name]))
    assert robot.sum() > 5000
    # today's fixed camera showed a UR3 80 px and a Panda 160 px tall in 1280 x 800 (10-20 %)
    assert height_span(robot) >= 0.5, f"{name}: the robot spans {height_span(robot):.0%}"


def test_the_framing_follows_the_window_aspect(framed):
    robot = orange(without_legend(framed["small"]))  # the same page, 800 x 600
    assert height_span(robot) >= 0.5
    cols = np.nonzero(robot.any(axis=0))[0]
    assert cols.min() > 0 and cols.max() < WIDTH - 1  # nothing cut at the sides


@pytest.mark.parametrize("name", ["ur3-three", "panda-three"])
def test_three_robots_fill_the_frame_side_by_side(framed, name):
    shot = without_legend(framed[name])
    robots = orange(shot) | green(shot)
    # three arms in a row are limited by the width (here by wide synthetic sweeps): each stands
    # at least a third of the height (the old fixed camera: three Pandas 20 %); the middle and
    # right ones (orange, green; the left one is blue, like the sky) span over a third of the
    # width, and nothing is cut at the right edge
    assert height_span(orange(shot)) >= 1 / 3, f"{height_span(orange(shot)):.0%}"
    cols = np.nonzero(robots.any(axis=0))[0]
    assert (cols.max() - cols.min()) / FRAME[0] > 0.35
    assert cols.max() < FRAME[0] - 1


# ------------------------------------------------------------------ the pose page (SE(3))
def pink(img: np.ndarray) -> np.ndarray:
    """Pixels of the pose body's colour (a run label that is no law: 0xE377C2, shaded)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 120) & (r - g > 40) & (b - g > 20)


def glass(img: np.ndarray) -> np.ndarray:
    """Pixels of the reference ghost (near-white glass, 0xF5F5F5 at 30 %): bright and grey. The
    empty scene (a blue sky, a blue floor, thin grey lines) has none."""
    lo, hi = img.min(axis=2), img.max(axis=2)
    return (lo > 170) & (hi - lo < 45)


@pytest.fixture(scope="module")
def pose_pages(shots):
    return shots


def test_pose_page_draws_the_body_and_its_ghost(pose_pages):
    shots, log = pose_pages
    # Chromium logs every console message as a CONSOLE line naming its page (its source); but
    # for ANGLE's note that the software compositing of these screenshots reads WebGL back
    console = [line for line in log.splitlines() if ":CONSOLE" in line
               and "GL Driver Message (OpenGL, Performance" not in line]
    for name in ("start", "run"):
        mine = [line for line in console if f"/{name}.html" in line]
        assert not mine, f"console messages on the pose page ({name}): {mine[:5]}"
    empty = scene_region(shots["empty"])
    assert pink(empty).sum() < 20 and glass(empty).sum() < 20  # the empty scene has neither
    for name in ("start", "run"):
        shot = scene_region(shots[name])
        assert np.std(shot) > 5  # not a blank page
        diff = changed(shot, empty)
        # the body, its triad, the ghost, the reference path: a few % of the 800 x 420 region
        assert diff.mean() > 0.01, f"{name}: only {diff.mean():.4f} of the pixels are new"
        body = pink(shot)
        # the 0.3 x 0.2 x 0.1 m box fills thousands of pixels
        assert body.sum() > 500, f"{name}: {body.sum()} body-coloured pixels"
        assert diff[body].mean() > 0.95  # body-coloured pixels are new pixels
    shot = scene_region(shots["start"])
    body, ghost = pink(shot), glass(shot)
    # the see-through ghost box, 0.5 m from the body: hundreds of new pixels, apart from the body
    assert ghost.sum() > 200, f"{ghost.sum()} ghost pixels"
    assert changed(shot, empty)[ghost].mean() > 0.95
    apart = np.linalg.norm(np.median(np.nonzero(body), axis=1)
                           - np.median(np.nonzero(ghost), axis=1))
    assert apart > 20, f"body and ghost {apart:.0f} px apart"
