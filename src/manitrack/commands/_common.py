"""The one CLI convention (docs/command-line.md): options every sub-command shares, defined
once, and the one results folder every simulating command writes. Help text is plain (no
reStructuredText markup) and shows every default.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import textwrap
from collections.abc import Callable, Iterable
from itertools import groupby
from pathlib import Path
from typing import Any

from manitrack.errors import ConfigurationError


def plain(text: str) -> str:
    """Docstring text for a terminal: ``code`` -> code, :func:`x` -> x, 'Examples::' -> ':'."""
    text = re.sub(r":(?:func|class|meth|mod|attr|data|exc):`~?([^`]+)`", r"\1", text)
    return re.sub(r"::$", ":", text.replace("``", ""), flags=re.MULTILINE)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks, strips reST markup and appends every default."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        """Refills each paragraph of prose to the terminal; indented lines (examples) stay."""
        lines = []
        for prose, run in groupby(plain(text).splitlines(), lambda s: s[:1] not in ("", " ")):
            lines += [textwrap.fill(" ".join(run), width, initial_indent=indent,
                                    subsequent_indent=indent)] if prose else [
                indent + line if line.strip() else "" for line in run]  # noqa: B031 (read once)
        return "\n".join(lines)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = plain(action.help)
        if ("default" in text or not action.option_strings or action.default is False
                or action.default in (None, [], argparse.SUPPRESS)):
            return text
        return text + " (default: %(default)s)"


def add_command(sub, name: str, *, help: str, description: str | None = None):
    """A sub-command parser with the shared help style; it reads '-1,0,0' or '-1e-3' after an
    option as its value (as Python 3.13's argparse does: '--axis -1,0,0'), not as an option."""
    p = sub.add_parser(name, help=help, description=description or help,
                       formatter_class=HelpFormatter)
    p._negative_number_matcher = re.compile(r"^-\.?\d")
    return p


# ----------------------------------------------------------------------------- value types
def _bounded(cast, *, strict: bool):
    """argparse type: a ``cast`` (int or float) value > 0 (``strict``) or >= 0, finite."""
    what = "an integer" if cast is int else "a finite number"
    bound = "> 0" if strict else ">= 0"

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} {bound}, got {text!r}") from None
        if not (value < float("inf") and (value > 0 if strict else value >= 0)):
            raise argparse.ArgumentTypeError(f"expected {what} {bound}, got {text}")
        return value
    return parse


nonnegative_int, positive_int = _bounded(int, strict=False), _bounded(int, strict=True)
positive_float, nonnegative_float = _bounded(float, strict=True), _bounded(float, strict=False)


def folder(text: str) -> str:
    if not Path(text).expanduser().is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is not a folder")
    return text


# ----------------------------------------------------------------------------- shared options
def add_robot_args(p, *, positional: bool = False, default: str | None = None) -> None:
    """``--robot`` (and ``ROBOT`` with ``positional``), ``--urdf``, ``--package-dir``."""
    shown = f" (default: {default})" if default else ""
    if positional:
        p.add_argument("robot_positional", nargs="?", metavar="ROBOT",
                       help="registry name, example-robot-data name, URDF or TOML (same as "
                       "--robot)")
    p.add_argument("--robot", help="registry name or example-robot-data name" + shown)
    p.add_argument("--urdf", help="a URDF file path instead of --robot")
    p.add_argument("--package-dir", dest="package_dirs", action="append", metavar="DIR",
                   type=folder,
                   help="folder that holds the URDF's package:// meshes (repeatable)")
    p.add_argument("--fixed-base", action="store_const", const=True,
                   help="weld a floating-base robot (solo12, anymal, talos...) to the world; "
                   "refused without it")


def check_one_robot(args) -> None:
    """Refuse ``--robot NAME`` together with ``--urdf PATH`` (which one is meant?)."""
    if getattr(args, "robot", None) and getattr(args, "urdf", None):
        raise ConfigurationError(f"--robot {args.robot} and --urdf {args.urdf} both name the "
                                 "robot; give one of them")


def add_config(p, *, case: str) -> None:
    """``--config FILE``: a TOML experiment whose keys are the flags' names."""
    p.add_argument("--config", help=f"TOML experiment file ({case}): its keys are these flags' "
                   "names with _ for - (duration, noise_q, ...), flags win")


def add_seed(p, *, help: str = "seed of every random draw") -> None:
    p.add_argument("--seed", type=nonnegative_int, default=0, help=help)


#: what names a command's default results folder (results/<command>-<what>), and its default
DEFAULT_NAME = {"run": ("robot", "ur5"), "compare": ("robot", "ur5"),
                "attitude": ("reference", "tumble"), "pointing": ("reference", "tumble"),
                "pose": ("reference", "tumble"), "sweep": ("[sweep] name", "panda-robustness")}


def add_output_args(p, *, command: str, html: bool = True,
                    existing: str = "one that holds results is refused, unless --overwrite"):
    """``--out``, ``--json``, ``--html [FILE]``, ``--progress/--no-progress``."""
    what, example = DEFAULT_NAME.get(command, ("name", "NAME"))  # (a command not listed yet)
    g = p.add_argument_group("output")
    g.add_argument("--out", type=Path, metavar="FOLDER",
                   help=f"results folder (default: results/{command}-<{what}>, e.g. "
                   f"results/{command}-{example}); {existing}")
    g.add_argument("--overwrite", action="store_true",
                   help="replace the results an explicit --out holds (refused without it; a "
                   "default folder that holds results gets a numbered sibling instead)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    if html:
        g.add_argument("--html", nargs="?", const="", default=None, metavar="FILE",
                       help="also write a self-contained HTML replay to FILE (without FILE: "
                       "<out>/replay.html)")
    g.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: on when stderr is a terminal)")


def progress_enabled(args) -> bool:
    value = getattr(args, "progress", None)
    return sys.stderr.isatty() if value is None else bool(value)


# ----------------------------------------------------------------------------- the results folder
def write_results(args, *, name: str, summary: dict,
                  runs: Callable[[], Iterable[tuple[str, Any, dict]]],
                  plots: Callable[[Path, dict], list[str]],
                  write_replay: Callable[[list, Path], Any], columns,
                  replay_all: bool = True, keep: Callable[[Any], Any] = lambda ro: ro) -> int:
    """The one results folder of every command (layout: :mod:`manitrack.results`): ``--out``
    or ``results/<command>-<name>``, its summary ``summary`` with the command's name.

    Checks the destination (and an external ``--html FILE``) before ``runs()`` simulates, which
    yields each run's (label, rollout or the message of its refusal, extra summary fields); saves
    each run's ``<label>.npz`` and summary entry (its metrics, ``status`` ok / diverged /
    refused, ``file``, ``reason``, ``wall_time_s``, ``guaranteed`` and ``extra``); draws the
    plots and the ``--html`` replay (of the first run unless ``replay_all``) from what
    ``keep(rollout)`` keeps; commits summary.json and prints the table (or ``--json``).
    Returns 3 if a run diverged (its partial log saved like any other), else 0.
    """
    from manitrack.metrics import compute_metrics
    from manitrack.report import Forked
    from manitrack.results import ResultsWriter, check_writable_file, format_table, to_json

    command = args.command
    out = Path(args.out) if args.out else Path("results") / f"{command}-{name}"
    # --html FILE, bare --html (<out>/replay.html) or none
    external = bool(args.html) and Path(args.html) != out / "replay.html"
    if external:
        check_writable_file(Path(args.html))
    with (ResultsWriter(out, kind=command, overwrite=args.overwrite,
                        default=not args.out) as writer,  # claimed and locked
          Forked(lambda job: plots(*job) if job[1] else [],  # (before any thread)
                 fork=not getattr(args, "no_plot", False)) as drawing):
        if writer.dest != out:
            print(f"manitrack {command}: {out} holds results: writing {writer.dest}/",
                  file=sys.stderr)
            out = writer.dest
        html = None if args.html is None else Path(args.html) if external else out / "replay.html"
        entries, rollouts = [], {}
        for label, ro, extra in runs():
            if isinstance(ro, str):
                entries.append({"label": label, "status": "refused", "file": None,
                                "note": textwrap.shorten(ro.split(";")[0], 72, placeholder="..."),
                                "refused": ro, **extra})
                continue
            m = compute_metrics(ro)
            m.update(label=label, status="diverged" if ro.diverged else "ok",
                     file=writer.save_rollout(label, ro), reason=ro.meta.get("reason"),
                     wall_time_s=ro.meta.get("wall_time_s"),
                     guaranteed=ro.meta.get("theory_guarantees_convergence"), **extra)
            entries.append(m)
            rollouts[label] = keep(ro)
            del ro  # (not held while runs() simulates the next run)
        summary = {"command": command, **summary, "runs": entries, "plots": []}
        # the plots: drawn by the forked process while the replay is written here
        drawing.send((writer.tmp, {} if getattr(args, "no_plot", False) else rollouts))
        shown = list(rollouts.values())[: None if replay_all else 1]
        if html is not None and shown:
            summary["html"] = os.path.relpath(html, out) if external else "replay.html"
            write_replay(shown, html if external else writer.folder / "replay.html")
        summary["plots"] = drawing.result()
        summary = writer.commit(summary)
    if args.json:
        print(to_json(summary))
    else:
        print(format_table(summary["runs"], columns))
        print(f"\nresults: {out}/ (summary.json, one .npz per run, plots)")
        if html is not None and shown:
            note = "" if len(shown) == len(rollouts) else f"; shows {next(iter(rollouts))}"
            print(f"replay:  {html} ({html.stat().st_size / 1e6:.1f} MB, open it in any "
                  f"browser{note})")
    diverged = [e for e in summary["runs"] if e["status"] == "diverged"]
    for e in diverged:
        print(f"manitrack {command}: diverged: {e['label']}: {e['reason']}; partial log in "
              f"{out / e['file']}", file=sys.stderr)
    return 3 if diverged else 0
