"""``manitrack pose``: results folder, JSON keys, --compare, refusals, replay, benchmark script."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manitrack.cli import main
from manitrack.rollout import Rollout

KEYS = {"rms_error", "final_rotation_error_rad", "final_position_error_m", "exp_rate_per_s",
        "diverged"}
FAST = ["--duration", "2", "--dt", "0.01"]


def test_pose_run_writes_the_results_folder(tmp_path, capsys):
    out = tmp_path / "pose"
    rc = main(["pose", "--error", "trace", "--transport", "RxId", "--kp-rot", "3,4,5",
               "--kp-pos", "6,8,10", "--initial-error-deg", "120",
               "--initial-position-error", "0.5", "--seed", "3", *FAST, "--duration", "4",
               "--out", str(out),
               "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert printed == summary and summary["command"] == "pose"
    (run,) = summary["runs"]  # the same schema as compare: one entry per run
    assert KEYS <= run.keys()
    assert run["diverged"] is False and run["exp_rate_per_s"] > 0
    assert run["label"] == "trace+tau_RxId"
    ro = Rollout.load(out / run["file"])
    assert ro.meta["kind"] == "pose" and ro.q.shape == (len(ro), 4, 4)
    assert ro.rotation_error[0] == pytest.approx(np.radians(120), rel=1e-9)
    assert ro.position_error[0] == pytest.approx(0.5, rel=1e-9)
    # the error decays: after 2 s it is a fraction of the initial one
    assert ro.rotation_error[-1] < 0.3 * ro.rotation_error[0]
    assert run["last_position_error_m"] == pytest.approx(ro.position_error[-1])
    for png in ("error.png", "phi.png", "torque.png", "pose_error.png"):
        assert (out / png).stat().st_size > 1000


def test_pose_on_mujoco_matches_numpy_through_the_cli(tmp_path, capsys):
    res = []
    for plant in ("numpy", "mujoco"):
        assert main(["pose", "--plant", plant, "--error", "log", "--transport", "R", *FAST,
                     "--com", "0.05,0,-0.1", "--json", "--no-plot",
                     "--out", str(tmp_path / plant)]) == 0
        res.append(json.loads(capsys.readouterr().out)["runs"][0])
    # both plants are 4th-order integrators of the same ODE with the same hold: the metrics
    # agree to integration error (1e-9 relative at 10 ms steps over 2 s)
    for k in ("final_rotation_error_rad", "final_position_error_m", "rms_error"):
        assert res[0][k] == pytest.approx(res[1][k], rel=1e-6)


def test_pose_compare_prints_a_table_refuses_the_incompatible_pairs(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["pose", "--compare", *FAST, "--out", str(out)]) == 0
    table = capsys.readouterr().out
    rows = {ln.split()[0]: ln.split()[1] for ln in table.splitlines() if "+tau_" in ln}
    assert len(rows) == 8  # 2 error functions x 4 transport maps
    refused = {"trace+tau_L", "log+tau_L", "log+tau_RxId"}
    assert {k for k, status in rows.items() if status == "refused"} == refused
    assert all(status == "ok" for k, status in rows.items() if k not in refused)
    runs = {r["label"]: r for r in json.loads((out / "summary.json").read_text())["runs"]}
    assert "--transport" in runs["trace+tau_L"]["refused"]
    for k in rows.keys() - refused:
        assert KEYS <= runs[k].keys()
        assert Rollout.load(out / runs[k]["file"]).meta["kind"] == "pose"
    assert (out / "pose_error.png").exists()


@pytest.mark.slow
def test_pose_compare_target_every_compatible_pair_converges(capsys, tmp_path, monkeypatch):
    """The issue's target: from 120 deg and 0.5 m, final errors <= 1e-3 rad and 1e-3 m."""
    monkeypatch.chdir(tmp_path)  # the default results folder goes there
    assert main(["pose", "--compare", "--json", "--no-plot"]) == 0  # the plots: test above
    runs = json.loads(capsys.readouterr().out)["runs"]
    ran = {v["label"]: v for v in runs if v["status"] != "refused"}
    assert len(ran) == 5
    for k, v in ran.items():
        assert not v["diverged"], k
        assert v["final_rotation_error_rad"] <= 1e-3, (k, v)
        assert v["final_position_error_m"] <= 1e-3, (k, v)


@pytest.mark.parametrize("argv,match", [
    (["--error", "trace", "--transport", "L"], "tau_L is not compatible.*--transport RxId"),
    (["--error", "trace", "--transport", "LxId", "--kp-rot", "1,2,3"],
     "matrix Kp_rot.*--transport RxId"),
    (["--error", "trace", "--transport", "R", "--kp-pos", "1,2,3"], "scalar position gain"),
    (["--error", "log", "--transport", "RxId"], "--transport R or LxId"),
    (["--error", "log", "--initial-error-deg", "180"], "outside the domain.*--error trace"),
    (["--error", "log", "--transport", "LxId", "--kp-pos", "1,2,3"], "k_lin I, k_ang I"),
    (["--kd", "1,-1"], "positive definite"),
    (["--inertia", "1,1,3"], "triangle"),
    (["--mass", "0"], r"mass \(--mass\)"),
    (["--stiffness", "8"], "--stiffness"),
    (["--axis", "0,0,0"], "--axis must be non-zero"),
    (["--initial-position-error", "-1"], "initial-position-error"),
    (["--initial-twist-error", "1,2"], "--initial-twist-error"),
])
def test_bad_input_is_refused_before_any_work(tmp_path, capsys, argv, match):
    out = tmp_path / "never"
    assert main(["pose", *argv, *FAST, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err
    import re

    assert re.search(match, err), err
    assert not out.exists()


def test_non_rigid_initial_pose_is_refused_by_the_runner():
    from manitrack.controllers.pose import PoseController
    from manitrack.errors import ConfigurationError
    from manitrack.geometry import se3
    from manitrack.plants.free_body import NumpyFreeBody, spatial_inertia
    from manitrack.simulate import simulate
    from manitrack.trajectories.pose import pose_reference

    inertia = spatial_inertia(1.0, [1.0, 1.0, 1.0])
    ctrl = PoseController(se3.LogError(4.0), se3.TauR(), 2.0, inertia)
    bad = np.eye(4)
    bad[:3, :3] *= 1.5
    with pytest.raises(ConfigurationError, match="not a rotation"):
        simulate(NumpyFreeBody(inertia, 1e-2), ctrl, pose_reference("spin"), duration=0.1,
                 dt_control=1e-2, q0=bad)


def test_html_replay_of_a_pose_run(tmp_path, capsys):
    out, page = tmp_path / "run", tmp_path / "pose.html"
    assert main(["pose", "--duration", "0.5", "--dt", "0.01", "--out", str(out), "--html",
                 str(page), "--no-plot"]) == 0
    html = page.read_text()
    assert "meshcat" in html.lower() and len(html) > 10_000
    again = tmp_path / "again.html"
    assert main(["replay", str(out), "--html", str(again)]) == 0
    assert again.stat().st_size > 10_000


def test_bench_pose_script_prints_the_ratio(tmp_path):
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    res = subprocess.run([sys.executable, str(root / "scripts" / "bench_pose.py"),
                          "--duration", "0.05", "--repeats", "1", "--json"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for plant in ("numpy", "mujoco"):
        r = out[plant]
        for fam, (a, b) in (("trace", ("so3_trace", "se3_trace")),
                            ("log", ("so3_log", "se3_log")),
                            ("trace-com", ("so3_trace", "se3_trace_com"))):
            assert 0 < r[a]["cpu_us_min"] <= r[a]["cpu_us_median"]
            assert r[f"ratio_{fam}"] == pytest.approx(
                r[b]["cpu_us_median"] / r[a]["cpu_us_median"])
            assert r[f"pass_{fam}"] == (r[f"ratio_{fam}"] <= 1.0)  # a verdict, never asserted
