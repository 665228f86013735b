"""``manitrack attitude`` and ``manitrack pointing``: results folder, JSON, errors, replay."""

import json
import subprocess
import sys

import numpy as np
import pytest

from manitrack.cli import main
from manitrack.rollout import Rollout

SUMMARY_KEYS = {"rms_error_rad", "final_error_rad", "exp_rate_per_s", "diverged", "label",
                "status", "file"}


def test_attitude_run_writes_the_results_folder(tmp_path, capsys):
    out = tmp_path / "att"
    rc = main(["attitude", "--error", "trace", "--kp", "1.5,2,2.5", "--transport", "R",
               "--initial-error-deg", "170", "--seed", "3", "--duration", "10", "--dt", "0.01",
               "--out", str(out), "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed == summary and summary["command"] == "attitude"
    (run,) = summary["runs"]  # the same schema as compare: one entry per run
    assert SUMMARY_KEYS <= run.keys() and run["label"] == "trace+tau_R"
    assert run["diverged"] is False and run["exp_rate_per_s"] > 0
    ro = Rollout.load(out / run["file"])
    assert ro.meta["kind"] == "attitude" and ro.q.shape == (len(ro), 3, 3)
    assert ro.error[0] == pytest.approx(np.radians(170), rel=1e-9)
    assert run["last_error_rad"] == pytest.approx(ro.error[-1])
    for png in ("error.png", "phi.png", "torque.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_attitude_writes_its_folder_by_default(tmp_path, monkeypatch, capsys):
    import os

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(os, "fork", lambda: pytest.fail("--no-plot forked a plotting process"))
    assert main(["attitude", "--duration", "0.2", "--no-plot", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    folder = tmp_path / "results" / "attitude-tumble"
    assert json.loads((folder / "summary.json").read_text()) == summary
    assert (folder / summary["runs"][0]["file"]).is_file()


def test_attitude_on_mujoco_matches_numpy_through_the_cli(tmp_path, capsys):
    res = []
    for plant in ("numpy", "mujoco"):
        assert main(["attitude", "--plant", plant, "--duration", "2", "--dt", "0.01", "--json",
                     "--no-plot", "--out", str(tmp_path / plant)]) == 0
        res.append(json.loads(capsys.readouterr().out)["runs"][0])
    # both plants are 4th-order integrators of the same ODE: the metrics agree to rounding
    assert res[0]["final_error_rad"] == pytest.approx(res[1]["final_error_rad"], rel=1e-6)


def test_attitude_compare_prints_a_table_and_one_plot(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["attitude", "--compare", "--initial-error-deg", "60", "--duration", "2",
                 "--dt", "0.02", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    rows = [ln for ln in table.splitlines() if "+tau_" in ln and not ln.startswith("replay")]
    assert len(rows) == 12  # 6 error functions x 2 transport maps, in the one table style
    assert not any(ln.startswith("|") for ln in table.splitlines())  # not Markdown
    # 60 deg is outside the vector-quaternion domain (45 deg): refused, not run
    assert all(r.split()[1] == "refused" for r in rows if r.startswith("vector_quaternion"))
    assert all(r.split()[1] == "ok" for r in rows if r.startswith("trace"))
    summary = json.loads((out / "summary.json").read_text())
    runs = {r["label"]: r for r in summary["runs"]}
    assert len(runs) == 12 and runs["vector_quaternion+tau_L"]["status"] == "refused"
    assert runs["vector_quaternion+tau_L"]["file"] is None
    assert (out / "error.png").exists()
    assert sorted(p.name for p in out.glob("*.npz")) == sorted(
        r["file"] for r in runs.values() if r["file"])
    assert Rollout.load(out / runs["gibbs+tau_R"]["file"]).meta["transport"] == "tau_R"


def test_bad_input_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "never"
    rc = main(["attitude", "--transport", "L", "--kp", "1,2,3", "--out", str(out)])
    assert rc == 2 and "(A6)" in capsys.readouterr().err and not out.exists()
    rc = main(["attitude", "--error", "quaternion", "--initial-error-deg", "120", "--out",
               str(out)])
    assert rc == 2 and "outside the domain" in capsys.readouterr().err and not out.exists()
    rc = main(["attitude", "--inertia", "1,1,5", "--out", str(out)])
    assert rc == 2 and "triangle" in capsys.readouterr().err and not out.exists()
    rc = main(["pointing", "--initial-error-deg", "180", "--out", str(out)])
    assert rc == 2 and "q(0) = -r(0)" in capsys.readouterr().err and not out.exists()
    rc = main(["attitude", "--duration", "0.001", "--dt", "0.0015", "--out", str(out)])
    assert rc == 2 and "shorter than one logged step" in capsys.readouterr().err
    rc = main(["attitude", "--speed", "-1", "--out", str(out)])
    assert rc == 2 and "speed (--speed)" in capsys.readouterr().err and not out.exists()


def test_a_diverging_run_stops_says_why_and_keeps_its_log(tmp_path, capsys):
    out = tmp_path / "div"
    # Kd dt / I far above 2: the sampled loop is unstable
    rc = main(["attitude", "--stiffness", "400", "--kd", "300", "--dt", "0.05", "--duration",
               "5", "--out", str(out)])
    assert rc == 3 and "exceeds speed_bound" in capsys.readouterr().err
    (run,) = json.loads((out / "summary.json").read_text())["runs"]
    assert run["diverged"] is True and run["status"] == "diverged"
    ro = Rollout.load(out / run["file"])
    assert ro.diverged and 1 < len(ro) < 100


def test_pointing_run_reports_lemma2_and_converges(tmp_path, capsys):
    out = tmp_path / "pt"
    rc = main(["pointing", "--initial-error-deg", "150", "--initial-rate-error", "0.5,0,0.2",
               "--duration", "6", "--dt", "0.01", "--out", str(out), "--json"])
    cap = capsys.readouterr()
    assert rc == 0 and "Lemma 2 gain condition" in cap.err
    (run,) = json.loads(cap.out)["runs"]
    assert SUMMARY_KEYS <= run.keys() and run["lemma2_satisfied"] is True
    assert run["final_error_rad"] < 0.05
    assert Rollout.load(out / run["file"]).meta["kind"] == "pointing"


def test_pointing_compare_runs_each_cross_term_and_gain(tmp_path, capsys):
    out = tmp_path / "ptc"
    assert main(["pointing", "--compare", "--kp", "2,8", "--initial-error-deg", "120",
                 "--duration", "1", "--dt", "0.01", "--no-plot", "--out", str(out),
                 "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [r["label"] for r in runs] == ["kp=2+paper", "kp=2+covariant", "kp=8+paper",
                                          "kp=8+covariant"]
    for r in runs:
        assert Rollout.load(out / r["file"]).meta["kind"] == "pointing"
    # the stiffer loop is closer to the reference after 1 s, whatever the cross term
    assert runs[2]["final_error_rad"] < runs[0]["final_error_rad"]
    assert runs[3]["final_error_rad"] < runs[1]["final_error_rad"]


def test_html_replay_is_written(tmp_path, capsys):
    html = tmp_path / "att.html"
    assert main(["attitude", "--duration", "1", "--dt", "0.02", "--html", str(html),
                 "--json", "--out", str(tmp_path / "att")]) == 0
    summary = json.loads(capsys.readouterr().out)  # meshcat's banner does not pollute --json
    assert summary["html"] == "../att.html"  # relative to the folder: no machine path is kept
    text = html.read_text()
    assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:2000].lower()
    assert len(text) > 10000


def test_the_console_entry_point_lists_both_commands():
    res = subprocess.run([sys.executable, "-m", "manitrack.cli", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0 and "attitude" in res.stdout and "pointing" in res.stdout


def test_curved_public_names_resolve():
    import manitrack

    for name in ["AttitudeController", "PointingController", "TraceError", "ScaledAngleError",
                 "TauL", "TauR", "HalfSquaredDistance", "SphereTransport", "simulate", "SO3",
                 "S2", "NumpyRigidBody", "MujocoSphere", "lemma2_condition"]:
        assert name in manitrack.__all__ and getattr(manitrack, name) is not None


def test_replay_of_a_saved_pointing_run(tmp_path, capsys):
    out = tmp_path / "pt"
    assert main(["pointing", "--duration", "1", "--dt", "0.02", "--no-plot", "--out",
                 str(out)]) == 0
    assert main(["pointing", "--duration", "1", "--dt", "0.02", "--no-plot", "--out",
                 str(out), "--html", "--overwrite"]) == 0  # bare --html: in the folder
    assert (out / "replay.html").stat().st_size > 10000
    assert json.loads((out / "summary.json").read_text())["html"] == "replay.html"


def test_manitrack_replay_handles_attitude_and_pointing_results(tmp_path, capsys):
    """One replay command for every kind of run: arm, attitude and pointing."""
    from manitrack.cli import main

    for kind, extra in (("attitude", ["--error", "exponential", "--transport", "R"]),
                        ("pointing", [])):
        out = tmp_path / kind
        assert main([kind, *extra, "--initial-error-deg", "60", "--duration", "0.5",
                     "--out", str(out), "--no-plot"]) == 0
        html = tmp_path / f"{kind}.html"
        assert main(["replay", str(out), "--html", str(html)]) == 0
        text = html.read_text()
        assert text.lstrip().lower().startswith("<!doctype html") or "<html" in text[:500]
        assert len(text) > 100_000  # the viewer script and the animation are inside
        assert "open it in any browser" in capsys.readouterr().out
    # one replay: the playback options apply to every case; a robot only to arm results
    assert main(["replay", str(tmp_path / "pointing"), "--html", str(html), "--paused-at", "0.2",
                 "--speed", "2", "--loop"]) == 0
    assert main(["replay", str(tmp_path / "pointing"), "--html", str(html), "--robot", "ur5"]) == 2
    assert "--robot/--urdf: for arm results only" in capsys.readouterr().err


def test_replay_of_a_sweep_folder_says_what_to_replay(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text("{}")  # what manitrack sweep writes first
    assert main(["replay", str(tmp_path), "--html"]) == 2
    assert "is a sweep folder" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["attitude", "pointing", "pose"])
def test_summaries_name_the_control_period_as_compare_does(tmp_path, capsys, command):
    assert main([command, "--duration", "0.05", "--dt", "0.01", "--no-plot", "--json",
                 "--out", str(tmp_path / command)]) == 0
    experiment = json.loads(capsys.readouterr().out)["experiment"]
    assert experiment["dt_control"] == 0.01 and "dt" not in experiment


def test_pointing_takes_a_list_of_gains_only_with_compare(tmp_path, capsys):
    assert main(["pointing", "--kp", "1,4", "--out", str(tmp_path / "never")]) == 2
    assert "add --compare" in capsys.readouterr().err and not (tmp_path / "never").exists()


@pytest.mark.parametrize("command", ["attitude", "pointing", "pose"])
def test_noise_and_delay_flags_act_on_the_curved_runs(tmp_path, capsys, command):
    """--noise-q, --noise-qdot and --delay reach the rigid-body and sphere runs as they do the
    arms': the run differs from the clean one, the same seed repeats it, the summary says so."""
    def run(name, *flags):
        assert main([command, "--duration", "0.2", "--no-plot", "--json",
                     "--out", str(tmp_path / name), *flags]) == 0
        summary = json.loads(capsys.readouterr().out)
        return summary, Rollout.load(tmp_path / name / summary["runs"][0]["file"])

    flags = ("--noise-q", "1e-3", "--noise-qdot", "1e-2", "--delay")
    _, clean = run("clean")
    summary, noisy = run("noisy", *flags)
    _, again = run("again", *flags)
    assert summary["experiment"]["noise_q"] == 1e-3 and summary["experiment"]["delay"] is True
    np.testing.assert_array_equal(noisy.torque, again.torque)  # noise drawn from --seed + 1
    # feedback on 1e-3 rad of noise moves the input by far more than rounding (~1e-16)
    assert np.abs(noisy.torque - clean.torque).max() > 1e-6
    # refused before any work, naming the flag (the case's Experiment checks every value)
    assert main([command, "--noise-q", "-1", "--out", str(tmp_path / "never")]) == 2
    assert "noise_q (--noise-q) must be a finite number in [0, 10]" in capsys.readouterr().err
