"""The one CLI convention: options every sub-command shares, defined once.

Every command takes the same option for the same thing, with the same form:

* ``--robot NAME`` (``model`` also accepts it positionally), ``--urdf PATH``, ``--package-dir``;
* ``--out FOLDER`` (a results folder is written by default, under ``results/<command>-<name>``),
  ``--json`` (the summary as strict JSON on stdout), ``--html [FILE]`` (a static replay; without
  FILE it goes in the results folder);
* ``--progress / --no-progress`` (default: a progress bar when stderr is a terminal);
* ``--seed N`` (an integer >= 0), ``--duration T`` [s].

Help text is plain (no reStructuredText markup) and shows every default.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path


def plain(text: str | None) -> str | None:
    """Docstring text for a terminal: ``code`` -> code, :func:`x` -> x, 'Examples::' -> ':'."""
    if text is None:
        return None
    text = re.sub(r":(?:func|class|meth|mod|attr|data|exc):`~?([^`]+)`", r"\1", text)
    text = text.replace("``", "")
    return re.sub(r"::$", ":", text, flags=re.MULTILINE)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks, strips reST markup and appends every default."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain(text) or "")

    def _get_help_string(self, action: argparse.Action) -> str:
        text = plain(action.help) or ""
        if "default" in text or not action.option_strings:
            return text
        if action.default is None or action.default is False or action.default == [] or (
                action.default == argparse.SUPPRESS):
            return text
        return text + " (default: %(default)s)"


def add_command(sub, name: str, *, help: str, description: str | None = None):
    """A sub-command parser with the shared help style."""
    return sub.add_parser(name, help=help, description=description or help,
                          formatter_class=HelpFormatter)


# ----------------------------------------------------------------------------- value types
def nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    value = nonnegative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected an integer >= 1, got 0")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def floats(text: str) -> tuple[float, ...]:
    """'1,2,3' -> (1.0, 2.0, 3.0); one number is a scalar that broadcasts."""
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or comma-separated numbers, got {text!r}"
        ) from None


# ----------------------------------------------------------------------------- shared options
def add_robot_args(p, *, positional: bool = False, default: str | None = None) -> None:
    """``--robot`` (and ``ROBOT`` with ``positional``), ``--urdf``, ``--package-dir``."""
    shown = f" (default {default})" if default else ""
    if positional:
        p.add_argument("robot_positional", nargs="?", metavar="ROBOT",
                       help="registry name, example-robot-data name, URDF or TOML (same as "
                       "--robot)")
    p.add_argument("--robot", help="registry name or example-robot-data name" + shown)
    p.add_argument("--urdf", help="a URDF file path instead of --robot")
    p.add_argument("--package-dir", dest="package_dirs", action="append", metavar="DIR",
                   help="folder that holds the URDF's package:// meshes (repeatable)")
    p.add_argument("--fixed-base", action="store_const", const=True,
                   help="weld a floating-base robot (solo12, anymal, talos...) to the world; "
                   "refused without it")


def add_seed(p, *, help: str = "seed of every random draw", default: int | None = 0) -> None:
    text = help if default is not None else help + " (default 0)"
    p.add_argument("--seed", type=nonnegative_int, default=default, help=text)


def add_duration(p, *, default: float | None) -> None:
    text = "simulated time [s]" + (" (default 5)" if default is None else "")
    p.add_argument("--duration", type=positive_float, default=default, help=text)


def add_output_args(p, *, command: str, html: bool = True) -> None:
    """``--out``, ``--json``, ``--html [FILE]``, ``--progress/--no-progress``."""
    g = p.add_argument_group("output")
    g.add_argument("--out", type=Path, metavar="FOLDER",
                   help=f"results folder (default results/{command}-<name>); an existing "
                   "results folder is replaced whole")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    if html:
        g.add_argument("--html", nargs="?", const="", default=None, metavar="FILE",
                       help="also write a self-contained HTML replay to FILE (without FILE: "
                       "<out>/replay.html)")
    add_progress(g)


def add_progress(p) -> None:
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: on when stderr is a terminal)")


def progress_enabled(args) -> bool:
    value = getattr(args, "progress", None)
    return sys.stderr.isatty() if value is None else bool(value)


def results_folder(args, command: str, name: str) -> Path:
    """``--out`` or the default ``results/<command>-<name>``."""
    return Path(args.out) if getattr(args, "out", None) else Path("results") / f"{command}-{name}"


def html_target(args, folder: Path) -> Path | None:
    """Where ``--html`` writes: FILE, ``<folder>/replay.html`` (bare --html), or None."""
    value = getattr(args, "html", None)
    if value is None:
        return None
    return Path(value) if value else folder / "replay.html"
