"""``manitrack replay RESULTS``: watch saved runs in the browser (meshcat), or write an HTML file.

    manitrack replay results/compare-ur5              # live viewer: prints the URL, Ctrl-C stops
    manitrack replay results/compare-ur5 --html ur5.html
    manitrack replay results/compare-ur5/computed-torque.npz --speed 0.5

RESULTS is a results folder written by ``manitrack run``, ``compare``, ``attitude``, ``pointing``
or ``pose`` (every run side by side), or one run's ``.npz`` log. Replay never re-simulates.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from manitrack.commands._common import add_command, add_robot_args, check_one_robot, plain
from manitrack.errors import ManitrackError


def register(subparsers) -> None:
    p = add_command(
        subparsers, "replay",
        help="replay saved runs in the browser (meshcat live viewer or a self-contained HTML file)",
        description=plain(__doc__) + "\nAn arm with its meshes, a translucent ghost at the "
        "reference r(t) and the end-effector paths (a body and its reference for the other "
        "cases); a comparison folder shows one run per controller side by side on one "
        "timeline (play / pause / drag time in meshcat's Animations menu). A folder is "
        "replayed only if it is complete (its summary.json lists every log).",
    )
    p.add_argument("results", type=Path,
                   help="results folder (summary.json + .npz logs) or one .npz")
    p.add_argument("--html", nargs="?", const="", default=None, metavar="FILE",
                   help="write a self-contained HTML replay to FILE (without FILE: "
                   "<results>/replay.html, or <log>.html beside one .npz) and exit")
    p.add_argument("--serve", action="store_true",
                   help="with --html: also start the live viewer afterwards")
    p.add_argument("--fps", type=float, default=30.0,
                   help="animation frames per second of playback")
    p.add_argument("--speed", type=float, default=1.0,
                   help="playback speed factor: simulated seconds per second (1 = real time)")
    p.add_argument("--loop", action="store_true", help="repeat the animation")
    p.add_argument("--paused-at", type=float, metavar="T",
                   help="with --html: open paused at simulated time T [s] instead of playing")
    add_robot_args(p)  # default: the robot recorded in the logs
    p.add_argument("--open", action="store_true", help="open the live viewer in a web browser")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from manitrack.model import load_robot
    from manitrack.results import check_writable_file
    from manitrack.viz.replay import ReplayWarning, build_replay, serve, write_html
    from manitrack.viz.results import result_files

    results = args.results
    if (results / "sweep.json").is_file():
        raise ManitrackError(f"{results} is a sweep folder, which keeps metrics only: replay one "
                             f"run's log (sweep --keep-logs), e.g. {results / 'logs'}/"
                             "run-000000.npz")
    files = result_files(results, complete=True)  # one .npz, or every log of a complete folder
    if args.html is not None:  # FILE, or <results>/replay.html, or <log>.html beside one .npz
        args.html = Path(args.html) if args.html else (
            results / "replay.html" if results.is_dir() else results.with_suffix(".html"))
        check_writable_file(args.html)
    if args.paused_at is not None and args.html is None:
        raise ManitrackError("--paused-at applies to --html files; the live viewer always plays")
    check_one_robot(args)  # the robot: --robot / --urdf, else the one recorded in the logs
    robot = load_robot(args.urdf or args.robot, package_dirs=args.package_dirs or (),
                       fixed_base=bool(args.fixed_base)) if args.robot or args.urdf else None
    t0 = time.perf_counter()
    scene = build_replay(files, fps=args.fps, speed=args.speed, loop=args.loop, robot=robot)
    for note in scene.notes:  # (e.g. simple shapes for missing meshes)
        print(f"manitrack replay: note: {note}", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReplayWarning)  # the notes, printed above
        if args.html is not None:
            path = write_html(scene, args.html, paused_at=args.paused_at)
            elapsed = time.perf_counter() - t0
            print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {elapsed:.1f} s); open it "
                  "in any browser")
            if not args.serve:
                return 0
        viewer = serve(scene, open_browser=args.open)  # the same scene
    print(f"meshcat replay of {', '.join(viewer.scene.labels)}")
    print(f"open {viewer.url}  (Ctrl-C to stop)", flush=True)
    args.unsaved = "the live viewer stopped"  # (Ctrl-C: exit 130)
    viewer.wait()  # until Ctrl-C; the server stops with this command, whatever ends it
    return 0
