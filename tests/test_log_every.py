"""--log-every: long runs log every N-th control step; the simulation itself is unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest

from manitrack.cli import main
from manitrack.errors import ConfigurationError
from manitrack.experiment import Experiment, load_experiment_file, run_experiment
from manitrack.rollout import Rollout

pytestmark = pytest.mark.usefixtures("no_plots")  # no assertion here is about plots


def test_log_every_keeps_every_nth_row_of_the_same_run():
    base = dict(robot="ur5", controllers=("computed-torque",), duration=0.5)
    full = run_experiment(Experiment(**base))["computed-torque"]
    thin = run_experiment(Experiment(**base, log_every=10))["computed-torque"]
    assert len(full) == 501 and len(thin) == 51
    np.testing.assert_allclose(np.diff(thin.t), 0.01, rtol=1e-9)
    # logging only: the rows kept are the full run's rows, to rounding (same ops, same order)
    np.testing.assert_allclose(thin.q, full.q[::10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(thin.torque, full.torque[::10], rtol=0, atol=1e-9)
    assert thin.meta["log_every"] == 10


@pytest.mark.parametrize("toml, message", [
    ("log_every = 0", "log_every"),
    ("log_every = 2.5", "log_every"),
])
def test_bad_log_every_in_toml_is_refused_naming_the_key(tmp_path, toml, message):
    cfg = tmp_path / "exp.toml"
    cfg.write_text(toml + "\n")
    with pytest.raises(ConfigurationError, match=message):
        Experiment(**load_experiment_file(cfg, "compare"))


def test_attitude_log_every_flag(tmp_path, capsys):
    out = tmp_path / "att"
    assert main(["attitude", "--duration", "0.2", "--log-every", "20", "--out", str(out),
                 "--no-progress", "--no-plot", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    (run,) = summary["runs"]
    ro = Rollout.load(out / run["file"])
    assert len(ro) == 11  # 200 control steps logged every 20th, both ends included
    with pytest.raises(SystemExit) as exc:  # argparse refuses it before any work
        main(["attitude", "--log-every", "0", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "--log-every" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_compare_log_every_flag(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--robot", "ur5", "--controllers", "computed-torque",
                 "--duration", "0.2", "--log-every", "5", "--out", str(out), "--no-progress",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    (run,) = summary["runs"]
    assert len(Rollout.load(out / run["file"])) == 41  # 200 steps, every 5th, both ends
