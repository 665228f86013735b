"""RobotModel: loading, bad input (each with its message), dynamics identities, the model report."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from manitrack import cli
from manitrack.errors import ConfigurationError, ManitrackError, UnknownRobotError, URDFError
from manitrack.model import load_robot, registry_names

# ----------------------------------------------------------------------------- bad input


def test_unknown_robot_lists_the_known_ones():
    with pytest.raises(UnknownRobotError) as exc:
        load_robot("no_such_robot_xyz")
    msg = str(exc.value)
    assert "no_such_robot_xyz" in msg
    for name in registry_names():
        assert name in msg
    assert "--urdf" in msg


def test_missing_urdf_file(tmp_path):
    path = tmp_path / "absent.urdf"
    with pytest.raises(URDFError, match="does not exist"):
        load_robot(path)


def test_unreadable_urdf(write_urdf):
    path = write_urdf("<robot name='broken'><link name='a'></robot", "broken.urdf")
    with pytest.raises(URDFError, match="cannot read URDF"):
        load_robot(path)


def test_xml_that_is_not_a_urdf(write_urdf):
    path = write_urdf("<mujoco><worldbody/></mujoco>", "not_urdf.urdf")
    with pytest.raises(URDFError, match="not a URDF"):
        load_robot(path)


def test_a_urdf_without_moving_joints(write_urdf):
    path = write_urdf("<robot name='still'><link name='base'/></robot>", "still.urdf")
    with pytest.raises(URDFError, match="no moving joint"):  # was scipy's ValueError
        load_robot(path)


def test_links_without_inertia(write_urdf, two_link_urdf):
    start = two_link_urdf.index('<link name="link2">')
    end = two_link_urdf.index("</link>", start) + len("</link>")
    text = two_link_urdf[:start] + '<link name="link2"/>' + two_link_urdf[end:]
    path = write_urdf(text, "massless.urdf")
    with pytest.raises(URDFError, match="no mass") as exc:
        load_robot(path)
    assert "elbow" in str(exc.value)  # names the joint whose link is massless
    assert "<inertial>" in str(exc.value)  # and says how to fix it


def test_unknown_locked_joint(write_urdf, two_link_urdf):
    path = write_urdf(two_link_urdf)
    with pytest.raises(ManitrackError, match="cannot lock unknown joints") as exc:
        load_robot(path, locked_joints={"wrist": 0.0})
    assert "shoulder" in str(exc.value) and "elbow" in str(exc.value)


def test_configuration_wrong_size(ur5):
    with pytest.raises(ConfigurationError, match=r"expected \(6,\)"):
        ur5.check_configuration(np.zeros(5))


def test_configuration_outside_limits(write_urdf, two_link_urdf):
    robot = load_robot(write_urdf(two_link_urdf))
    with pytest.raises(ConfigurationError, match="outside the joint limits") as exc:
        robot.check_configuration(np.array([0.0, 2.5]))  # elbow limit is 2.0 rad
    assert "elbow" in str(exc.value)
    robot.check_configuration(np.array([2.4, -1.9]))  # inside: accepted


def test_configuration_not_finite(ur5):
    q = ur5.q_home.copy()
    q[2] = np.nan
    with pytest.raises(ConfigurationError, match="not finite"):
        ur5.check_configuration(q)


def test_continuous_joint_configuration():
    robot = load_robot("double_pendulum_continuous")
    assert (robot.nq, robot.nv) == (4, 2)
    with pytest.raises(ConfigurationError, match="from_angles"):
        robot.check_configuration(np.zeros(2))  # angles instead of (cos, sin) pairs
    with pytest.raises(ConfigurationError, match="unit norm"):
        robot.check_configuration(np.array([1.0, 1.0, 1.0, 0.0]))
    angles = np.array([0.3, -2.9])
    q = robot.from_angles(angles)
    np.testing.assert_allclose(q, [np.cos(0.3), np.sin(0.3), np.cos(-2.9), np.sin(-2.9)])
    np.testing.assert_allclose(robot.to_angles(q), angles, atol=1e-14)  # round-off only


# ----------------------------------------------------------------------------- the registry robots


def test_registry_robot_description(robot):
    d = robot.describe()
    assert d["nv"] == len(d["joints"]) == robot.nv
    assert all(m > 0 for m in d["link_masses_kg"].values())
    robot.check_configuration(robot.q_home)
    assert robot.pin_model.existFrame(robot.ee_frame)


def test_panda_fingers_locked(panda):
    assert panda.nv == 7
    assert set(panda.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    assert not any(j.startswith("panda_finger") for j in panda.joint_names)


def _fd_mass_matrix_derivative(robot, q, v, h=1e-5):
    # central difference along q(t) = q (+) t v: truncation O(h^2) ~ 1e-10, round-off
    # ~ eps ||M|| / h ~ 1e-11 (relative)
    M_plus = robot.mass_matrix(robot.integrate(q, h * v))
    M_minus = robot.mass_matrix(robot.integrate(q, -h * v))
    return (M_plus - M_minus) / (2 * h)


def test_mdot_equals_c_plus_ct(robot, rng):
    for _ in range(5):
        q = robot.random_configuration(rng)
        v = rng.normal(size=robot.nv)
        Mdot = _fd_mass_matrix_derivative(robot, q, v)
        C = robot.coriolis(q, v)
        # 1e-7 relative: 1000x above the finite-difference error budget (about 1e-10)
        assert np.linalg.norm(Mdot - C - C.T) <= 1e-7 * np.linalg.norm(Mdot)
        # and C is not symmetric, so the check is not vacuous (Mdot = 2C would also be wrong)
        assert np.linalg.norm(C - C.T) > 1e-3 * np.linalg.norm(C)


def test_coriolis_symmetry_in_velocities(robot, rng):
    for _ in range(5):
        q = robot.random_configuration(rng)
        v, w = rng.normal(size=robot.nv), rng.normal(size=robot.nv)
        a, b = robot.coriolis(q, v) @ w, robot.coriolis(q, w) @ v
        # exact identity (Christoffel symbols symmetric in the last two indices): round-off only,
        # 1e-12 relative is ~1e4 eps
        assert np.linalg.norm(a - b) <= 1e-12 * np.linalg.norm(a)


def test_bias_is_coriolis_times_v_plus_gravity(robot, rng):
    q = robot.random_configuration(rng)
    v = rng.normal(size=robot.nv)
    h = robot.bias(q, v)
    # two Pinocchio algorithms (RNEA vs Coriolis matrix + gravity): round-off only
    err = np.linalg.norm(robot.coriolis(q, v) @ v + robot.gravity(q) - h)
    assert err <= 1e-10 * np.linalg.norm(h)


# ----------------------------------------------------------------------------- model report (CLI)


def test_model_command_json(capsys):
    assert cli.main(["model", "double_pendulum_continuous", "--json", "--samples", "50"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["nq"] == 4 and report["nv"] == 2
    assert report["joints"] == ["joint1", "joint2"]
    c = report["consistency"]
    assert c["n_samples"] == 50
    # Pinocchio and MuJoCo compute the same rigid-body terms from the same digits: round-off
    assert 0 <= c["mass_matrix_rel_err"] < 1e-9
    assert 0 <= c["bias_rel_err"] < 1e-9
    assert report["mujoco"]["damping"] == {"joint1": 0.05, "joint2": 0.05}
    assert report["pinocchio"]["damping"] == {"joint1": 0.05, "joint2": 0.05}


def test_model_command_text_from_urdf(capsys, write_urdf, two_link_urdf):
    path = write_urdf(two_link_urdf, "arm.urdf")
    assert cli.main(["model", "--urdf", str(path), "--samples", "5", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    for needle in ("shoulder", "elbow", "damping", "mass_matrix_rel_err", "bias_rel_err", "[kg]"):
        assert needle in out


def test_model_command_unknown_robot(capsys):
    assert cli.main(["model", "no_such_robot_xyz"]) == 2
    err = capsys.readouterr().err
    assert "unknown robot" in err and "ur5" in err


def test_model_command_needs_one_source(capsys, write_urdf, two_link_urdf):
    assert cli.main(["model"]) == 2
    assert "ROBOT or --urdf" in capsys.readouterr().err
    assert cli.main(["model", "ur5", "--urdf", str(write_urdf(two_link_urdf))]) == 2
    assert "not both" in capsys.readouterr().err


def test_model_command_missing_urdf(capsys, tmp_path):
    assert cli.main(["model", "--urdf", str(tmp_path / "absent.urdf")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_lock_value_outside_the_joint_limits_is_refused():
    # the Panda's fingers open 0 to 0.04 m: locking one at 0.5 m is a typo worth an error
    with pytest.raises(ManitrackError, match="outside its limits"):
        load_robot("panda", locked_joints={"panda_finger_joint1": 0.5,
                                           "panda_finger_joint2": 0.02})


def test_a_urdf_path_without_slash_or_suffix_is_loaded_as_a_file(tmp_path, monkeypatch,
                                                                 two_link_urdf):
    (tmp_path / "myarm").write_text(two_link_urdf)
    monkeypatch.chdir(tmp_path)
    robot = load_robot("myarm")
    assert robot.source.startswith("urdf:") and robot.nv == 2


def test_a_source_home_outside_the_limits_falls_back_to_a_default_and_says_so():
    # example-robot-data's Kinova reference posture violates its own URDF limits
    kinova = load_robot("kinova")
    assert kinova.nq != kinova.nv  # continuous joints too
    kinova.check_configuration(kinova.q_home)  # the home used is valid
    assert any("outside the URDF's joint limits" in n for n in kinova.notes)


def test_model_command_text_says_what_the_realistic_plant_has(capsys):
    """The plain-text report shows the Panda's --realistic friction (Gaz et al. 2019's phi_1 of
    joint 4, 1.2794 N m, printed to 4 significant digits) beside the URDF's zero."""
    assert cli.main(["model", "panda", "--samples", "3"]) == 0
    out = capsys.readouterr().out
    assert "under --realistic" in out
    row = next(line for line in out.splitlines() if line.split()[:2] == ["panda_joint4", "mujoco"])
    assert row.split()[-1] == "1.279" and row.split()[3] == "0"  # realistic friction, URDF's


def test_model_command_text_names_no_absolute_path(capsys, monkeypatch, tmp_path):
    """The text report (pasted into issues, kept in notes) names the registry file, the URDF and
    the MuJoCo model by the package that provides them (the cache by ~), as --json does: no
    machine path, and no path climbing out of the working folder (../../venv/...)."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["model", "ur5", "--samples", "2"]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path) not in out and "../" not in out
    first = out.splitlines()[0]  # robot ur5  (registry:PATH)
    paths = [first.split("registry:")[1].rstrip(")")] + [
        line.split()[-1] for line in out.splitlines()
        if line.startswith(("  urdf ", "  MuJoCo model:"))]
    assert len(paths) == 3 and not any(os.path.isabs(p) for p in paths), paths
    assert paths[:2] == ["<manitrack>/robots/ur5.toml",
                         "<example-robot-data>/ur_description/urdf/ur5_robot.urdf"], paths
    assert paths[2].startswith(("~/.cache/manitrack/mjcf/", "$MANITRACK_CACHE/mjcf/")), paths


def test_an_edited_urdf_is_read_again(write_urdf, two_link_urdf):
    """In one session (a notebook, the Python API), load_robot after an edit of the URDF gives
    the edited model: nothing is cached."""
    path = write_urdf(two_link_urdf, "arm.urdf")
    before = load_robot(path)
    write_urdf(two_link_urdf.replace('<mass value="1.0"/>', '<mass value="3.0"/>'), "arm.urdf")
    after = load_robot(path)
    assert before.pin_model.inertias[2].mass == 1.0 and after.pin_model.inertias[2].mass == 3.0
