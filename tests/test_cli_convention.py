"""One CLI convention (issue 12): shared options, help, --version, pipes, signals, validation."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from manitrack.cases.arm import Experiment, load_experiment_file, prepare
from manitrack.cli import build_parser, main
from manitrack.results import load_summary
from manitrack.rollout import Rollout

pytestmark = pytest.mark.usefixtures("no_plots")  # no assertion here is about plots
REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "manitrack.cli"]
ENV = {**os.environ, "PYTHONPATH": str(REPO / "src")}
#: the CLI in a subprocess with no_plots' patch (its PNGs are two thirds of a short compare's
#: time), for process tests whose assertions are not about plots
CLI_NO_PLOTS = [sys.executable, "-c",
                "import sys, manitrack.report as r, manitrack.cli"
                "\nr.plot_results = lambda folder, rollouts, more=None: []"
                "\nsys.exit(manitrack.cli.main(sys.argv[1:]))"]


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


# ----------------------------------------------------------------------------- help, version
def test_help_is_plain_text_and_shows_every_default():
    for name, sub in _subcommands().items():
        text = sub.format_help()
        for markup in ("``", ":func:", ":class:", "Examples::"):
            assert markup not in text, (name, markup)
        formatter = sub._get_formatter()
        for action in sub._actions:
            if not action.option_strings or action.nargs == 0 or action.dest == "help":
                continue  # positional arguments and switches have no default to show
            shown = formatter._get_help_string(action)
            assert action.help and action.help.strip(), (name, action.option_strings)
            assert "(default " not in action.help, (name, action.option_strings)  # "default: "
            if action.default is not None or (
                    name in ("run", "compare")
                    and action.dest not in ("config", "urdf", "package_dirs", "html")):
                # run / compare flags default to None so a --config file shows through: their
                # help states the Experiment default in words
                assert "default" in shown, (name, action.option_strings, shown)


def test_every_commands_help_prints_and_names_its_real_default_folder():
    """``manitrack <cmd> --help`` exits 0 for every command (one process), and the --out help
    names the folder the command writes by default (issue 19: no ``results/ur5-compare``)."""
    from manitrack.cases import CASES
    from manitrack.sweep.spec import load_sweep

    names = list(_subcommands())
    code = ("import contextlib, io, sys, manitrack.cli\nfor name in sys.argv[1:]:\n"
            "    out = io.StringIO()\n    with contextlib.redirect_stdout(out):\n"
            "        try:\n            manitrack.cli.main([name, '--help'])\n"
            "        except SystemExit as exc:\n            assert exc.code == 0, name\n"
            "    print(name, len(out.getvalue()))\n")
    proc = subprocess.run([sys.executable, "-c", code, *names], capture_output=True, text=True,
                          timeout=300, env=ENV)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert [line.split()[0] for line in proc.stdout.splitlines()] == names
    defaults = {"run": Experiment().robot, "compare": Experiment().robot,
                "sweep": load_sweep(REPO / "examples" / "robustness_sweep.toml").name,
                **{c: CASES[c].Experiment().reference for c in ("attitude", "pointing", "pose")}}
    subs = _subcommands()
    for command, name in defaults.items():
        out = next(a for a in subs[command]._actions if "--out" in a.option_strings)
        assert f"results/{command}-{name})" in out.help, (command, out.help)


def test_help_prose_is_wrapped_to_the_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")  # argparse wraps to COLUMNS - 2
    for name, sub in _subcommands().items():
        for line in sub.format_help().splitlines():
            # indented lines are examples (kept as written) and option help (wrapped by argparse)
            assert line.startswith(" ") or len(line) <= 78, (name, line)


def test_values_that_start_with_a_minus_are_values():
    parser = build_parser()
    assert parser.parse_args(["attitude", "--axis", "-1,0,0"]).axis == (-1.0, 0.0, 0.0)
    assert parser.parse_args(["pose", "--com", "-0.1,0,0"]).com == (-0.1, 0.0, 0.0)
    args = parser.parse_args(["run", "--initial-velocity", "-1e-3", "--initial-error",
                              "-0.05,0,0,0,0,0.05"])
    assert args.initial_velocity == (-1e-3,)
    assert args.initial_error == (-0.05, 0, 0, 0, 0, 0.05)
    with pytest.raises(SystemExit):  # an unknown option is still one
        parser.parse_args(["run", "-x"])


@pytest.mark.parametrize("argv, message", [
    (["sweep", "s.toml", "--workers", "0"], "expected an integer > 0, got 0"),
    (["compare", "--package-dir", "/no/such/folder"], "'/no/such/folder' is not a folder"),
])
def test_flag_values_are_checked_by_the_parser(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_version(capsys):
    import manitrack

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"manitrack {manitrack.__version__}"


def test_the_program_exits_without_the_last_collections(monkeypatch):
    """The script runs main() and freezes the heap before exiting with its code, so that the
    interpreter's exit skips collecting every loaded module's objects (about 0.2 s a command)."""
    import gc

    import tomllib

    from manitrack import cli

    calls = []
    monkeypatch.setattr(cli, "main", lambda: calls.append("main") or 3)
    monkeypatch.setattr(gc, "freeze", lambda: calls.append("freeze"))
    with pytest.raises(SystemExit) as stop:
        cli.run()
    assert calls == ["main", "freeze"] and stop.value.code == 3
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["manitrack"] == "manitrack.cli:run"


def test_shared_options_have_one_form_everywhere():
    subs = _subcommands()
    for name in ("run", "compare", "attitude", "pointing", "pose", "sweep"):
        opts = {s: a for a in subs[name]._actions for s in a.option_strings}
        for flag in ("--out", "--json", "--progress", "--no-progress") + (
                () if name == "sweep" else ("--html", "--seed", "--duration", "--dt-control")):
            assert flag in opts, (name, flag)
        assert name == "sweep" or opts["--html"].nargs == "?", name  # --html [FILE] everywhere
        assert opts["--progress"].default is None, name  # None: on iff stderr is a terminal
    for name in ("model", "run", "compare", "replay"):
        assert "--robot" in {s for a in subs[name]._actions for s in a.option_strings}, name
    assert subs["model"].parse_args(["--robot", "ur5"]).robot == "ur5"
    assert subs["model"].parse_args(["ur5"]).robot_positional == "ur5"


def test_model_accepts_robot_both_ways_and_a_closed_pipe_ends_quietly():
    # the reader exits at once (true), so the report is written into a closed pipe
    proc = subprocess.run(["bash", "-c", "set -o pipefail; \"$@\" | true", "_", *CLI,
                           "model", "--robot", "ur5", "--samples", "3"],
                          capture_output=True, text=True, timeout=120, env=ENV)
    assert proc.stderr == "", proc.stderr
    assert proc.returncode == 141  # 128 + SIGPIPE, like any Unix tool cut short by head
    both = subprocess.run([*CLI, "model", "ur5", "--robot", "ur3", "--samples", "3"],
                          capture_output=True, text=True, timeout=120, env=ENV)
    assert both.returncode == 2 and "two robots given" in both.stderr


# ----------------------------------------------------------------------------- results folders
def _compare(out: Path, *extra: str, cli: list[str] = CLI) -> list[str]:
    return [*cli, "compare", "--robot", "ur5", "--plant", "pinocchio", "--out", str(out),
            "--no-progress", *extra]


def test_two_concurrent_runs_into_one_folder_never_mix(tmp_path):
    out = tmp_path / "res"
    procs = [subprocess.Popen(_compare(out, "--duration", "0.5", "--controllers", laws,
                                       cli=CLI_NO_PLOTS),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
             for laws in ("augmented-pd", "computed-torque,pd-gravity")]
    codes = sorted(p.wait(timeout=300) for p in procs)
    errors = [p.stderr.read().decode() for p in procs]
    # the second is refused (rc 2): the folder is locked, or holds the first one's results
    assert codes == [0, 2], errors
    assert any("being written by another command" in e or "pass --overwrite" in e
               for e in errors), errors
    summary = load_summary(out)
    files = sorted(run["file"] for run in summary["runs"])
    assert files in (["augmented-pd.npz"], ["computed-torque.npz", "pd-gravity.npz"])
    assert sorted(p.name for p in out.glob("*.npz")) == files  # one run's logs, whole
    for run in summary["runs"]:
        assert Rollout.load(out / run["file"]).meta["controller"] == run["controller"]
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # no temporary folder left


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "terminated")])
def test_a_signal_stops_cleanly_and_leaves_the_previous_results(tmp_path, sig, code, word):
    out = tmp_path / "res"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"format": "manitrack.results/1",
                                                  "runs": []}))
    before = (out / "summary.json").read_text()
    # SIGINT as a terminal's Ctrl-C finds it: a suite started in the background of a
    # non-interactive shell (nohup, `cmd &`) ignores SIGINT, and its children inherit that
    proc = subprocess.Popen(_compare(out, "--duration", "300", "--controllers",
                                     "computed-torque", "--overwrite"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".res.*.partial")):  # simulating into the temporary folder
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == f"manitrack compare: {word} " + (
        "(Ctrl-C)" if sig == signal.SIGINT else "(SIGTERM)") + "; this run was not saved"
    assert (out / "summary.json").read_text() == before  # the previous folder, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # temporary folder removed


def test_an_interrupted_sweep_says_how_to_finish_it(tmp_path, capsys, monkeypatch):
    import manitrack.sweep.run

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(manitrack.sweep.run, "run_sweep", interrupted)
    path = tmp_path / "s.toml"
    path.write_text('[base]\nrobot = "ur5"\n[grid]\npayload = [0.0, 1.0]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]  # not "this run was not saved"
    assert last == (f"manitrack sweep: interrupted (Ctrl-C); the chunks done are kept in {out}/: "
                    f"finish them with manitrack sweep {path} --out {out} --resume")


def test_out_and_html_are_checked_before_simulating(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    start = time.perf_counter()
    assert main(["compare", "--duration", "300", "--out", str(blocker / "res"),
                 "--no-progress"]) == 2
    assert "not a writable folder" in capsys.readouterr().err
    assert main(["compare", "--duration", "300", "--out", str(tmp_path / "ok"),
                 "--html", str(tmp_path / "replay.txt"), "--no-progress"]) == 2
    assert "must end in .html" in capsys.readouterr().err
    assert time.perf_counter() - start < 60  # 3 x 300 s at 1 kHz was not simulated
    assert not (tmp_path / "ok").exists()


def test_replay_refuses_a_half_written_folder(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["run", "--duration", "0.2", "--out", str(out), "--no-progress", "--json"]) == 0
    capsys.readouterr()
    (out / "summary.json").unlink()  # what an interrupted 0.1.0 run left: logs, no summary
    assert main(["replay", str(out), "--html", str(tmp_path / "r.html")]) == 2
    assert "no summary.json" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()


def test_a_urdf_run_replays_from_anywhere(tmp_path, write_urdf, two_link_urdf, capsys,
                                         monkeypatch):
    urdf = write_urdf(two_link_urdf)
    out = tmp_path / "results" / "two"
    assert main(["run", "--urdf", str(urdf), "--duration", "0.3", "--out", str(out),
                 "--no-progress", "--json"]) == 0
    capsys.readouterr()
    text = (out / "summary.json").read_text() + json.dumps(
        Rollout.load(next(out.glob("*.npz"))).meta)
    assert str(tmp_path) not in text  # the URDF is named relative to the folder
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["replay", str(out), "--html"]) == 0
    assert (out / "replay.html").stat().st_size > 10_000


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("toml, command, message", [
    ('saturate = "false"', "compare", r"saturate \(--saturate\) must be true or false"),
    ('delay = "no"', "compare", r"delay \(--delay\) must be true or false"),
    ("seed = 1.7", "compare", r"seed \(--seed\) must be an integer >= 0"),
    ("seed = -5", "compare", r"seed \(--seed\) must be an integer >= 0"),
    ("trajectory_params = [1, 2]", "compare", "trajectory_params .* must be a table"),
    ('[trajectory_params]\namplitude = "big"', "compare",
     "trajectory_params.amplitude must be a number"),
    ("[trajectory_params]\nbogus = 1", "compare", r"unknown parameters \['bogus'\]"),
    ("payload_kg = 1.0", "compare", "'payload_kg' is now payload"),
    ("plant_urdf_dynamics = true", "compare",
     "'plant_urdf_dynamics' is now plant_damping and plant_friction"),
    ('controllers = ["pd-gravity"]', "run", "runs one law: use controller"),
    ('controller = "pd-gravity"', "compare", "reads a list: use controllers"),
    ("kp = [100, 0]", "compare", r"kp \(--kp\) must be a number or a list"),
    ("omega_n = 20.0\nkp = 5\nkd = 1\ncontrollers = ['pd-gravity']", "compare",
     "not both"),
    ("kp = 5\nkd = 1", "compare", "mix both.*--gains"),
    ("nonsense = 1", "compare", r"unknown keys \['nonsense'\]"),
    ("durration = 1", "compare", r"unknown keys \['durration'\]. Did you mean 'duration'\?"),
])
def test_wrong_toml_is_refused_naming_the_key(tmp_path, toml, command, message):
    import re

    cfg = tmp_path / "exp.toml"
    cfg.write_text(toml + "\n")
    with pytest.raises(ValueError) as exc:
        Experiment(**load_experiment_file(cfg, command))
    assert re.search(message, str(exc.value)), str(exc.value)


@pytest.mark.parametrize("argv, message", [
    (["--seed", "-5"], r"seed \(--seed\) must be an integer >= 0"),
    (["--kp", "100", "--kd", "20", "--omega-n", "30", "--controllers", "augmented-pd"],
     "not both"),
    (["--kp", "100", "--kd", "20"], "mix both"),
    (["--gains", "augmented-pd:kp=100"], "LAW:kp=VALUES:kd=VALUES"),
    (["--gains", "pd-gravity:kp=100:kd=20", "--controllers", "augmented-pd"],
     "not among the controllers"),
    (["--initial-error", "0.1,0.1"], "initial_error has 2 entries, expected 6"),
    (["--trajectory-params", '{"amplitude": "big"}'], "trajectory_params.amplitude"),
    (["--controllers", "computd-torque"], "Did you mean 'computed-torque'"),
    (["--adapt-frame", "tool0"], "needs adapt = payload"),  # it was ignored
    (["--controllers", "pd-gravity,pd-gravity"], "name a law twice"),  # it ran once
    (["--duration", "0.01", "--log-every", "20"], "shorter than one logged step"),  # after the
    (["--duration", "0.0004"], "shorter than one logged step"),  # run: "needs 2 time samples"
    # one control period past the run's end (it ran 1.5 ms for a 1 ms run)
    (["--duration", "0.001", "--dt-control", "0.0015"], "shorter than one logged step"),
    (["--dt-control", "0.001", "--dt-plant", "0.002"], "make the plant step 0.001 s or"),
    (["--robot", "panda", "--urdf", "arm.urdf"], "both name the robot; give one"),
])
def test_wrong_flags_are_refused_before_any_work(tmp_path, capsys, argv, message):
    import re

    out = tmp_path / "never"
    assert main(["compare", "--duration", "1", "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "Traceback" not in err and not out.exists()


def test_a_config_files_paths_are_read_from_its_folder(tmp_path, monkeypatch):
    folder = tmp_path / "experiments"
    (folder / "meshes").mkdir(parents=True)
    for name in ("arm.urdf", "path.csv"):
        (folder / name).write_text("")
    cfg = folder / "exp.toml"
    cfg.write_text('urdf = "arm.urdf"\npackage_dirs = ["meshes", "elsewhere"]\n'
                   '[trajectory_params]\npath = "path.csv"\n')
    monkeypatch.chdir(tmp_path)  # not the file's folder
    values = load_experiment_file("experiments/exp.toml")
    assert values["urdf"] == str(Path("experiments") / "arm.urdf")
    assert values["package_dirs"] == (str(Path("experiments") / "meshes"), "elsewhere")
    assert values["trajectory_params"]["path"] == str(Path("experiments") / "path.csv")
    cfg.write_text('robot = "ur5"\n')  # a name stays a name
    assert load_experiment_file(cfg)["robot"] == "ur5"


def test_every_experiment_field_is_described():
    """Each field of each case carries the metadata its flag, TOML key and check come from."""
    import dataclasses

    from manitrack.cases import CASES
    from manitrack.experiment import KINDS, meta_of

    for case in CASES.values():
        for f in dataclasses.fields(case.Experiment):
            meta = meta_of(f)  # its kind is its type's unless given; "custom" has its own check
            assert meta["kind"] in KINDS or meta["check"] is not None, (case.__name__, f.name)
            assert not meta["flag"] or meta["help"], (case.__name__, f.name)


def test_a_scalar_gain_broadcasts_and_each_law_takes_its_own_gains(tmp_path):
    cfg = tmp_path / "exp.toml"
    cfg.write_text('controllers = ["augmented-pd", "computed-torque"]\nduration = 1.0\n'
                   '[gains.augmented-pd]\nkp = 100\nkd = [20, 20, 20, 5, 5, 5]\n'
                   '[gains.computed-torque]\nkp = 400\nkd = 40\n')
    setup = prepare(Experiment(**load_experiment_file(cfg)))
    ap, ct = setup.gains["augmented-pd"], setup.gains["computed-torque"]
    assert ap.units == "torque" and ct.units == "acceleration"
    assert np.allclose(np.diag(ap.kp), 100.0) and np.allclose(np.diag(ap.kd), [20] * 3 + [5] * 3)
    assert np.allclose(ct.kp, 400.0 * np.eye(6)) and np.allclose(ct.kd, 40.0 * np.eye(6))
    one = prepare(Experiment(controllers=("pd-gravity",), kp=(50.0,), kd=(5.0,), duration=1.0))
    assert np.allclose(one.gains["pd-gravity"].kp, 50.0 * np.eye(6))


def test_the_initial_state_can_be_given_fully():
    e0 = (0.01, -0.02, 0.03, 0.0, 0.0, 0.05)
    qd0 = (0.1, 0.0, 0.0, 0.0, -0.2, 0.0)
    setup = prepare(Experiment(initial_error=e0, initial_velocity=qd0, duration=1.0))
    r0 = setup.reference.sample(np.array([0.0]))
    assert np.allclose(setup.robot.difference(r0.r[0], setup.q0), e0)
    assert np.allclose(setup.v0, qd0)
    default = prepare(Experiment(duration=1.0))
    assert np.allclose(default.v0, r0.r_dot[0])  # qdot(0) = r_dot(0) unless given
    assert np.isclose(np.linalg.norm(default.robot.difference(r0.r[0], default.q0)), 0.05)


def test_kp_flag_scalar_broadcasts_on_an_arm(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--controller", "computed-torque", "--kp", "400", "--kd", "40",
                 "--duration", "0.2", "--out", str(out), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["experiment"]["kp"] == [400.0]
    assert summary["runs"][0]["diverged"] is False


def test_a_switch_flag_turns_off_what_the_config_turns_on(tmp_path, capsys):
    cfg = tmp_path / "exp.toml"
    cfg.write_text('controller = "computed-torque"\nsaturate = true\ndelay = true\n'
                   "duration = 0.2\n")
    assert main(["run", "--config", str(cfg), "--no-saturate", "--out", str(tmp_path / "o"),
                 "--no-progress", "--json"]) == 0
    experiment = json.loads(capsys.readouterr().out)["experiment"]
    assert experiment["saturate"] is False and experiment["delay"] is True
