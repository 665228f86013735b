"""``manitrack run``: one experiment (one controller)."""

from __future__ import annotations

from manitrack.commands._common import add_command
from manitrack.commands._experiment_args import add_experiment_args, experiment_from_args
from manitrack.controllers.joint import CONTROLLERS


def register(sub) -> None:
    p = add_command(
        sub, "run",
        help="run one tracking experiment",
        description="Run one controller on a robot along a reference; print its metrics and "
        "write a results folder (log .npz, summary.json, plots).",
    )
    p.add_argument("--controller", choices=list(CONTROLLERS),
                   help="the law (default augmented-pd, or the config file's controller)")
    add_experiment_args(p, command="run")
    p.set_defaults(func=main)


def main(args) -> int:
    from manitrack.commands.compare import execute

    controllers = (args.controller,) if args.controller else None
    exp = experiment_from_args(args, controllers=controllers, command="run",
                               default_controllers=("augmented-pd",))
    return execute(exp, args, command="run")
