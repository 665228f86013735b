"""``manitrack attitude`` and ``manitrack pointing``: results folder, JSON, errors, replay."""

import json
import subprocess
import sys

import numpy as np
import pytest

from manitrack.cli import main
from manitrack.rollout import Rollout

SUMMARY_KEYS = {"rms_error_rad", "final_error_rad", "exp_rate_per_s", "diverged"}


def test_attitude_run_writes_the_results_folder(tmp_path, capsys):
    out = tmp_path / "att"
    rc = main(["attitude", "--error", "trace", "--kp", "1.5,2,2.5", "--transport", "R",
               "--initial-error-deg", "170", "--seed", "3", "--duration", "4", "--dt", "0.01",
               "--out", str(out), "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed == summary and SUMMARY_KEYS <= summary.keys()
    assert summary["diverged"] is False and summary["exp_rate_per_s"] > 0
    ro = Rollout.load(out / "log.npz")
    assert ro.meta["kind"] == "attitude" and ro.q.shape == (len(ro), 3, 3)
    assert ro.error[0] == pytest.approx(np.radians(170), rel=1e-9)
    assert summary["last_error_rad"] == pytest.approx(ro.error[-1])
    assert (out / "error.png").stat().st_size > 1000


def test_attitude_on_mujoco_matches_numpy_through_the_cli(tmp_path, capsys):
    res = []
    for plant in ("numpy", "mujoco"):
        assert main(["attitude", "--plant", plant, "--duration", "2", "--dt", "0.01", "--json",
                     "--no-plot", "--out", str(tmp_path / plant)]) == 0
        res.append(json.loads(capsys.readouterr().out))
    # both plants are 4th-order integrators of the same ODE: the metrics agree to rounding
    assert res[0]["final_error_rad"] == pytest.approx(res[1]["final_error_rad"], rel=1e-6)


def test_attitude_compare_prints_a_table_and_one_plot(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["attitude", "--compare", "--initial-error-deg", "60", "--duration", "2",
                 "--dt", "0.02", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    rows = [ln for ln in table.splitlines() if ln.startswith("| ") and "+tau_" in ln]
    assert len(rows) == 12  # 6 error functions x 2 transport maps
    # 60 deg is outside the vector-quaternion domain (45 deg): refused, not run
    assert all("refused" in r for r in rows if r.startswith("| vector_quaternion"))
    assert all(" ok " in r for r in rows if r.startswith("| trace"))
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["runs"]) == 12 and "refused" in summary["runs"]["vector_quaternion+tau_L"]
    assert (out / "error.png").exists() and (out / "table.md").exists()
    assert Rollout.load(out / "gibbs+tau_R" / "log.npz").meta["transport"] == "tau_R"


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


def test_a_diverging_run_stops_says_why_and_keeps_its_log(tmp_path, capsys):
    out = tmp_path / "div"
    # Kd dt / I far above 2: the sampled loop is unstable
    rc = main(["attitude", "--stiffness", "400", "--kd", "300", "--dt", "0.05", "--duration",
               "5", "--out", str(out)])
    assert rc == 3 and "exceeds speed_bound" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is True
    ro = Rollout.load(out / "log.npz")
    assert ro.diverged and 1 < len(ro) < 100


def test_pointing_run_reports_lemma2_and_converges(tmp_path, capsys):
    out = tmp_path / "pt"
    rc = main(["pointing", "--initial-error-deg", "150", "--initial-rate-error", "0.5,0,0.2",
               "--duration", "6", "--dt", "0.01", "--out", str(out), "--json"])
    cap = capsys.readouterr()
    assert rc == 0 and "Lemma 2 gain condition" in cap.err
    summary = json.loads(cap.out)
    assert SUMMARY_KEYS <= summary.keys() and summary["lemma2_satisfied"] is True
    assert summary["final_error_rad"] < 0.05
    assert Rollout.load(out / "log.npz").meta["kind"] == "pointing"


def test_html_replay_is_written(tmp_path, capsys):
    html = tmp_path / "att.html"
    assert main(["attitude", "--duration", "1", "--dt", "0.02", "--html", str(html),
                 "--json"]) == 0
    json.loads(capsys.readouterr().out)  # meshcat's banner does not pollute --json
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
    html = tmp_path / "pt.html"
    assert main(["pointing", "--replay", str(out), "--html", str(html)]) == 0
    assert html.stat().st_size > 10000
    assert main(["attitude", "--replay", str(out)]) == 2  # --html missing: refused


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
