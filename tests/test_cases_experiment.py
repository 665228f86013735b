"""Cases (issue 19): one frozen description per case gives its flags, TOML keys, checks and
sweep axes; every command takes --config; a sweep file's [base] names its case."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
from pathlib import Path

import pytest

from manitrack.cases import CASES
from manitrack.cli import build_parser, main
from manitrack.errors import ConfigurationError
from manitrack.experiment import flag
from manitrack.sweep.spec import load_sweep

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {"arm": "compare", "attitude": "attitude", "pointing": "pointing", "pose": "pose"}


def _options(command: str) -> dict[str, argparse.Action]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {s: a for a in action.choices[command]._actions for s in a.option_strings}


@pytest.mark.parametrize("case", CASES)
def test_each_field_is_one_flag_of_the_same_name(case):
    opts = _options(COMMANDS[case])
    assert "--config" in opts
    for f in dataclasses.fields(CASES[case].Experiment):
        if f.name in ("controllers", "gains", "check_limits"):
            continue  # arm: --controller(s), --gains LAW:..., TOML only
        name = "--package-dir" if f.name == "package_dirs" else flag(f.name)  # repeatable
        assert opts[name].dest == f.name, (case, f.name)


@pytest.mark.parametrize("case", CASES)
def test_a_wrong_value_is_refused_naming_key_and_flag(case):
    with pytest.raises(ConfigurationError, match=r"duration \(--duration\) must be a finite "
                       r"number > 0, got -1"):
        CASES[case].Experiment(duration=-1)


def test_curved_config_file_flags_win_and_unknown_keys_are_named(tmp_path, capsys):
    cfg = tmp_path / "att.toml"
    cfg.write_text('case = "attitude"\ninitial_error_deg = 30.0\nstiffness = 9.0\n'
                   "kd = [3.0, 3.0, 2.0]\nduration = 0.1\ndt_control = 0.01\n")
    assert main(["attitude", "--config", str(cfg), "--stiffness", "16", "--no-plot", "--json",
                 "--out", str(tmp_path / "o")]) == 0
    exp = json.loads(capsys.readouterr().out)["experiment"]
    assert exp["initial_error_deg"] == 30.0 and exp["kd"] == [3.0, 3.0, 2.0]
    assert exp["stiffness"] == 16.0  # the flag over the file
    cfg.write_text("stifness = 9.0\n")
    assert main(["attitude", "--config", str(cfg), "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert "unknown keys ['stifness']. Did you mean 'stiffness'?" in err
    cfg.write_text('case = "pose"\n')
    assert main(["attitude", "--config", str(cfg), "--out", str(tmp_path / "never")]) == 2
    assert "case is not 'attitude'" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_attitude_example_sweep_is_the_attitude_command_at_each_point(tmp_path, no_plots,
                                                                           capsys):
    spec = load_sweep(REPO / "examples" / "attitude_sweep.toml")
    assert spec.case == "attitude" and spec.laws == ("trace+tau_R",) and spec.n_runs == 12
    assert spec.axes == ["initial_error_deg", "stiffness"] and spec.units["stiffness"] == "N m/rad"
    out = tmp_path / "sweep"
    assert main(["sweep", str(REPO / "examples" / "attitude_sweep.toml"), "--out", str(out),
                 "--no-progress"]) == 0
    assert ": 12 runs (1 law), engine local" in capsys.readouterr().err
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 and {r["status"] for r in rows} == {"ok"}
    run = spec.runs()[4]  # 90 deg, stiffness 4
    direct = CASES["attitude"].run_experiment(run.experiment)["trace+tau_R"]
    from manitrack.metrics import compute_metrics

    # the same run on the same runner: equal to rounding in the CSV's decimal text (~1e-16)
    assert float(rows[4]["final_error_rad"]) == pytest.approx(
        compute_metrics(direct)["final_error_rad"], rel=1e-12)
    finals = {(float(r["initial_error_deg"]), float(r["stiffness"])): float(r["final_error_rad"])
              for r in rows}
    for angle in (30.0, 90.0, 150.0):  # stiffer gains track closer by the end of the run
        assert finals[angle, 16.0] < finals[angle, 4.0] < finals[angle, 1.0]


@pytest.mark.parametrize("body, words", [
    ('[base]\ncase = "atitude"\n', ["'atitude' is not a case", "Did you mean 'attitude'",
                                    "arm, attitude, pointing, pose"]),
    ('[base]\ncase = ["attitude"]\n', ["['attitude'] is not a case", "arm, attitude"]),
    ('[base]\ncase = "attitude"\ncompare = true\n', ["compare = true", "[grid]"]),
    ('[base]\ncase = "pose"\n[grid]\nomega_n = [1.0]\n', ["unknown key 'omega_n'"]),
    ('[base]\ncase = "pointing"\n[grid]\ninitial_error_deg = [90.0, 180.0]\n',
     ["run 1", "q(0) = -r(0)"]),
])
def test_bad_case_sweeps_are_refused_before_any_run(tmp_path, body, words):
    path = tmp_path / "s.toml"
    path.write_text(body)
    with pytest.raises(ConfigurationError) as exc:
        load_sweep(path)
    for word in words:
        assert word in str(exc.value), str(exc.value)


def test_a_pose_sweep_runs_each_error_function_as_its_law(tmp_path, no_plots):
    path = tmp_path / "pose.toml"
    path.write_text('[base]\ncase = "pose"\nduration = 0.2\ndt_control = 0.01\n'
                    '[grid]\nerror = ["trace", "log"]\nmass = [1.0, 3.0]\n')
    spec = load_sweep(path)
    assert spec.laws == ("trace+tau_RxId", "log+tau_R") and spec.axes == ["mass"]
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    with open(tmp_path / "out" / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["law"] for r in rows] == ["trace+tau_RxId"] * 2 + ["log+tau_R"] * 2
    assert {r["status"] for r in rows} == {"ok"}
