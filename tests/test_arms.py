"""Any example-robot-data arm with the defaults; robots and URDFs that must be refused, and why.

The list of arms is read from example-robot-data (``manitrack.model.catalog``), not written here,
so a robot added upstream is tested for free.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from manitrack import cli
from manitrack.cases.arm import Experiment, prepare
from manitrack.errors import GainError, ManitrackError, UnknownRobotError, URDFError
from manitrack.model import load_robot
from manitrack.model.catalog import arm_names, catalog
from manitrack.trajectories import make_reference
from manitrack.trajectories.joint import FIT_MARGIN, check_limits, fit_sine, limit_report

#: arms of example-robot-data whose URDF manitrack refuses, and the link each message must name
REFUSED_ARMS = {"finger_edu": "finger_lower_link"}  # a zero principal moment of inertia
ARMS = arm_names()  # (one read of example-robot-data's URDFs for this module)
pytestmark = pytest.mark.usefixtures("each_robot_loaded_once")  # (several tests per arm)


def test_catalog_classifies_example_robot_data():
    kinds = {name: k.kind for name, k in catalog().items()}
    for name in ("ur3", "ur5", "ur10", "panda", "xarm7", "z1", "kinova"):
        assert kinds[name] == "arm", name
    for name in ("solo12", "anymal", "talos", "go1", "hyq"):
        assert kinds[name] == "floating-base", name
    for name in ("allegro_right_hand", "baxter", "tiago"):  # branched trees: not one arm
        assert kinds[name] == "other", name
    # every robot example-robot-data lists is classified
    from example_robot_data.robots_loader import ROBOTS

    assert set(kinds) == set(ROBOTS)


@pytest.mark.slow
@pytest.mark.parametrize("name", ARMS)
def test_every_arm_runs_compare_with_the_defaults(name, tmp_path, capsys, no_plots):
    """``manitrack compare --robot NAME`` (no other flag but a 2 s duration) converges: every
    law of the default set, adaptive-pd included. (The plots, robot-independent, are checked
    in test_cli_tracking.py.)"""
    out = tmp_path / "out"
    rc = cli.main(["compare", "--robot", name, "--duration", "2", "--out", str(out), "--json",
                   "--no-progress"])
    captured = capsys.readouterr()
    if name in REFUSED_ARMS:
        assert rc == 2 and REFUSED_ARMS[name] in captured.err
        return
    assert rc == 0, captured.err[-2000:]
    summary = json.loads(captured.out)
    runs = {r["controller"]: r for r in summary["runs"]}
    for law in ("augmented-pd", "computed-torque"):  # exact model: tracking converges
        run = runs[law]
        assert not run["diverged"]
        # initial error 0.05 rad; with omega_n = 20 rad/s, e^-40 after 2 s: only the discrete
        # floor (about 2e-4 rad on every arm) is left, so 2% of the initial error is ample
        assert run["final_error_rad"] < 0.02 * 0.05, (law, run["final_error_rad"])
    assert not runs["pd-gravity"]["diverged"]
    # adaptive-pd (default --adapt all, default Gamma) from the same 0.05 rad error: its estimates
    # move in the transient, so it ends above the floor within 2 s (kinova, the worst: 1.4e-2 rad
    # from its non-singular default home, under gravity; 4e-3 from the singular, upright one it
    # had before) but must not diverge and must have removed most of the error
    assert not runs["adaptive-pd"]["diverged"]
    assert runs["adaptive-pd"]["final_error_rad"] < 0.4 * 0.05, runs["adaptive-pd"]


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_registry_arms_keep_the_published_reference(name):
    """The README's UR5 / Panda numbers use q_home + 0.3 sin(2 pi 0.5 t): the fit keeps it."""
    robot = load_robot(name)
    centre, amplitude, frequency = fit_sine(robot)
    assert np.allclose(centre, robot.q_home, atol=0)
    assert np.all(amplitude == 0.3) and frequency == 0.5


@pytest.mark.parametrize("kind", ["quintic", "waypoints", "fourier"])
@pytest.mark.parametrize("name", [n for n in ARMS if n not in REFUSED_ARMS])
def test_every_reference_kind_fits_every_arm_by_default(name, kind):
    """The defaults of the other joint references come from the fitted sine, so they pass
    check_limits (95%) on every arm, for a short run and a long one. (quintic, fourier on z1,
    xarm7, bravo7, talos_arm, waypoints on kinova, bravo7 at 2 s exceeded a limit before.)"""
    robot = load_robot(name)
    _, A, f = fit_sine(robot)
    sine_speed = 2 * np.pi * f * np.max(A)  # [rad/s] the fitted sine's peak (talos_arm: 0.026)
    for duration in (2.0, 10.0):
        traj = make_reference(kind, robot, duration=duration, rng=np.random.default_rng(3))
        # 5 ms grid: smooth on a scale of >= 0.2 s, sampled peaks within ~1e-3 of the true ones
        ref = traj.sample(np.arange(0.0, max(duration, traj.duration) + 1e-9, 5e-3))
        assert check_limits(robot, ref).worst.ratio < 0.95  # (check_limits raises above)
        # a real motion: a tenth of the sine's speed (the slowest, the 10 s run's quintic,
        # 15/8 A over 5 s, moves at 0.12 of the 0.5 Hz sine's 2 pi f A)
        assert np.max(np.abs(ref.r_dot)) > 0.1 * sine_speed


@pytest.mark.parametrize("name", ["xarm7", "z1", "kinova", "bravo7_no_ee"])
def test_fitted_sine_keeps_the_margin_on_every_limit(name):
    robot = load_robot(name)
    ref = make_reference("sine", robot, duration=5.0)
    sampled = ref.sample(np.linspace(0.0, 8.0, 801))  # beyond one period of the slowest fit
    report = limit_report(robot, sampled)
    for kind in ("position", "velocity", "effort"):
        worst = np.nanmax(report.ratios(kind))
        # the fit targets 1 - FIT_MARGIN = 80% of each limit; 1e-6 for rounding
        assert worst <= 1 - FIT_MARGIN + 1e-6, (kind, report.worst.describe())
    assert np.nanmax(report.ratios("position")) > 0  # a real motion, not a still reference


def test_fit_moves_a_centre_off_a_limit(tmp_path):
    # example-robot-data's xarm7 posture (all zeros, singular, so not its default home) has
    # joint4 = 0, 0.19 rad from its lower limit
    (tmp_path / "xarm7.toml").write_text(
        'name = "xarm7"\n[source]\nexample_robot_data = "xarm7"\n[joints]\nhome = [0, 0, 0, 0, 0, '
        '0, 0]\n')
    robot = load_robot(str(tmp_path / "xarm7.toml"))
    centre, amplitude, _ = fit_sine(robot)
    lo, hi = robot.lower_limit[3], robot.upper_limit[3]
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    assert robot.q_home[3] - amplitude[3] < mid - (1 - FIT_MARGIN) * half  # home would not fit
    assert centre[3] - amplitude[3] >= mid - (1 - FIT_MARGIN) * half - 1e-12


def test_gripper_joints_are_locked_by_default():
    z1 = load_robot("z1")
    assert "jointGripper" in z1.locked_joints and "jointGripper" not in z1.joint_names
    assert any("locked by default" in n for n in z1.notes)
    # an explicit lock list (the Panda's TOML) wins
    assert set(load_robot("panda").locked_joints) == {"panda_finger_joint1",
                                                      "panda_finger_joint2"}


@pytest.mark.parametrize("name", ["solo12", "anymal", "talos"])
def test_floating_base_robot_is_refused(name):
    with pytest.raises(ManitrackError, match="floating-base") as exc:
        load_robot(name)
    assert "--fixed-base" in str(exc.value)


def test_floating_base_robot_welded_when_asked(tmp_path, capsys):
    robot = load_robot("solo12", fixed_base=True)
    assert robot.nv == 12 and any("welded" in n for n in robot.notes)
    rc = cli.main(["compare", "--robot", "solo12", "--controllers", "computed-torque"])
    assert rc == 2 and "--fixed-base" in capsys.readouterr().err


def test_mimic_joint_left_free_is_refused(write_urdf, two_link_urdf):
    text = two_link_urdf.replace(
        '<parent link="link1"/><child link="link2"/>',
        '<parent link="link1"/><child link="link2"/><mimic joint="shoulder" multiplier="1"/>',
    )
    path = write_urdf(text, "mimic.urdf")
    with pytest.raises(URDFError, match="mimic") as exc:
        load_robot(path, locked_joints={})
    assert "'elbow' mimics 'shoulder'" in str(exc.value) and "Lock" in str(exc.value)
    assert load_robot(path).locked_joints == {"elbow": 0.0}  # locked by default: it loads


def test_non_physical_inertia_is_refused_naming_the_link(write_urdf, two_link_urdf):
    # principal moments 0.001, 0.001, 0.02: 0.001 + 0.001 < 0.02, no rigid body has them
    text = two_link_urdf.replace('ixx="0.004" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"',
                                 'ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.02"')
    assert text != two_link_urdf
    path = write_urdf(text, "bad_inertia.urdf")
    with pytest.raises(URDFError, match="non-physical inertia") as exc:
        load_robot(path)
    assert "'link2'" in str(exc.value)


def test_unknown_name_suggests_the_closest_and_lists_arms_apart(capsys):
    with pytest.raises(UnknownRobotError) as exc:
        load_robot("pnda")
    msg = str(exc.value)
    assert "Did you mean 'panda'" in msg
    arms = msg.split("fixed-base arms:")[1].split(";")[0]
    assert "xarm7" in arms and "solo12" not in arms and "allegro_right_hand" not in arms
    assert "solo12" in msg  # still listed, among the other robots
    assert cli.main(["compare", "--robot", "pnda"]) == 2
    assert "Did you mean 'panda'" in capsys.readouterr().err


def test_limit_message_percentages_read_as_measured():
    robot = load_robot("kinova")  # velocity limits 0.63 rad/s on joints 1-3
    ref = make_reference("sine", robot, duration=2.0, amplitude=0.3, frequency_hz=0.5)
    report = limit_report(robot, ref.sample(np.linspace(0, 2, 401)))
    worst = max((e for e in report.entries if e.kind == "velocity"), key=lambda e: e.ratio)
    text = worst.describe()
    # "velocity 0.9425 rad/s ...: its magnitude is 150.0% of its limit 0.6283 rad/s"
    value = abs(float(text.split("velocity ")[1].split()[0]))
    limit = float(text.split("of its limit ")[1].split()[0])
    pct = float(text.split("magnitude is ")[1].split("%")[0])
    assert pct == pytest.approx(100 * value / limit, rel=2e-3)
    pos = max((e for e in report.entries if e.kind == "position"), key=lambda e: e.ratio)
    text = pos.describe()
    assert "of the way from mid-range" in text
    value, mid = pos.value, pos.mid
    assert float(text.split(" is ")[1].split("%")[0]) == pytest.approx(
        100 * abs(value - mid) / abs(pos.limit - mid), rel=2e-3)


def test_model_command_takes_fixed_base(capsys):
    assert cli.main(["model", "solo12"]) == 2
    assert "--fixed-base" in capsys.readouterr().err
    assert cli.main(["model", "solo12", "--fixed-base"]) == 0
    out = capsys.readouterr().out
    assert "HR_KFE" in out and "welded" in out


@pytest.mark.parametrize("name", [n for n in ARMS if n not in REFUSED_ARMS])
def test_augmented_pid_default_rate_fits_every_arm(name):
    """augmented-pid with the defaults is accepted on every arm: 4 1/s, or, where 4 1/s makes the
    sampled loop unstable (kinova), half the largest stable rate, which the stability says."""
    exp = Experiment(robot=name, controllers=("augmented-pid",), duration=1.0)
    setup = prepare(exp)  # would raise GainError on an unstable loop
    rate = setup.experiment.integral_rate
    if rate is None:  # the default kept: its loop is stable as it is
        return
    assert 0 < rate < 4.0
    assert "half the largest stable one" in setup.stability["augmented-pid"]["reason"]
    # the chosen rate is half the bound (rounded to 3 digits): 2.1 x is beyond it, 1.9 x within
    with pytest.raises(GainError, match="integral gain Ki"):
        prepare(dataclasses.replace(exp, integral_rate=2.1 * rate))
    prepare(dataclasses.replace(exp, integral_rate=1.9 * rate))


def test_prepare_makes_the_gains_of_no_runs_model_once():
    """With a sweep's shared dict, acceleration gains from omega_n and given gains are one Gains
    for runs whose models differ (inertia scale, payload); torque gains from omega_n are each
    run's own (diag M(q_home) of its controller's model)."""
    shared, base = {}, Experiment(controllers=("computed-torque", "augmented-pd"), duration=0.5)
    a, b = (prepare(dataclasses.replace(base, inertia_scale=s, payload=p), shared)
            for s, p in ((1.0, 0.0), (1.2, 1.0)))
    assert a.gains["computed-torque"] is b.gains["computed-torque"]
    assert not np.array_equal(a.gains["augmented-pd"].kp, b.gains["augmented-pd"].kp)
    given = Experiment(controllers=("pd-gravity",), kp=(50.0,), kd=(5.0,), duration=0.5)
    c, d = (prepare(dataclasses.replace(given, inertia_scale=s), shared) for s in (1.0, 0.9))
    assert c.gains["pd-gravity"] is d.gains["pd-gravity"]
    assert np.all(np.diag(c.gains["pd-gravity"].kp) == 50.0)
