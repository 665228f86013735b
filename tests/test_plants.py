"""The plant interface on both plants: reset, step, validation, views, options, damping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from manitrack import plants
from manitrack.errors import ConfigurationError
from manitrack.model import load_robot
from manitrack.plants import MujocoPlant, PinocchioPlant, PlantState
from manitrack.plants.mjcf import build_mjcf

PLANTS = {
    "mujoco": lambda robot, **kw: MujocoPlant(robot, **kw),
    "pinocchio": lambda robot, **kw: PinocchioPlant(robot, **kw),
}


@pytest.fixture(params=sorted(PLANTS))
def make_plant(request):
    return PLANTS[request.param]


def test_public_names_resolve():
    for name in plants.__all__:
        assert getattr(plants, name) is not None


def test_interface(robot, make_plant, rng):
    plant = make_plant(robot, dt=2e-3)
    assert (plant.nq, plant.nv, plant.dt) == (robot.nq, robot.nv, 2e-3)
    v0 = rng.uniform(-0.5, 0.5, robot.nv)
    s0 = plant.reset(robot.q_home, v0)
    assert isinstance(s0, PlantState)
    assert s0.t == 0.0 and plant.time == 0.0
    np.testing.assert_array_equal(s0.q, robot.q_home)
    np.testing.assert_array_equal(s0.v, v0)
    s1 = plant.step(np.zeros(robot.nv))
    assert s1.t == pytest.approx(2e-3, abs=1e-15) and plant.time == s1.t
    assert not np.array_equal(s1.q, s0.q)  # it moved (v0 != 0, gravity on)


def test_state_is_a_copy(ur5, make_plant):
    plant = make_plant(ur5)
    plant.reset(ur5.q_home)
    s = plant.state
    s.q[:] = 0.0
    s.v[:] = 7.0
    np.testing.assert_array_equal(plant.state.q, ur5.q_home)
    np.testing.assert_array_equal(plant.state.v, np.zeros(ur5.nv))


@pytest.mark.parametrize(
    "torque, match",
    [
        (np.zeros(5), r"shape \(5,\)"),
        (np.zeros(7), r"shape \(7,\)"),
        ([0.0] * 5, r"shape \(5,\)"),
        (np.array([0.0, np.nan, 0, 0, 0, 0]), r"not finite at index \[1\]"),
        (np.array([0.0, 0, 0, 0, 0, np.inf]), r"not finite at index \[5\]"),
        (np.array([0.0, 0, -np.inf, 0, 0, np.inf]), "not finite"),
    ],
)
def test_bad_torque_raises_and_leaves_state(ur5, make_plant, rng, torque, match):
    plant = make_plant(ur5)
    plant.reset(ur5.q_home, rng.uniform(-1, 1, ur5.nv))
    plant.step(np.ones(ur5.nv))
    before = plant.state
    with pytest.raises(ConfigurationError, match=match):
        plant.step(torque)
    with pytest.raises(ConfigurationError, match=match):
        plant.step_inplace(torque)
    after = plant.state
    assert after.t == before.t
    np.testing.assert_array_equal(after.q, before.q)
    np.testing.assert_array_equal(after.v, before.v)
    # and the plant carries on exactly as a twin started at that state that never saw it
    twin = make_plant(ur5)
    twin.reset(before.q, before.v)
    expected = twin.step(np.ones(ur5.nv))
    got = plant.step(np.ones(ur5.nv))
    np.testing.assert_allclose(got.q, expected.q, rtol=0, atol=1e-14)  # same arithmetic
    np.testing.assert_allclose(got.v, expected.v, rtol=0, atol=1e-12)


def test_finite_torque_with_overflowing_sum_is_accepted(ur5, make_plant):
    # the plants' fast torque check tests that the sum is finite; a finite torque whose sum
    # overflows must fall back to the full check and pass, not be rejected
    plant = make_plant(ur5)
    big = np.array([1e308, 1e308, 0, 0, 0, 0])
    with np.errstate(over="ignore"):
        assert not np.isfinite(big.sum())
    np.testing.assert_array_equal(plant.check_torque(big), big)
    with pytest.raises(ConfigurationError, match="not finite"):
        plant.check_torque(np.array([1e308, -np.inf, 0, 0, 0, 0]))


def test_mujoco_does_not_silently_reset_a_diverging_state(ur5):
    # MuJoCo's auto-reset (to qpos0 on a bad acceleration) is disabled: the blow-up stays visible
    plant = MujocoPlant(ur5)
    plant.reset(ur5.q_home)
    for _ in range(3):
        s = plant.step(np.full(ur5.nv, 1e200))  # finite, absurd torque [N m]
    assert not np.all(np.isfinite(s.q)) or np.abs(s.q).max() > 1e100
    assert s.t == pytest.approx(3e-3, abs=1e-15)


def test_list_and_int_torques_accepted(ur5, make_plant):
    a, b = make_plant(ur5), make_plant(ur5)
    a.reset(ur5.q_home)
    b.reset(ur5.q_home)
    sa = a.step([1, 0, 0, 0, 0, 0])
    sb = b.step(np.array([1.0, 0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(sa.q, sb.q)


def test_reset_validates(ur5, make_plant):
    plant = make_plant(ur5)
    with pytest.raises(ConfigurationError, match=r"expected \(6,\)"):
        plant.reset(np.zeros(5))
    with pytest.raises(ConfigurationError, match="outside the joint limits"):
        plant.reset(ur5.q_home + 100.0)
    with pytest.raises(ConfigurationError, match=r"v has shape \(3,\)"):
        plant.reset(ur5.q_home, np.zeros(3))
    with pytest.raises(ConfigurationError, match="v is not finite"):
        plant.reset(ur5.q_home, np.full(6, np.nan))
    # check_limits=False lets a run start outside the limits (neither plant enforces them)
    plant.reset(ur5.q_home + 100.0, check_limits=False)


def test_options_validated(ur5):
    with pytest.raises(ConfigurationError, match=r"\(--integrator\) 'rk45' is not one of "
                       "MujocoPlant's: choose from euler, implicitfast, rk4"):
        MujocoPlant(ur5, integrator="rk45")
    with pytest.raises(ConfigurationError, match="choose from semi-implicit-euler, rk4$"):
        PinocchioPlant(ur5, integrator="euler")
    for bad in (0.0, -1e-3, np.nan):
        with pytest.raises(ConfigurationError, match="dt must be a positive"):
            MujocoPlant(ur5, dt=bad)
        with pytest.raises(ConfigurationError, match="dt must be a positive"):
            PinocchioPlant(ur5, dt=bad)


@pytest.mark.parametrize("name", ["mujoco", "pinocchio"])
def test_step_inplace_and_views(panda, rng, name):
    a, b = PLANTS[name](panda), PLANTS[name](panda)
    v0 = rng.uniform(-1, 1, panda.nv)
    a.reset(panda.q_home, v0)
    b.reset(panda.q_home, v0)
    q_view, v_view = a.q_view, a.v_view
    with pytest.raises(ValueError):
        q_view[0] = 1.0  # read-only
    for _ in range(10):
        tau = rng.uniform(-1, 1, panda.nv)
        a.step_inplace(tau)
        s = b.step(tau)
    np.testing.assert_array_equal(q_view, s.q)  # the same view, refreshed in place
    np.testing.assert_array_equal(v_view, s.v)
    assert a.time == s.t


def test_continuous_joints(make_plant, rng):
    robot = load_robot("double_pendulum_continuous")
    plant = make_plant(robot)
    q0 = robot.from_angles([3.0, -3.1])  # near the +-pi seam, where a naive angle map breaks
    plant.reset(q0, rng.uniform(-2, 2, 2))
    for _ in range(200):
        s = plant.step(np.zeros(2))
    assert s.q.shape == (4,) and s.v.shape == (2,)
    # (cos, sin) pairs stay unit to round-off
    np.testing.assert_allclose(s.q[0::2] ** 2 + s.q[1::2] ** 2, 1.0, atol=1e-12)
    np.testing.assert_array_equal(plant.q_view, s.q)


def test_gravity_off_rest_stays_at_rest(panda, make_plant):
    plant = make_plant(panda, gravity=False)
    plant.reset(panda.q_home)
    for _ in range(50):
        s = plant.step(np.zeros(panda.nv))
    np.testing.assert_array_equal(s.v, 0.0)  # no force at all: exactly zero
    falling = make_plant(panda, gravity=True)
    falling.reset(panda.q_home)
    for _ in range(50):
        s = falling.step(np.zeros(panda.nv))
    assert np.abs(s.v).max() > 1e-2  # gravity on: it falls (tens of mrad/s after 50 ms)


def _implied_damping_force(plant, robot, q, v, tau):
    """-D v recovered from one semi-implicit Euler step: (M + h D)(v+ - v)/h - (tau - h(q, v))."""
    plant.reset(q, v, check_limits=False)
    v_next = plant.step(tau).v
    h = plant.dt
    M = robot.mass_matrix(q) + h * np.diag(np.array(list(plant.applied.damping.values())))
    return M @ (v_next - v) / h - (tau - robot.bias(q, v))


@pytest.mark.parametrize("name", ["mujoco", "pinocchio"])
def test_damping_reproduces_urdf_dv(panda, tree_urdf, write_urdf, rng, name):
    tree = load_robot(write_urdf(tree_urdf))
    for robot in (panda, tree):
        on = PLANTS[name](robot, urdf_dynamics=True)
        off = PLANTS[name](robot, urdf_dynamics=False)
        assert list(on.applied.damping.values()) == robot.damping.tolist()
        assert not any(off.applied.damping.values())
        assert robot.damping.max() > 0  # both test robots have URDF damping
        q = robot.random_configuration(rng)
        v = rng.uniform(-2, 2, robot.nv)
        tau = rng.uniform(-1, 1, robot.nv)
        f_on = _implied_damping_force(on, robot, q, v, tau)
        f_off = _implied_damping_force(off, robot, q, v, tau)
        Dv = robot.damping * v
        # the solve and the finite difference of one step lose ~ eps ||M a|| / ||D v|| of
        # accuracy: 1e-8 relative to ||D v|| (D v ~ 1e-3 N m on the Panda) is far above that
        np.testing.assert_allclose(f_on, -Dv, rtol=0, atol=1e-8 * np.linalg.norm(Dv) + 1e-12)
        np.testing.assert_allclose(f_off, 0.0, atol=1e-8 * np.linalg.norm(Dv) + 1e-12)


def test_mujoco_report_and_cache(panda, tmp_path, monkeypatch):
    monkeypatch.setenv("MANITRACK_CACHE", str(tmp_path))
    plant = MujocoPlant(panda)
    rep = plant.report()
    assert rep["engine"] == "mujoco" and rep["integrator"] == "euler"
    assert rep["damping"] == dict.fromkeys(panda.joint_names, 0.003)
    assert rep["friction"] == dict.fromkeys(panda.joint_names, 0.0)
    path = plant.mjcf.path
    assert path.parent == tmp_path / "mjcf" and path.is_file()
    assert not list(path.parent.glob("*.tmp"))  # atomic writes leave no temporaries
    xml = path.read_text()
    assert "<geom" not in xml and "mesh" not in xml  # inertial-only
    assert '<joint name="panda_finger_joint1"' not in xml  # welded
    # the cached MJCF loads on its own, with the arm's joints (rounded numbers: see mjcf.py)
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nv == 7 and {m.joint(i).name for i in range(m.njnt)} == set(panda.joint_names)
    # a second build reuses the file
    mtime = path.stat().st_mtime_ns
    assert build_mjcf(panda).path == path and path.stat().st_mtime_ns == mtime
    assert "panda_joint1" in plant.to_xml()


def test_mujoco_joint_limits_option(ur5):
    free = MujocoPlant(ur5)
    limited = MujocoPlant(ur5, joint_limits=True)
    assert not free.model.jnt_limited.any() and limited.model.jnt_limited.all()
    assert not free.applied.joint_limits and limited.applied.joint_limits


def test_bench_script_runs():
    # scripts use only the public API; run it in a subprocess so it cannot rot (tiny run)
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_plants.py"
    out = subprocess.run(
        [sys.executable, str(script), "--robot", "ur5", "--steps", "50", "--repeats", "1"],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    assert "MujocoPlant.step / bare mj_step" in out and "PinocchioPlant.step (rk4)" in out
