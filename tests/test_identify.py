"""manitrack identify: recovery from synthetic RNEA logs on the UR5, the results folder, the
identified URDF read back, the excitation design, and the refusals."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

from manitrack.cli import main
from manitrack.identify import JointLog, Options, design_excitation, identify, read_log
from manitrack.identify.estimate import consistent, to_log_cholesky
from manitrack.model import load_robot
from manitrack.trajectories.joint import FourierSeries

VS = 0.01  # [rad/s] the smooth sign's velocity, as Options' default
FV, FC, OFFSET = 0.4, 0.6, 0.3  # true viscous [N m s/rad], Coulomb [N m], offset [N m]


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def synthetic(robot, truth, *, duration=10.0, rate=500.0, seed=1, offset=0.0, moving=None,
              friction=True, stiction=0.0):
    """A log from Pinocchio's RNEA of ``truth`` along a random Fourier motion, plus viscous
    and Coulomb friction and a torque offset; q noise 1e-5 rad. ``stiction`` [rad/s]: the
    Coulomb torque is FC clip(v / stiction, -1, 1) instead, as MuJoCo's soft frictionloss
    constraint at low speed."""
    rng = np.random.default_rng(seed)
    series = FourierSeries.random(robot, rng, amplitude=0.6, n_harmonics=4,
                                  base_frequency_hz=0.2, duration=duration)
    t = np.arange(0.0, duration, 1.0 / rate)
    q, v, a = series.angles(t)
    if moving is not None:  # only these joints move
        still = np.setdiff1d(np.arange(robot.nv), moving)
        q[:, still], v[:, still], a[:, still] = q[0, still], 0.0, 0.0
    tau = np.array([truth.inverse_dynamics(robot.from_angles(x), y, z)
                    for x, y, z in zip(q, v, a, strict=True)])
    sign = np.clip(v / stiction, -1.0, 1.0) if stiction else np.tanh(v / VS)
    tau += (FV * v + FC * sign if friction else 0.0) + offset
    return t, q + rng.normal(0.0, 1e-5, q.shape), tau


def write_csv(path, t, q, tau, names=None):
    n = q.shape[1]
    cols = ["t", *(f"q_{names[i] if names else i + 1}" for i in range(n)),
            *(f"tau_{i + 1}" for i in range(n))]
    np.savetxt(path, np.column_stack([t, q, tau]), delimiter=",", header=",".join(cols),
               comments="")
    return path


def test_log_cholesky_round_trip(ur5):
    """to_log_cholesky inverts pin.LogCholeskyParameters on every UR5 link (1e-9: the
    Cholesky factor's rounding on parameters of order 1e-3..10)."""
    for j in range(1, ur5.pin_model.njoints):
        pi = ur5.pin_model.inertias[j].toDynamicParameters()
        back = pin.LogCholeskyParameters(to_log_cholesky(pi)).toDynamicParameters()
        assert np.allclose(back, pi, rtol=1e-9, atol=1e-12)
        assert consistent(pi)
    assert not consistent(np.array([1.0, 0, 0, 0, -1.0, 0, 1.0, 0, 0, 1.0]))  # Ixx < 0


def test_recovers_friction_and_model(ur5):
    """All parameters from a 10 s RNEA log of the UR5 + 1 kg payload: the held-out torque is
    predicted far better than by the URDF (which lacks payload and friction), every body is
    physically consistent and the friction terms come back."""
    t, q, tau = synthetic(ur5, ur5.with_payload(1.0))
    log = JointLog(t, q, None, tau, "synthetic", manitrack=True)
    res = identify(ur5, log, Options(cutoff_hz=8.0), np.random.default_rng(0))
    rmse, nominal = res.rmse(res.predicted)["overall"], res.rmse(res.nominal)["overall"]
    assert res.physically_consistent
    assert rmse < 0.05 * nominal, (rmse, nominal)
    # 15%: the filter's error on the smooth sign near v = 0 and q noise differentiated twice
    assert np.allclose(res.theta[res.layout.term("viscous")], FV, rtol=0.15)
    assert np.allclose(res.theta[res.layout.term("coulomb")], FC, rtol=0.15)
    assert np.all(res.std > 0) and np.isfinite(res.condition_number)


def test_slow_rows_are_not_fitted(ur5):
    """Coulomb friction that is linear below 0.1 rad/s (a stiction-like phase the model's
    tanh(v / v_s) does not describe): the default fit, on rows above --min-velocity and without
    the outliers, recovers the friction; fitting every row (--min-velocity 0) errs more."""
    t, q, tau = synthetic(ur5, ur5, stiction=0.1)
    log = JointLog(t, q, None, tau, "synthetic", manitrack=True)
    errors = []
    for vmin in (0.2, 0.0):
        res = identify(ur5, log, Options(cutoff_hz=8.0, min_velocity=vmin),
                       np.random.default_rng(0))
        fv, fc = (res.theta[res.layout.term(k)] for k in ("viscous", "coulomb"))
        errors.append(max(np.max(np.abs(fv / FV - 1)), np.max(np.abs(fc / FC - 1))))
    # 5%: ten times the error measured (0.5%; 42% when every row is fitted)
    assert res.info["rows_slow"] == 0 and errors[0] < 0.05, errors
    assert errors[1] > 5 * errors[0], errors


def test_csv_whose_integer_columns_turn_float_after_the_first_block(ur5, tmp_path):
    """pyarrow infers a column's type from the first block (1 MB): integers there, then a
    0.5, still read (the columns are read as floats)."""
    n = 100_000  # about 2.6 MB of rows
    lines = ["t," + ",".join(f"q_{i}" for i in range(1, 7)) + ","
             + ",".join(f"tau_{i}" for i in range(1, 7))]
    lines += [f"{k}," + ",".join(["0"] * 12) for k in range(n)]
    lines.append(f"{n - 0.5}," + ",".join(["0.5"] * 12))
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    log = read_log(tmp_path / "log.csv", ur5)
    assert log.t[-1] == n - 0.5 and np.all(log.q[-1] == 0.5) and len(log.t) == n + 1


def test_cli_csv_gaps_offsets_and_urdf_read_back(ur5, tmp_path):
    """A CSV with joint names, jittered time and a gap; offsets identified (on for a CSV);
    identified.urdf loads back with the identified bodies, damping, friction and armature, and
    a run's --model-urdf gives the controllers that model."""
    t, q, tau = synthetic(ur5, ur5, duration=14.0, offset=OFFSET)
    rng = np.random.default_rng(3)
    t = t + rng.uniform(-2e-4, 2e-4, t.shape)  # non-uniform sampling (step 2 ms +- 10%)
    keep = (t < 6.0) | (t > 6.5)  # a 0.5 s gap
    csv = write_csv(tmp_path / "log.csv", t[keep], q[keep], tau[keep], ur5.joint_names)
    out = tmp_path / "ident"
    assert main(["identify", "--robot", "ur5", "--log", str(csv), "--out", str(out),
                 "--cutoff", "8"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pieces"] == 2 and summary["offset"] is True
    assert summary["physically_consistent"] is True
    assert (summary["heldout_torque_rmse_Nm"]["overall"]
            < 0.1 * summary["nominal_heldout_torque_rmse_Nm"]["overall"])
    rows = [line.split(",") for line in (out / "parameters.csv").read_text().splitlines()[1:]]
    offsets = [float(r[3]) for r in rows if r[1] == "offset"]
    assert np.allclose(offsets, OFFSET, atol=0.1), offsets  # 0.1 N m: a third of the offset
    assert (out / "torque_fit.png").stat().st_size > 1000
    model = load_robot(str(out / "identified.urdf"))
    viscous = [float(r[3]) for r in rows if r[1] == "viscous"]
    assert np.allclose(model.damping, viscous, rtol=1e-6)
    armature = [float(r[3]) for r in rows if r[1] == "armature"]
    assert np.allclose(model.armature, armature, rtol=1e-6, atol=1e-12)  # read back
    masses = {r[0]: float(r[3]) for r in rows if r[1] == "mass"}
    assert np.allclose(list(model.link_masses().values()), list(masses.values()), rtol=1e-6)
    assert main(["identify", "--robot", "ur5", "--log", str(csv), "--out", str(out)]) == 2

    from manitrack.cases.arm import Experiment, load_experiment_file, prepare, run_experiment

    (out.parent / "exp.toml").write_text('model_urdf = "ident/identified.urdf"\n')
    keys = load_experiment_file(out.parent / "exp.toml")  # read beside the file
    exp = Experiment(robot="ur5", controllers=("computed-torque",), duration=0.05, **keys)
    setup = prepare(exp)
    assert np.allclose(setup.controller_robot.damping, viscous, rtol=1e-6)
    assert not np.allclose(setup.robot.damping, viscous)
    assert run_experiment(exp, setup=setup)["computed-torque"].t[-1] > 0.04
    # an inertia scaling beside a model of its own is not applied, and the run records so
    scaled = prepare(dataclasses.replace(exp, inertia_scale=0.9))
    assert scaled.experiment.inertia_scale == 1.0
    assert np.allclose(scaled.controller_robot.damping, viscous, rtol=1e-6)


def test_payload_mode(ur5):
    """--params payload recovers a 1.5 kg payload's mass within 2% and its centre of mass."""
    offset = np.array([0.0, 0.0, 0.05])  # [m] in the end-effector frame
    truth = ur5.with_payload(1.5, offset)
    t, q, tau = synthetic(ur5, truth, seed=4, friction=False)  # the URDF's: no friction
    res = identify(ur5, JointLog(t, q, None, tau, "synthetic", manitrack=True),
                   Options(params="payload", cutoff_hz=8.0), np.random.default_rng(0))
    mass = res.theta[0]
    assert abs(mass / 1.5 - 1) < 0.02, mass
    assert np.allclose(res.theta[1:4] / mass, offset, atol=0.01)  # 1 cm
    assert res.physically_consistent


def test_design_starts_at_rest_inside_limits(ur5):
    """A short design (few iterations): at rest at t = 0 and inside every limit."""
    from manitrack.trajectories.joint import check_limits

    series = design_excitation(ur5, duration=6.0, rng=np.random.default_rng(0), iterations=2)
    s = series.sample(np.array([0.0]))
    assert np.allclose(s.r_dot, 0.0, atol=1e-12) and np.allclose(s.r_ddot, 0.0, atol=1e-12)
    check_limits(ur5, series.sample(np.linspace(0.0, 6.0, 601)))
    from manitrack.identify.design import excitation_table
    from manitrack.identify.output import excitation_csv

    header, rows = excitation_table(ur5, series)  # excitation.csv: t, q_1..q_6 at 100 Hz
    lines = excitation_csv(header, rows).decode().splitlines()
    assert lines[0] == "t,q_1,q_2,q_3,q_4,q_5,q_6" and len(lines) == 602
    last = np.array(lines[-1].split(","), float)
    assert last[0] == 6.0 and np.allclose(last[1:], series.angles(np.array([6.0]))[0][0])


@pytest.mark.parametrize("case, needle", [
    ("joints", "lacks q_6"),
    ("names", "the table has q_elbow, q_shoulder"),
    ("time", "time does not increase"),
    ("nan", "not finite"),
    ("short", "too short"),
    ("still", "unidentifiable from it"),
    ("slow", "faster than --min-velocity"),
    ("frame", "has no such frame"),
])
def test_refusals(ur5, tmp_path, capsys, case, needle):
    """Bad logs are refused before any work, rc 2, with the problem and the fix named."""
    t, q, tau = synthetic(ur5, ur5, duration=3.0 if case == "short" else 10.0,
                          moving=[0] if case == "still" else None)
    if case == "time":
        t[100] = t[99]
    if case == "nan":
        tau[50, 2] = np.nan
    if case == "joints":
        q, tau = q[:, :5], tau[:, :5]
    names = ("shoulder", "elbow", *ur5.joint_names[2:]) if case == "names" else None
    csv = write_csv(tmp_path / "log.csv", t, q, tau, names)
    extra = {"frame": ["--params", "payload", "--frame", "nope"],
             "slow": ["--min-velocity", "100"]}.get(case, [])
    rc = main(["identify", "--robot", "ur5", "--log", str(csv), "--out",
               str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_read_log_refuses_other_robot_npz(ur5, tmp_path):
    from manitrack.rollout import Rollout

    n = 5
    ro = Rollout(arrays={"t": np.arange(n) * 1e-3, "q": np.zeros((n, 7)), "v": np.zeros((n, 7)),
                         "torque": np.zeros((n, 7))}, meta={})
    ro.save(tmp_path / "x.npz")
    with pytest.raises(Exception, match="has 6 coordinates"):
        read_log(tmp_path / "x.npz", ur5)


def test_results_folder_and_parquet_logs(ur5, tmp_path):
    """A manitrack results folder (--run picks the law) and a Parquet table read like the CSV;
    a folder of several runs without --run is refused, naming them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from manitrack.results import ResultsWriter
    from manitrack.rollout import Rollout

    t, q, tau = synthetic(ur5, ur5, duration=2.0)
    v = np.gradient(q, t, axis=0)
    ro = Rollout(arrays={"t": t, "q": q, "v": v, "torque": tau},
                 meta={"experiment": {"plant_damping": False, "payload": 0.0}})
    with ResultsWriter(tmp_path / "rec") as w:
        runs = [{"label": law, "file": w.save_rollout(law, ro)} for law in ("a", "b")]
        w.commit({"command": "compare", "runs": runs})
    with pytest.raises(Exception, match="holds 2 runs"):
        read_log(tmp_path / "rec", ur5)
    log = read_log(tmp_path / "rec", ur5, run="b")
    assert log.manitrack and np.array_equal(log.tau, tau) and log.plant["payload"] == 0.0
    table = {"t": t, **{f"q_{i + 1}": q[:, i] for i in range(6)},
             **{f"tau_{n}": tau[:, i] for i, n in enumerate(ur5.joint_names)}}
    pq.write_table(pa.table(table), tmp_path / "log.parquet")
    log = read_log(tmp_path / "log.parquet", ur5)
    assert not log.manitrack and np.array_equal(log.q, q) and log.v is None


@pytest.mark.slow
def test_bench_script_runs():
    """scripts/bench_identify.py runs (a 10 s excitation, one design iteration) and reports
    a physically consistent fit better than the URDF's model."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_identify.py"
    proc = subprocess.run([sys.executable, str(script), "--robots", "ur5", "--duration", "10",
                           "--design-iterations", "1"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["consistent"] and out["ratio_to_nominal"] < 0.2, out
    assert abs(out["payload_2.5kg_error"]) < 0.02, out


def test_cli_overwrite_replaces_its_own_results(tmp_path, capsys, monkeypatch):
    """--out that holds results: refused without --overwrite (before any work), replaced
    with it (the writer was claimed without --overwrite and refused it after the design)."""
    import functools

    import manitrack.identify as identify_api

    # the folder handling is under test, not the design: one optimiser iteration (of 40)
    design = functools.partial(identify_api.design_excitation, iterations=1)
    monkeypatch.setattr(identify_api, "design_excitation", design)
    cmd = ["identify", "--robot", "ur5", "--design", "--duration", "5", "--out",
           str(tmp_path / "exc")]
    assert main(cmd) == 0
    assert main(cmd) == 2 and "pass --overwrite" in capsys.readouterr().err
    assert main([*cmd, "--overwrite"]) == 0, capsys.readouterr().err
    assert (tmp_path / "exc" / "excitation.csv").is_file()
