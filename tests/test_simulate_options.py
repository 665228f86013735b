"""The closed-loop runner's options: rates, mismatch and realism, each checked for its effect."""

from __future__ import annotations

import numpy as np
import pytest

from manitrack.controllers import make_controller
from manitrack.controllers.gains import natural_frequency_gains
from manitrack.errors import ConfigurationError, ManitrackError
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import Realism, simulate
from manitrack.trajectories import make_reference


@pytest.fixture(scope="module")
def setup(request):
    from manitrack.model import load_robot

    robot = load_robot("ur5")
    ref = make_reference("sine", robot, duration=1.0)
    ct = make_controller("computed-torque", robot,
                         natural_frequency_gains(robot, 20.0, 1.0, units="acceleration"))
    return robot, ref, ct


def test_several_plant_steps_per_control_period_hold_the_torque(setup):
    robot, ref, ct = setup
    ro = simulate(MujocoPlant(robot, dt=2.5e-4), ct, ref, duration=0.5, dt_control=1e-3)
    assert len(ro) == 501 and np.isclose(ro.t[1] - ro.t[0], 1e-3)
    assert ro.meta["dt_plant"] == 2.5e-4
    # a 4x finer plant step still tracks at the (control-rate) discretisation floor
    assert np.abs(ro.e).max() < 1e-3
    with pytest.raises(ConfigurationError, match="divide"):
        simulate(MujocoPlant(robot, dt=3e-4), ct, ref, duration=0.5, dt_control=1e-3)


def test_saturation_clips_the_applied_torque_at_the_effort_limits(setup):
    robot, ref, ct = setup
    # a large initial error asks for more than the wrist's 28 N m
    q0 = robot.integrate(ref.sample(np.array([0.0])).r[0], np.full(robot.nv, 0.6))
    free = simulate(MujocoPlant(robot), ct, ref, duration=0.3, q0=q0)
    sat = simulate(MujocoPlant(robot), ct, ref, duration=0.3, q0=q0,
                   realism=Realism(saturate=True))
    lim = robot.effort_limit
    assert np.any(np.abs(free.torque) > lim)  # without saturation the law exceeds the limits
    assert np.all(np.abs(sat.torque) <= lim + 1e-12)
    assert np.any(np.isclose(np.abs(sat.torque), lim))


def test_delay_applies_the_previous_period_torque(setup):
    robot, ref, ct = setup
    ro = simulate(PinocchioPlant(robot), ct, ref, duration=0.2, realism=Realism(delay=True))
    # recompute what the law asked for at each sample from the logged state
    kernel = ct.bind(ro.r, ro.r_dot, ro.r_ddot)
    asked = np.array([kernel(i, ro.q[i], ro.v[i]) for i in range(len(ro))])
    np.testing.assert_allclose(ro.torque[1:], asked[:-1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ro.torque[0], asked[0], rtol=1e-12)  # nothing older at t = 0


def test_measurement_noise_is_seeded_and_changes_the_run(setup):
    robot, ref, ct = setup
    noise = Realism(noise_q=1e-3, noise_qdot=1e-2)

    def run(seed):
        return simulate(MujocoPlant(robot), ct, ref, duration=0.3, realism=noise,
                        rng=np.random.default_rng(seed))

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a.q, b.q)  # same seed, same run
    assert np.abs(a.q - c.q).max() > 1e-6  # another seed, another run
    clean = simulate(MujocoPlant(robot), ct, ref, duration=0.3)
    # noise of 1e-3 rad feeds through Kp: the error grows well above the 1e-4 floor
    assert np.abs(a.e).max() > 3 * np.abs(clean.e).max()
    with pytest.raises(ManitrackError, match="seeded rng"):
        simulate(MujocoPlant(robot), ct, ref, duration=0.3, realism=noise)


def test_payload_on_the_mujoco_plant_matches_pinocchio_with_payload(setup, rng):
    robot, _, _ = setup
    plant = MujocoPlant(robot, payload_kg=2.0)
    heavy = robot.with_payload(2.0)
    for _ in range(5):
        q = robot.random_configuration(rng)
        v = rng.normal(size=robot.nv)
        # both engines' rigid-body algorithms in double precision: 1e-12 relative
        np.testing.assert_allclose(plant.mass_matrix(q), heavy.mass_matrix(q), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(plant.bias(q, v), heavy.bias(q, v), rtol=1e-12, atol=1e-10)
    assert not np.allclose(plant.mass_matrix(q), robot.mass_matrix(q), rtol=1e-3)


def test_an_unknown_payload_leaves_a_gravity_error_the_same_on_both_plants(setup):
    """The payload is in the plant only: the same run on the two plants gives the same error."""
    from manitrack.cases.arm import Experiment, run_experiment

    runs = {p: run_experiment(Experiment(robot="ur5", plant=p, payload=2.0, duration=1.0,
                                         controllers=("computed-torque",), initial_error=0.0))
            for p in ("mujoco", "pinocchio")}
    e_mj = runs["mujoco"]["computed-torque"].e
    e_pin = runs["pinocchio"]["computed-torque"].e
    assert np.abs(e_mj).max() > 1e-3  # the payload is felt
    # same model, same semi-implicit Euler scheme: the engines agree to integration rounding
    np.testing.assert_allclose(e_mj, e_pin, atol=1e-8)


def test_inertia_scale_changes_only_the_controller_model():
    from manitrack.cases.arm import Experiment, prepare

    setup = prepare(Experiment(robot="ur5", inertia_scale=0.5, duration=1.0))
    q = setup.robot.q_home
    np.testing.assert_allclose(setup.controller_robot.mass_matrix(q),
                               0.5 * setup.robot.mass_matrix(q), rtol=1e-12)
    assert setup.robot.link_masses()["shoulder_pan_joint"] == 3.7  # the URDF's value


class _NaNAfter:
    """Wraps a real law; its torque turns NaN from control step ``k`` on."""

    def __init__(self, inner, k):
        self.inner, self.k = inner, k
        self.robot, self.name = inner.robot, "nan-after"
        self.error_function, self.transport = inner.error_function, inner.transport
        self.space, self.kinetic_batch = inner.space, inner.kinetic_batch

    def bind(self, r, r_dot, r_ddot):
        kernel = self.inner.bind(r, r_dot, r_ddot)
        return lambda i, q, v: kernel(i, q, v) * (np.nan if i >= self.k else 1.0)

    def metric_batch(self, qs):
        return self.inner.metric_batch(qs)

    def describe(self):
        return {"controller": self.name}


@pytest.mark.parametrize("plant_cls", [MujocoPlant, PinocchioPlant])
@pytest.mark.parametrize("realism", [Realism(), Realism(saturate=True)])
def test_a_non_finite_torque_stops_the_run_and_keeps_the_log_before_it(setup, plant_cls,
                                                                       realism):
    robot, ref, ct = setup
    ro = simulate(plant_cls(robot), _NaNAfter(ct, 37), ref, duration=0.5, realism=realism)
    assert ro.diverged and "non-finite torque" in ro.meta["reason"]
    assert "t = 0.0370 s" in ro.meta["reason"]
    assert len(ro) == 38  # every row up to and including the step that went bad
    assert np.all(np.isfinite(ro.q)) and np.all(np.isfinite(ro.torque[:37]))
    with pytest.raises(Exception, match="diverged"):
        simulate(plant_cls(robot), _NaNAfter(ct, 37), ref, duration=0.5, realism=realism,
                 raise_on_divergence=True)
