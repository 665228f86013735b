"""SE(3) references: analytic body twist and its derivative, on a grid and one at a time."""

import numpy as np
import pytest

from manitrack.errors import TrajectoryError
from manitrack.geometry import se3
from manitrack.trajectories.attitude import attitude_reference
from manitrack.trajectories.pose import PoseReference, pose_reference


@pytest.mark.parametrize("name", ["rest", "spin", "tumble"])
def test_grid_matches_the_attitude_reference_and_single_samples(name):
    ref = pose_reference(name, speed=1.3)
    t = np.linspace(0.0, 4.0, 9)
    g = ref.sample(t)
    att = attitude_reference(name, speed=1.3)
    for i, ti in enumerate(t):
        a = att.sample(float(ti))
        assert np.allclose(g.r[i, :3, :3], a.r, atol=1e-13)
        assert np.allclose(g.r_dot[i, 3:], a.r_dot, atol=1e-13)
        assert np.allclose(g.r_ddot[i, 3:], a.r_ddot, atol=1e-13)
        s = ref.sample(float(ti))
        assert np.allclose(s.r, g.r[i]) and np.allclose(s.r_dot, g.r_dot[i])
        se3.check_pose(g.r[i])


@pytest.mark.parametrize("name", ["spin", "tumble"])
def test_body_twist_and_its_derivative_by_finite_differences(name):
    ref = pose_reference(name)
    h = 1e-5
    for t in (0.0, 0.9, 3.3):
        s, sp, sm = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
        xi_fd = (se3.log(se3.inverse(s.r) @ sp.r) - se3.log(se3.inverse(s.r) @ sm.r)) / (2 * h)
        # central differences: O(h^2) truncation, 1e-16/h rounding -> 1e-9
        assert np.allclose(s.r_dot, xi_fd, atol=1e-8)
        assert np.allclose(s.r_ddot, (sp.r_dot - sm.r_dot) / (2 * h), atol=1e-8)
    assert np.abs(ref.sample(np.linspace(0, 5, 50)).r_dot[:, :3]).max() > 0.1  # it moves


def test_bad_reference_input_is_refused():
    with pytest.raises(TrajectoryError, match="unknown attitude reference"):
        pose_reference("loop")
    with pytest.raises(TrajectoryError, match="finite"):
        PoseReference(attitude_reference("rest"), center=[0.0, np.nan, 0.0])
    with pytest.raises(TrajectoryError, match="AttitudeReference"):
        PoseReference("tumble")
