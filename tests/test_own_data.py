"""A user's own data: joint trajectory files, retiming to the limits, default homes, meshes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from manitrack.cases.arm import Experiment, prepare, run_experiment
from manitrack.cli import main
from manitrack.errors import ManitrackError, TrajectoryError
from manitrack.model import load_robot
from manitrack.model.catalog import arm_names
from manitrack.model.registry import SINGULAR_HOME, _home_conditioning
from manitrack.trajectories import check_limits, make_reference
from manitrack.trajectories.files import FileTrajectory
from manitrack.trajectories.joint import limit_report


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _recording(robot, t):
    """A smooth joint motion about home, moving at both ends (theta, theta_dot, theta_ddot)."""
    w = 2 * np.pi * 0.4
    a = 0.2 * (-1.0) ** np.arange(robot.nv)
    home = robot.to_angles(robot.q_home)
    s = np.sin(w * t + 0.7)[:, None]
    c = np.cos(w * t + 0.7)[:, None]
    return home + a * s, a * w * c, -a * w**2 * s


def _write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n"
                    + "\n".join(",".join(f"{x:.17g}" for x in row) for row in rows) + "\n")
    return path


def test_csv_at_250_hz_passes_through_its_samples_with_c2_derivatives(tmp_path, panda):
    rng = np.random.default_rng(3)
    t = np.sort(np.concatenate([[0.0, 3.0], rng.uniform(0.0, 3.0, 748)]))  # non-uniform
    theta, vel, acc = _recording(panda, t)
    f = _write_csv(tmp_path / "rec.csv", ["t", *panda.joint_names],
                   np.column_stack([t, theta]))
    ref = FileTrajectory(panda, f)
    got = ref.angles(t)
    np.testing.assert_allclose(got[0], theta, atol=1e-12)  # through every sample
    # the spline's derivatives are the recording's: 4 ms knots, cubic error O(h^2) in acc
    np.testing.assert_allclose(got[1][5:-5], vel[5:-5], atol=1e-5)
    np.testing.assert_allclose(got[2][5:-5], acc[5:-5], atol=2e-3)
    assert np.all(np.abs(got[1][0]) > 1e-3)  # no rest forced at the start ...
    grid = np.linspace(0.01, 2.99, 3001)  # ... and C2: no jump between knots (1 ms grid)
    assert np.max(np.abs(np.diff(ref.angles(grid)[2], axis=0))) < 0.05


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_npz_and_parquet_with_velocities_match_the_csv(tmp_path, panda, suffix):
    t = np.linspace(0.0, 2.0, 501)
    theta, vel, acc = _recording(panda, t)
    cols = {"t": t, **{f"q_{i + 1}": theta[:, i] for i in range(panda.nv)},
            **{f"qdot_{i + 1}": vel[:, i] for i in range(panda.nv)},
            **{f"qddot_{i + 1}": acc[:, i] for i in range(panda.nv)}}
    f = tmp_path / f"rec{suffix}"
    if suffix == ".npz":
        np.savez(f, **cols)
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(cols), f)
    got = FileTrajectory(panda, f).angles(t)
    for want, have in zip((theta, vel, acc), got, strict=True):
        # the file's own derivatives at its samples (Bernstein round-off, h = 4 ms: 1e-10)
        np.testing.assert_allclose(have, want, atol=1e-8)


def test_bad_files_are_refused_with_the_time_and_joint(tmp_path, panda):
    t = np.linspace(0.0, 1.0, 11)
    theta = np.tile(panda.to_angles(panda.q_home), (11, 1))
    theta[7, 3] = 5.0  # beyond panda_joint4's limits
    f = _write_csv(tmp_path / "bad.csv", ["t", *(f"q_{i + 1}" for i in range(panda.nv))],
                   np.column_stack([t, theta]))
    with pytest.raises(TrajectoryError, match=r"'panda_joint4' is 5 at t = 0.7 s \(row 8\)"):
        FileTrajectory(panda, f)
    g = _write_csv(tmp_path / "cols.csv", ["t", "a"], [[0, 1], [1, 2]])
    with pytest.raises(TrajectoryError, match="q_1..q_7 or the joint names panda_joint1"):
        FileTrajectory(panda, g)
    with pytest.raises(TrajectoryError, match="ends at t = 1 s.*--duration 1 or less"):
        theta[7, 3] = theta[6, 3]
        _write_csv(f, ["t", *panda.joint_names], np.column_stack([t, theta]))
        make_reference("file", panda, duration=2.0, path=str(f))
    with pytest.raises(TrajectoryError, match="does not exist"):
        FileTrajectory(panda, tmp_path / "none.csv")


def test_panda_csv_is_tracked_by_computed_torque_within_1e_3_rad(tmp_path, panda, no_plots,
                                                                 capsys):
    """Figure: a 250 Hz Panda recording, moving at both ends, tracked to 1e-3 rad at the end."""
    t = np.arange(0.0, 3.0 + 1e-9, 1 / 250)
    theta, _, _ = _recording(panda, t)
    f = _write_csv(tmp_path / "rec.csv", ["t", *panda.joint_names], np.column_stack([t, theta]))
    out = tmp_path / "res"
    # in this process (`manitrack compare` as the console runs it, without the interpreter's
    # start-up); the figure is the summary's, so no plots are drawn
    assert main(["compare", "--robot", "panda", "--trajectory", "file", "--trajectory-params",
                 json.dumps({"path": str(f)}), "--duration", "3", "--controllers",
                 "computed-torque", "--out", str(out), "--json"]) == 0, capsys.readouterr().err
    (row,) = json.loads((out / "summary.json").read_text())["runs"]
    assert row["controller"] == "computed-torque" and row["status"] == "ok"
    assert row["final_error_rad"] < 1e-3  # the figure of issue 21 (from e(0) = 0.05 rad)


def test_retime_keeps_the_path_and_meets_the_limits(ur5):
    fast = make_reference("sine", ur5, duration=5.0, frequency_hz=2.5)  # 5x the default
    grid = np.linspace(0.0, 5.0, 2001)
    with pytest.raises(TrajectoryError, match="--retime"):
        check_limits(ur5, fast.sample(grid))
    slow = make_reference("sine", ur5, duration=5.0, frequency_hz=2.5, retime=True)
    assert slow.duration > 5.0
    sample = slow.sample(np.linspace(0.0, slow.duration, 4001))
    check_limits(ur5, sample)  # within 95 % of every limit (it aims at 90 %)
    assert limit_report(ur5, sample).worst.ratio > 0.8  # and uses them: near time-optimal
    s = slow.path_time(sample.t)[0]  # the same geometry: r(t) = theta(s(t))
    np.testing.assert_allclose(sample.r, fast.sample(s).r, atol=1e-12)
    # r_dot is the derivative of r (central differences at h = 10 us: O(h^2) where s_ddot is
    # smooth, up to h |jump of s_ddot| |theta'| / 2, about 1e-4 rad/s, at its jumps)
    t = np.linspace(1.0, 1.01, 1001)
    smp = slow.sample(t)
    np.testing.assert_allclose(np.gradient(smp.r, t, axis=0)[1:-1], smp.r_dot[1:-1], atol=1e-3)
    assert slow.describe()["original_duration_s"] == 5.0


def test_retimed_experiment_runs_for_the_retimed_duration():
    exp = Experiment(robot="ur5", controllers=("computed-torque",), retime=True,
                     trajectory_params={"frequency_hz": 2.5})
    setup = prepare(exp)
    assert setup.experiment.duration == pytest.approx(setup.reference.duration)
    assert setup.experiment.duration > 5.0
    with pytest.raises(TrajectoryError, match="--retime"):
        prepare(Experiment(robot="ur5", controllers=("computed-torque",),
                           trajectory_params={"frequency_hz": 2.5}))


def test_import_manitrack_does_not_import_pink():
    code = "import sys, manitrack, manitrack.trajectories.ee; print('pink' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


ARMS = [n for n in arm_names() if n != "finger_edu"]  # finger_edu: refused (test_arms)
pytestmark = pytest.mark.usefixtures("each_robot_loaded_once")  # (arms loaded twice)


@pytest.mark.parametrize("name", ARMS)
def test_default_home_is_kinematically_sound(name):
    robot = load_robot(name)
    robot.check_configuration(robot.q_home)  # inside the limits
    conditioning = _home_conditioning(robot.pin_model, robot.ee_frame)[0]
    lam, sigma = conditioning(robot.to_angles(robot.q_home))
    assert lam > 0.02  # no two joint axes aligned (the Panda's ready posture: 0.26)
    if robot.nv >= 6:  # a pose can be followed: away from the end effector's singularities
        # (the Bravo 7 with its gripper reaches 0.087 at best within the middle half of its
        # ranges, its long tool scaling the linear rows down; the URs' source posture: 0)
        assert sigma >= 0.8 * SINGULAR_HOME


def test_so100_is_welded_to_the_world_and_legged_robots_stay_refused():
    so100 = load_robot("so100")
    assert any("welded to the world" in n for n in so100.notes) and so100.nv == 5
    with pytest.raises(ManitrackError, match="floating-base"):
        load_robot("solo12")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur3", "ur10", "kinova", "xarm7"])
def test_ee_circle_runs_with_no_flag_on_arms_whose_source_home_is_singular(name):
    """Figure: ee-circle with the defaults, computed torque, final EE error <= 0.5 mm."""
    exp = Experiment(robot=name, trajectory="ee-circle", controllers=("computed-torque",))
    (ro,) = run_experiment(exp).values()
    err = np.linalg.norm(ro.arrays["ee_pos"][-1] - ro.arrays["ee_pos_ref"][-1])
    assert err < 0.5e-3, err  # [m] (measured 0.006 to 0.018 mm)


def _ur5_copy(folder):
    """example-robot-data's UR5 URDF copied to ``folder``, its visual meshes in a package-like
    layout beside it (folder/ur_description/meshes/ur5/visual/), its URIs left as they are."""
    import shutil

    src = load_robot("ur5").urdf_path
    folder.mkdir()
    shutil.copy(src, folder / "my_ur5.urdf")
    shutil.copytree(src.parents[1] / "meshes" / "ur5" / "visual",
                    folder / "ur_description" / "meshes" / "ur5" / "visual")
    return folder / "my_ur5.urdf"


def test_a_urdf_copy_finds_its_own_meshes_without_package_dir(tmp_path):
    from manitrack.viz.visual import robot_visual

    urdf = _ur5_copy(tmp_path / "mine")
    robot = load_robot(str(urdf))
    paths = {g.meshPath for g in robot.load_geometry("visual").geometryObjects}
    assert paths and all(p.startswith(str(tmp_path / "mine")) for p in paths)  # the copies
    assert robot_visual(robot).source == "meshes"
    # (its collision meshes come from the installed example-robot-data); meshes found nowhere
    # are named once, with where they were looked for
    lost = urdf.with_name("lost.urdf")
    lost.write_text(urdf.read_text().replace("ur5/collision", "ur5_lost/collision"))
    with pytest.raises(ManitrackError, match=r"7 collision meshes of lost.urdf not found, the "
                       r"first 'package://.*ur5_lost/.*' \(searched .*example-robot-data"):
        load_robot(str(lost)).load_geometry("collision")


def test_a_urdf_run_is_named_after_its_file_and_replays_with_meshes(tmp_path, monkeypatch,
                                                                    no_plots, capsys):
    urdf = _ur5_copy(tmp_path / "mine")
    out = tmp_path / "res"
    monkeypatch.chdir(tmp_path)  # the commands run in this process, from the user's folder
    assert main(["compare", "--urdf", str(urdf), "--controllers", "computed-torque",
                 "--duration", "0.5", "--out", str(out), "--json", "--no-progress",
                 "--html"]) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == "my_ur5"
    assert summary["experiment"]["robot"] == "my_ur5.urdf"  # not the default name "ur5"
    html = (out / "replay.html").read_text()
    assert "simple shapes" not in html and "cannot be loaded" not in html
    assert main(["replay", str(out), "--html", str(tmp_path / "again.html")]) == 0, (
        capsys.readouterr().err)  # replay reads the summary
    assert "simple shapes" not in (tmp_path / "again.html").read_text()


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_realistic_plant_has_friction_and_damping_on_every_joint(name, tmp_path, no_plots,
                                                                  capsys):
    # --realistic includes the typical losses (--typical-losses alone for other runs)
    out = tmp_path / "res"
    assert main(["compare", "--robot", name, "--realistic", "--duration", "0.2",
                 "--controllers", "computed-torque", "--out", str(out), "--json",
                 "--no-progress"]) == 0, capsys.readouterr().err
    plant = json.loads((out / "summary.json").read_text())["plant_report"]
    assert all(v > 0 for v in plant["friction"].values()), plant["friction"]
    assert all(v > 0 for v in plant["damping"].values()), plant["damping"]
    if name == "panda":  # Gaz et al. 2019's identified friction; the URDF's damping kept
        assert plant["friction"]["panda_joint4"] == 1.2794
        assert plant["damping"]["panda_joint4"] == 0.003
    else:  # UR5: none in the URDF, 1 % of the effort limits
        assert plant["friction"]["shoulder_lift_joint"] == pytest.approx(1.5)
    model = load_robot(name).describe()  # `manitrack model` says what --realistic adds
    assert model["realistic_friction"] == list(plant["friction"].values())


def test_retimed_end_effector_path_keeps_its_geometry(ur5):
    ref = make_reference("ee-circle", ur5, duration=2.0, period=0.5, ramp_time=0.2, retime=True)
    assert ref.duration >= 2.0  # never faster than the original (s_dot <= 1)
    t = np.linspace(0.0, ref.duration, 1001)
    sample = ref.sample(t)
    check_limits(ur5, sample)
    arrays = ref.task_arrays(t, sample.r)  # the path at the path time s(t)
    # the IK meets the path to ik.max_error_mm (about 1e-5 mm) between its knots
    assert np.abs(arrays["ee_pos"] - arrays["ee_pos_ref"]).max() < 1e-6
    assert ref.frame == "tool0" and ref.describe()["retimed"] is True


def test_realistic_includes_the_typical_losses_unless_turned_off():
    from manitrack.cli import build_parser
    from manitrack.commands.compare import experiment_from_args

    def exp(*flags):
        args = build_parser().parse_args(["compare", *flags])
        return experiment_from_args(args)

    assert exp("--realistic").typical_losses
    assert not exp("--realistic", "--no-typical-losses").typical_losses
    assert exp("--realistic", "--no-typical-losses").plant_friction  # the rest stays
    assert exp("--typical-losses").typical_losses and not exp().typical_losses
