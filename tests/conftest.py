"""Shared fixtures.

* ``robot``: every robot of the registry (``robots/*.toml``), loaded once per session; a new TOML
  file gets every test that uses this fixture for free.
* ``ur5``, ``panda``: the two registry arms, loaded once per session.
* ``rng``: a seeded ``numpy.random.Generator``, fresh for each test (pass it on; never use the
  global numpy random state).
* ``write_urdf``: writes a URDF string into the test's tmp_path and returns its path.
* ``two_link_urdf``: the text of a small planar 2-link arm (revolute joints, with inertia, damping
  and limits), for fast tests on a model written inline.
* ``no_plots``: ``run``, ``compare`` and ``sweep`` in this process write no PNG plots (two
  thirds of a short run's time, 85 % of a small sweep's). For tests whose assertions are about
  arguments, refusals, tables or the summary's figures; the plots themselves are checked by the
  tests that do not use it (test_cli_tracking, test_pictures, test_adaptive, test_ee, and
  test_sweep's test_json_summary_table_plots_and_report).
* ``ray_instance``: the session's one local Ray instance (2 CPUs, ``ray.init`` about 4 s): the
  Ray engine runs on it and leaves it running; a CLI subprocess reaches it with ``--address``.

Hypothesis runs under the ``manitrack`` profile: derandomised (the same draws on every run and
machine, no example database written), no per-example deadline (a shared 2-core machine makes
timings noisy), 25 examples per test beyond the explicit ones (the property suite's cases are
many; each draw is cheap). ``HYPOTHESIS_PROFILE=thorough`` draws 500, not derandomised.

The MuJoCo conversion cache (``MANITRACK_CACHE``) points into a session temporary folder, so the
tests never read or write the user's ``~/.cache``.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from hypothesis import settings

from manitrack.model import load_robot, registry_names

settings.register_profile("manitrack", max_examples=25, deadline=None, derandomize=True,
                          database=None)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "manitrack"))


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MANITRACK_CACHE", str(tmp_path_factory.mktemp("manitrack-cache")))
        yield


@pytest.fixture(scope="session", params=registry_names())
def robot(request):
    """Each registry robot in turn (session-scoped: loaded once)."""
    return load_robot(request.param)


@pytest.fixture(scope="session")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="session")
def panda():
    return load_robot("panda")


@pytest.fixture
def no_plots(monkeypatch):
    monkeypatch.setattr("manitrack.report.plot_results", lambda folder, rollouts, more=None: [])
    monkeypatch.setattr("manitrack.sweep.output.write_plots", lambda out, spec, rows, pool=None: [])


@pytest.fixture(scope="session")
def ray_instance():
    ray = pytest.importorskip("ray", reason="the test extra installs ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
             runtime_env={"env_vars": {"OMP_WAIT_POLICY": "passive"}})
    yield ray
    ray.shutdown()


@pytest.fixture
def rng():
    return np.random.default_rng(20261203)


TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
    <visual><geometry><mesh filename="package://nowhere/link1.dae"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.2 0.01 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
    <collision><geometry><mesh filename="package://nowhere/link2.stl"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="50" velocity="3"/>
    <dynamics damping="0.2" friction="0.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="4"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
</robot>
"""


@pytest.fixture
def two_link_urdf() -> str:
    return TWO_LINK_URDF


@pytest.fixture
def write_urdf(tmp_path):
    def write(text: str, name: str = "robot.urdf"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


def _tree_link(name: str, mass: float) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0.2 0.01 0.02" rpy="0.3 0 0.1"/>'
        f'<mass value="{mass}"/><inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" '
        'izz="0.03"/></inertial></link>'
    )


def _tree_joint(name, parent, child, axis, xyz, jtype="revolute", damping=0.0) -> str:
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="0.1 0.2 0.3"/><axis xyz="{axis}"/>'
        '<limit lower="-2" upper="2" effort="10" velocity="2"/>'
        f'<dynamics damping="{damping}"/></joint>'
    )


#: A branching 5-joint tree whose joint order differs between Pinocchio (depth first, as the URDF
#: lists children) and MuJoCo (the URDF's joint order): Pinocchio has
#: (z_trunk, a_left, c_tip, d_wrist, b_right), MuJoCo (z_trunk, b_right, a_left, c_tip, d_wrist).
#: c_tip is prismatic; d_wrist carries an offset mass, so locking it at a value moves M(q).
TREE_URDF = (
    '<robot name="tree"><link name="base"/>'
    + _tree_link("trunk", 2.0)
    + _tree_link("left", 1.0)
    + _tree_link("right", 1.5)
    + _tree_link("tip", 0.5)
    + _tree_link("hand", 0.8)
    + _tree_joint("z_trunk", "base", "trunk", "0 0 1", "0 0 0.1", damping=0.3)
    + _tree_joint("b_right", "trunk", "right", "1 0 0", "0 -0.1 0", damping=0.2)
    + _tree_joint("a_left", "trunk", "left", "0 1 0", "0 0.1 0", damping=0.1)
    + _tree_joint("c_tip", "left", "tip", "0 0 1", "0.3 0 0", jtype="prismatic", damping=0.4)
    + _tree_joint("d_wrist", "tip", "hand", "0.6 0 0.8", "0.1 0 0.05")
    + "</robot>"
)


@pytest.fixture
def tree_urdf() -> str:
    return TREE_URDF


@pytest.fixture(scope="module")
def each_robot_loaded_once(request):
    """For a module whose tests load the same robots again (load_robot reads the files at each
    call): its load_robot and prepare()'s give one model per robot and options, module-wide."""
    real, loaded = load_robot, {}

    def once(spec, **kw):
        key = (str(spec), repr(sorted(kw.items())))
        if key not in loaded:
            loaded[key] = real(spec, **kw)
        return loaded[key]

    with pytest.MonkeyPatch.context() as mp:
        for module in (sys.modules["manitrack.cases.arm"], request.module):
            mp.setattr(module, "load_robot", once)
        yield
