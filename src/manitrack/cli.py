"""The ``manitrack`` command line.

Each sub-command lives in a module under :mod:`manitrack.commands` (``run`` beside ``compare``)
that exposes ``register(subparsers)``, which adds its parsers and sets ``func(args) -> int``.
Options shared by the commands are defined once in :mod:`manitrack.commands._common`.

Exit codes: 0 success, 2 bad input (one line naming the problem and the fix), 3 a run diverged
(its partial log is saved), 130 Ctrl-C, 143 SIGTERM (one line; a results folder being written is
discarded whole), 141 when stdout is closed early (``manitrack model ur5 | head``).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import os
import signal
import sys
import threading
import warnings

from manitrack import __version__
from manitrack.commands._common import HelpFormatter
from manitrack.errors import DivergenceError, ManitrackError

#: the modules of manitrack.commands, in the order ``manitrack --help`` lists their commands
#: (compare: run and compare; curved: attitude, pointing and pose)
COMMAND_MODULES = ("model", "compare", "replay", "curved", "sweep", "identify")


class Terminated(BaseException):
    """Raised in the main thread on SIGTERM, so that cleanup (``with`` blocks) runs."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="manitrack",
        description="Trajectory tracking for fully actuated mechanical systems (Bullo 1996) "
        "on Pinocchio models, validated on MuJoCo.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"manitrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"manitrack.commands.{name}").register(sub)
    return parser


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.unsaved = "this run was not saved"  # what an interrupt loses (a command may say more)
    name = f"manitrack {args.command}"
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    # a warning reads as the command's own line ("manitrack run: warning: unstable at ..."), not
    # as Python's (the source file's path, line number and code line)
    formatwarning = warnings.formatwarning
    warnings.formatwarning = lambda message, *_, **__: f"{name}: warning: {message}\n"
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return code
    except ManitrackError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:
        print(f"{name}: diverged: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"{name}: interrupted (Ctrl-C); {args.unsaved}", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{name}: terminated (SIGTERM); {args.unsaved}", file=sys.stderr)
        return 143
    except BrokenPipeError:
        # the reader went away (e.g. '| head'): stop quietly; point stdout at /dev/null so the
        # interpreter's final flush does not complain
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 141
    finally:
        warnings.formatwarning = formatwarning
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def run() -> None:
    """The program (the ``manitrack`` script, ``python -m manitrack.cli``): :func:`main`, then
    exit without the interpreter's last garbage collections over every module a command loaded
    (``gc.freeze``: about 0.2 s of a command's exit with numpy, scipy, MuJoCo, Pinocchio and
    matplotlib loaded); exit handlers still run and files are closed by their ``with`` blocks."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
