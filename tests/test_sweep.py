"""``manitrack sweep``: sweep files, the lockstep engine against the serial runner, resume, Ray."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from manitrack.cases.arm import run_experiment
from manitrack.cli import main
from manitrack.errors import ManitrackError
from manitrack.rollout import Rollout
from manitrack.sweep import engine, output
from manitrack.sweep.lockstep import PAYLOAD_KEY as P
from manitrack.sweep.run import run_sweep
from manitrack.sweep.spec import load_sweep

REPO = Path(__file__).resolve().parents[1]


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(path: Path) -> list[dict]:
    return pq.read_table(path).to_pylist()


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    """Row by row, cell by cell; NaN equals NaN (pyarrow's Table.equals says it does not)."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        if ra.keys() != rb.keys():
            return False
        for k in ra:
            x, y = ra[k], rb[k]
            if not (x == y or (isinstance(x, float) and isinstance(y, float)
                               and math.isnan(x) and math.isnan(y))):
                return False
    return True


BASE = """
[base]
robot = "ur5"
controllers = ["augmented-pd", "computed-torque"]
duration = 0.3
"""


@pytest.mark.parametrize("body, words", [
    ("[grid]\ninertia_scael = [1.0]", ["inertia_scael", "Did you mean 'inertia_scale'"]),
    ("[grid]\ninertia_scale = []", ["inertia_scale", "empty"]),
    ("[grid]\ninertia_scale = 1.0", ["inertia_scale", "list"]),
    ("[sweep]\ndraws = 2\n[random]\ninertia_scale = { unifrom = [0.9, 1.1] }",
     ["unifrom", "Did you mean 'uniform'"]),
    ("[sweep]\ndraws = 2\n[random]\nnoise_q = { log-uniform = [0.0, 1e-3] }",
     ["noise_q", "low > 0"]),
    ("[random]\nomega_n = { uniform = [10.0, 20.0] }", ["draws"]),
    # a name is the folder results/sweep-<name>: one that climbs out of it is refused
    ("[sweep]\nname = \"../../elsewhere\"", ["'../../elsewhere'", "plain name", "--out"]),
    # a normal draw of a payload goes negative in 8 draws: the key is named
    (f"[sweep]\ndraws = 8\n[random]\n{P} = {{ normal = [0.0, 1.0] }}", [P, "run"]),
    # a reference that leaves the joint limits: the run and the swept value are named
    ("[grid]\ntrajectory_params = { frequency_hz = [0.5, 2.0] }",
     ["trajectory_params.frequency_hz=2", "before simulating", "velocity"]),
])
def test_bad_sweep_files_are_refused_before_any_run(tmp_path, body, words):
    path = _write(tmp_path, BASE + body.replace("[base]\n", ""))
    out = tmp_path / "out"
    with pytest.raises(ManitrackError) as err:
        run_sweep(load_sweep(path), out, progress=False)
    for w in words:
        assert w in str(err.value)
    assert not out.exists()  # nothing ran, nothing was written


def test_unknown_base_key_and_cli_exit_code(tmp_path, capsys):
    path = _write(tmp_path, "[base]\nrobto = 'ur5'\n")
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "robto" in err and "Did you mean 'robot'" in err


def test_points_seeds_and_run_count(tmp_path):
    spec = load_sweep(_write(tmp_path, BASE + """
[sweep]
seed = 4
draws = 3
[grid]
inertia_scale = [0.9, 1.1]
[random]
omega_n = { log-uniform = [15.0, 25.0] }
"""))
    runs = spec.runs()
    assert spec.n_runs == len(runs) == 2 * 3 * 2
    # the laws of one point share its settings and seed; the draws differ
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        assert a.point == b.point and (a.law, b.law) == ("augmented-pd", "computed-torque")
    seeds = {r.point["seed"] for r in runs}
    assert len(seeds) == 3  # one per draw, shared across the grid
    assert all(15.0 <= r.experiment.omega_n <= 25.0 for r in runs)
    again = load_sweep(tmp_path / "s.toml")
    assert [r.point for r in again.runs()] == [r.point for r in runs]  # same seed, same draws


GRID = f"""
[base]
robot = "ur5"
controllers = ["augmented-pd", "computed-torque"]
duration = 0.4
[grid]
{P} = [0.0, 1.0]
inertia_scale = [0.8, 1.2]
noise_q = [0.0, 1e-4]
delay = [false, true]
[sweep]
chunk_size = 16
"""


# the Panda with the URDF's joint damping in the plant, compensated by the laws (h D a + D v)
PANDA = f"""
[base]
robot = "panda"
controllers = ["augmented-pd", "computed-torque", "pd-gravity"]
duration = 0.3
plant_damping = true
[grid]
{P} = [0.0, 0.7]
inertia_scale = [0.9, 1.1]
saturate = [false, true]
"""


@pytest.mark.parametrize("text, n", [(GRID, 32), (PANDA, 24)], ids=["ur5", "panda-damping"])
def test_lockstep_runs_equal_manitrack_run(tmp_path, text, n, no_plots):
    """Each lockstep run gives the trajectory of the serial runner (``manitrack run``) with the
    same settings, for every law under payload, inertia error, noise, delay, saturation and
    compensated damping. The lockstep engine evaluates the same formulas in another order
    (s x nominal RNEA instead of the scaled model's RNEA), so they agree to rounding, about
    1e-16 rad here; 1e-10 rad is the issue's bound."""
    spec = load_sweep(_write(tmp_path, text))
    out = tmp_path / "out"
    summary = run_sweep(spec, out, keep_logs=True, progress=False, workers=2)
    assert summary["engines"] == {"lockstep": n} and summary["ok"] == n
    rows = _rows(out / "table.parquet")
    for run, row in zip(spec.runs(), rows, strict=True):
        # the serial runner on this run's law alone (its other laws are other rows)
        ro = run_experiment(dataclasses.replace(run.experiment, controllers=(run.law,)))[run.law]
        log = Rollout.load(out / "logs" / engine.log_name(run.index))
        assert np.abs(log.q - ro.q).max() < 1e-10, run.point
        assert np.abs(log.torque - ro.torque).max() < 1e-7  # [N m], same rounding argument
        from manitrack.metrics import compute_metrics

        ref = compute_metrics(ro)
        for key, value in ref.items():  # every metric of the compare summary
            if key in ("controller", "label"):
                assert row["law"] == value
            elif isinstance(value, float):
                assert row[key] == pytest.approx(value, rel=1e-7, abs=1e-15, nan_ok=True), key
            elif isinstance(value, (bool, str)) or value is None:
                assert row[key] == value, key


@pytest.mark.filterwarnings("ignore:unstable at")
def test_diverging_and_failing_runs_are_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch,
                                                                      no_plots):
    path = _write(tmp_path, """
[base]
robot = "ur5"
controllers = ["computed-torque"]
duration = 0.3
allow_unstable = true
[grid]
omega_n = [20.0, 1500.0]
plant = ["mujoco", "pinocchio"]
""")
    spec = load_sweep(path)
    real = engine.run_experiment

    def flaky(exp, **kw):
        if exp.omega_n == 20.0:
            raise ManitrackError("simulated failure of this run")
        return real(exp, **kw)

    monkeypatch.setattr(engine, "run_experiment", flaky)
    summary = run_sweep(spec, tmp_path / "out", progress=False)
    rows = {(r["omega_n"], r["plant"]): r for r in _rows(tmp_path / "out" / "table.parquet")}
    assert rows[(20.0, "mujoco")]["status"] == "ok"  # lockstep: not the patched runner
    failed = rows[(20.0, "pinocchio")]
    assert failed["status"] == "failed" and "simulated failure" in failed["error"]
    assert failed["engine"] == "serial" and "pinocchio plant" in failed["engine_note"]
    for plant in ("mujoco", "pinocchio"):
        bad = rows[(1500.0, plant)]
        assert bad["status"] == "diverged" and "diverged" in bad["diverged_reason"]
        # the lockstep engine stops where the serial runner stops
        ro = real(spec.runs()[[r.point for r in spec.runs()].index(
            {"omega_n": 1500.0, "plant": plant, "seed": 0})].experiment)["computed-torque"]
        assert bad["n_samples"] == len(ro.t)
        assert bad["diverged_reason"] == ro.meta["reason"]
    assert (summary["ok"], summary["diverged"], summary["failed"]) == (1, 2, 1)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "serial (2 runs): the pinocchio plant has no batch stepper" in report
    assert "simulated failure" in report


RESUME = """
[base]
robot = "ur5"
controllers = ["computed-torque"]
duration = 0.5
[sweep]
chunk_size = 1
draws = 24
seed = 3
[random]
inertia_scale = { uniform = [0.8, 1.2] }
"""


_PIDS: list[Path] = []  # a folder where _chunk_with_pid notes the process running each chunk


def _chunk_with_pid(sweep, indices, **kw):
    """engine.run_chunk, noting the id of the process it runs in (a file per chunk)."""
    (_PIDS[0] / f"{indices[0]}-{os.getpid()}").touch()
    return engine.run_chunk(sweep, indices, **kw)


#: 4 runs on the Pinocchio plant (serial runner) and 4 on MuJoCo (lockstep)
MIXED_PLANTS = """
[base]
robot = "ur5"
controllers = ["computed-torque"]
duration = 0.3
[grid]
plant = ["pinocchio", "mujoco"]
inertia_scale = [0.8, 0.9, 1.0, 1.1]
"""


def test_workers_are_processes_and_give_the_one_process_table(tmp_path, monkeypatch,
                                                              no_plots):
    """--workers 2 on the local engine: whole chunks run on worker processes (here a lockstep
    chunk and a chunk of serial runs, the Pinocchio plant), a single chunk's serial runs run on
    them too, and either way the table is the one of one process, cell for cell."""
    from manitrack.sweep import run as run_mod

    path = _write(tmp_path, MIXED_PLANTS)
    spec = load_sweep(path)
    pids = tmp_path / "pids"
    pids.mkdir()
    monkeypatch.setattr(sys.modules[__name__], "_PIDS", [pids])  # forked workers see it too
    monkeypatch.setattr(run_mod, "run_chunk", _chunk_with_pid)
    one = run_sweep(spec, tmp_path / "one", workers=1, progress=False)
    assert {p.name.split("-")[1] for p in pids.iterdir()} == {str(os.getpid())}
    for p in pids.iterdir():
        p.unlink()
    two = run_sweep(spec, tmp_path / "two", workers=2, progress=False)
    ran_in = {p.name.split("-")[1] for p in pids.iterdir()}
    assert len(list(pids.iterdir())) == 2 and str(os.getpid()) not in ran_in  # on the workers
    assert one["engines"] == two["engines"] == {"serial": 4, "lockstep": 4}
    assert _same_rows(_rows(tmp_path / "two" / "table.parquet"),
                      _rows(tmp_path / "one" / "table.parquet"))
    # one chunk of serial runs: run here, its runs on the workers (the same one pool)
    plan, sweep = engine.chunks(spec), engine.Sweep(spec.name, spec.runs())
    k = next(k for k, c in enumerate(plan) if spec.runs()[c[0]].experiment.plant == "pinocchio")
    assert run_mod.worker_pool(1, 9, sweep) is None  # one worker: no pool
    assert run_mod.worker_pool(2, 1, sweep) is None  # one task: no pool
    pool = run_mod.worker_pool(2, 2, sweep)
    monkeypatch.setattr(engine, "run_experiment", None)  # not here: only a worker may run them
    try:
        rows = engine.run_chunk(sweep, plan[k], pool=pool)
    finally:
        pool.shutdown()
    assert _same_rows(rows, output.read_chunk(tmp_path / "one", k,
                                              output.chunk_fingerprint(spec, plan[k]))[0])


def test_workers_inherit_pyplot():
    """The workers, which draw a sweep's plots, inherit matplotlib.pyplot imported once before
    they are forked (not once each, two cores importing it three times while the plots wait)."""
    code = ("import sys\nfrom manitrack.sweep import engine, run\n"
            "def has():\n    return 'matplotlib.pyplot' in sys.modules\n"
            "assert not has()\npool = run.worker_pool(2, 2, engine.Sweep('none', []))\n"
            "print(sorted({pool.submit(has).result() for _ in range(4)}))\npool.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.split() == ["[True]"], out.stderr[-2000:]


def _thread_counts() -> list[int]:
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info()]


def test_workers_run_one_blas_and_one_openmp_thread():
    """Two workers on two cores: each one's BLAS and OpenMP pools are of one thread, so they do
    not start two each and fight over the cores (the sweep's own process keeps its own)."""
    from manitrack.sweep import run as run_mod

    pool = run_mod.worker_pool(2, 2, engine.Sweep("none", []))
    try:
        counts = pool.submit(_thread_counts).result()
    finally:
        pool.shutdown()
    assert counts and set(counts) == {1}, counts


def test_progress_moves_per_run(tmp_path):
    """Run here, a chunk ticks the progress bar once per serial run, and in runs while a
    lockstep group steps."""
    spec = load_sweep(_write(tmp_path, MIXED_PLANTS))
    plan = engine.chunks(spec)
    serial_chunk = next(c for c in plan if spec.runs()[c[0]].experiment.plant == "pinocchio")
    lock_chunk = next(c for c in plan if c is not serial_chunk)
    ticks: list[int] = []
    engine.run_chunk(engine.Sweep(spec.name, spec.runs()), serial_chunk, progress=ticks.append)
    assert ticks == [1] * 4
    ticks.clear()
    engine.run_chunk(engine.Sweep(spec.name, spec.runs()), lock_chunk, progress=ticks.append)
    assert sum(ticks) == 4 and len(ticks) == 4  # one run at a time as the group's steps advance


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``, from /proc."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    """Whether a thread of ``pid`` has not exited yet: the process's files (the folder's lock)
    are closed with its last thread, which may come after the main thread shows as a zombie."""
    try:
        return any((Path(f"/proc/{pid}/task") / tid / "stat").read_text().rsplit(")", 1)[1]
                   .split()[0] != "Z" for tid in os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return False


@pytest.fixture(scope="module")
def uninterrupted_resume_table(tmp_path_factory) -> list[dict]:
    """The table of the RESUME sweep run uninterrupted in one process (once for the module)."""
    folder = tmp_path_factory.mktemp("uninterrupted")
    path = _write(folder, RESUME)
    with pytest.MonkeyPatch.context() as mp:  # as no_plots, for a module-scoped fixture
        mp.setattr("manitrack.sweep.output.write_plots", lambda out, spec, rows, pool=None: [])
        assert main(["sweep", str(path), "--out", str(folder / "full"), "--no-progress",
                     "--workers", "1"]) == 0
    return _rows(folder / "full" / "table.parquet")


@pytest.mark.parametrize("workers", [1, 2])
def test_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path, workers, no_plots,
                                                         uninterrupted_resume_table):
    """Kill a sweep (SIGKILL, in a subprocess) after a few chunks, resume it, and get the table
    of an uninterrupted sweep, cell for cell; with 2 workers, the killed sweep's worker
    processes exit too (none is left running its chunk), and the resumed sweep runs on 2."""
    path = _write(tmp_path, RESUME)
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "manitrack.cli", "sweep", str(path),
                             "--out", str(cut), "--no-progress", "--workers", str(workers)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    pool: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((cut / "chunks").glob("chunk-*.parquet"))) >= 3:
            pool = _children(proc.pid)
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.01)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    assert len(pool) == (workers if workers > 1 else 0)
    deadline = time.monotonic() + 10  # a worker checks every WATCH_PARENT_S = 0.5 s
    while any(_alive(p) for p in pool) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pool), "a worker outlived its killed sweep"
    kept = len(list((cut / "chunks").glob("chunk-*.parquet")))
    assert 3 <= kept < 24 and not (cut / "table.parquet").exists()
    summary = run_sweep(load_sweep(path), cut, resume=True, progress=False, workers=workers)
    assert summary["resumed_chunks"] == kept and summary["ran_now"] == 24 - kept
    assert _same_rows(_rows(cut / "table.parquet"), uninterrupted_resume_table)
    # without --resume the folder is refused, and a changed sweep file is refused on resume
    with pytest.raises(ManitrackError, match="--resume"):
        run_sweep(load_sweep(path), cut, progress=False)
    changed = _write(tmp_path, RESUME.replace("seed = 3", "seed = 4"))
    with pytest.raises(ManitrackError, match="different sweep"):
        run_sweep(load_sweep(changed), cut, resume=True, progress=False)


def test_json_summary_table_plots_and_report(tmp_path, capsys):
    path = _write(tmp_path, BASE + """
[sweep]
draws = 2
[grid]
inertia_scale = [0.9, 1.1]
[random]
noise_q = { uniform = [0.0, 1e-4] }
""")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--json", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("runs", "ok", "diverged", "failed", "wall_time_s", "runs_per_s"):
        assert key in summary
    assert summary["runs"] == 8
    rows = _rows(out / "table.parquet")
    csv_lines = (out / "table.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(rows)
    for col in ("run", "law", "seed", "inertia_scale", "noise_q", "status", "diverged",
                "diverged_reason", "rms_error_rad", "exp_rate_per_s", "torque_peak_Nm"):
        assert col in rows[0], col
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        "box.png", "vs_inertia_scale.png", "vs_noise_q.png"]
    report = (out / "report.md").read_text()
    assert "inertia_scale" in report and "uniform [0, 0.0001], 2 draws" in report


RAY_SWEEP = BASE + """
[sweep]
chunk_size = 2
[grid]
inertia_scale = [0.9, 1.1]
"""  # 4 runs in 2 chunks: one chunk per worker of a 2-CPU Ray instance


def test_ray_engine_gives_the_local_table(tmp_path, ray_instance, no_plots, monkeypatch):
    """A local Ray instance (2 CPUs): the same chunks on workers give the same table. On an
    instance already up the engine leaves it running; with none, it starts one of --workers CPUs
    and stops it (``ray.init`` and ``ray.shutdown`` recorded: the instance is the session's)."""
    path = _write(tmp_path, RAY_SWEEP)
    spec = load_sweep(path)
    run_sweep(spec, tmp_path / "local", progress=False)
    summary = run_sweep(spec, tmp_path / "ray", engine="ray", workers=2, progress=False)
    assert summary["runs"] == 4 and summary["ok"] == 4 and ray_instance.is_initialized()
    assert _same_rows(_rows(tmp_path / "ray" / "table.parquet"),
                      _rows(tmp_path / "local" / "table.parquet"))
    calls = []  # none is up until ray.init is called
    monkeypatch.setattr(ray_instance, "is_initialized", lambda: bool(calls))
    monkeypatch.setattr(ray_instance, "init", lambda **kw: calls.append(kw))
    monkeypatch.setattr(ray_instance, "shutdown", lambda: calls.append("shutdown"))
    run_sweep(spec, tmp_path / "started", engine="ray", workers=2, progress=False)
    assert [c if c == "shutdown" else (c["num_cpus"], c["log_to_driver"]) for c in calls] == [
        (2, False), "shutdown"]  # (Ray's driver prints the workers' logs to stdout otherwise)
    assert _same_rows(_rows(tmp_path / "started" / "table.parquet"),
                      _rows(tmp_path / "local" / "table.parquet"))


def _ray_chunk_task() -> int | None:
    """The pid of a Ray worker running a sweep chunk (Ray titles it ``ray::_chunk_task``) of this
    session's instance: a descendant of this process (never a chunk of another test suite's)."""
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if (proc / "cmdline").read_bytes().startswith(b"ray::_chunk_task"):
                pid = int(proc.name)
                while pid > 1 and pid != os.getpid():  # up to init, or to this process
                    pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                if pid == os.getpid():
                    return int(proc.name)
        except OSError:
            continue
    return None


def test_ray_worker_killed_mid_chunk_loses_no_run_and_json_stays_json(tmp_path, ray_instance,
                                                                      no_plots):
    """SIGKILL a Ray worker in the middle of a chunk (``manitrack sweep --engine ray --address
    ADDRESS --json`` in a subprocess, on the session's 2-CPU instance as on a cluster: the package
    is shipped to its workers): Ray runs the chunk again, every run is in the table, equal to the
    local engine's, and stdout is exactly one JSON document (Ray's driver prints the worker's
    death and the retry on stdout, as it does with a local instance; they must go to stderr).

    The kill is mid-chunk: the victim is a worker whose process title says it runs a chunk
    (runs of 10 s each: a chunk takes about 1.5 s on a quiet machine, 30 times the 0.05 s poll,
    and longer under load)."""
    path = _write(tmp_path, RAY_SWEEP.replace("duration = 0.3", "duration = 10.0"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "manitrack.cli", "sweep", str(path), "--engine", "ray",
         "--address", ray_instance.get_runtime_context().gcs_address, "--json", "--no-progress",
         "--out", str(tmp_path / "ray")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    victim = None
    while victim is None and proc.poll() is None and time.monotonic() < deadline:
        victim = _ray_chunk_task()
        time.sleep(0.05)
    if victim is None:
        proc.kill()
        pytest.fail("no Ray worker ran a chunk: " + proc.communicate()[1][-2000:])
    assert victim != proc.pid  # a worker, not the driver
    os.kill(victim, signal.SIGKILL)
    run_sweep(load_sweep(path), tmp_path / "local", progress=False)  # while Ray runs it again
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    summary = json.loads(out)  # the whole of stdout is one JSON document
    assert summary["runs"] == summary["ok"] == 4 and summary["failed"] == 0
    assert _same_rows(_rows(tmp_path / "ray" / "table.parquet"),
                      _rows(tmp_path / "local" / "table.parquet"))


def test_ray_engine_without_ray_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    path = _write(tmp_path, BASE)
    with pytest.raises(ManitrackError, match=r'pip install "manitrack\[ray\]"'):
        run_sweep(load_sweep(path), tmp_path / "out", engine="ray", progress=False)


def test_example_sweep_is_valid():
    spec = load_sweep(REPO / "examples" / "robustness_sweep.toml")
    assert spec.n_runs >= 8
    engine.prepare_all(engine.Sweep(spec.name, spec.runs()))


def test_bench_sweep_script_runs(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "bench_sweep.py"), "--json", "--duration", "0.05",
         "--runs", "8", "--growth", "4,8", "--repeats", "1", "--no-ray"],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout)
    for key in ("bare_mj_step_us", "bare_mj_rollout_us", "serial_ct_us", "batch_ct_us_1thread",
                "batch_ct_us_2threads", "batch_apd_us_1thread", "batch_ct_chunks_us_1worker",
                "batch_ct_whole_us_1thread"):
        assert figures[key] > 0, key
    # every target is computed (the 2-worker bound on two bases: the loop, the same work)
    assert len(figures["targets"]) == 7 and all(t["verdict"] in ("PASS", "MISS")
                                                for t in figures["targets"])
    assert figures["batch_ct_us_2threads"] == figures["batch_ct_chunks_us_2workers"]
    assert [g["runs"] for g in figures["growth"]] == [4, 8]


def test_a_urdf_sweep_writes_no_machine_path(tmp_path, write_urdf, two_link_urdf):
    urdf = write_urdf(two_link_urdf, "arm.urdf")
    path = _write(tmp_path, f'[base]\nurdf = "{urdf}"\ncontrollers = ["computed-torque"]\n'
                  'duration = 0.1\n[grid]\npayload = [0.0, 0.1]\n')
    out = tmp_path / "sweeps" / "out"
    summary = run_sweep(load_sweep(path), out, keep_logs=True, progress=False)
    assert summary["ok"] == 2
    written = [p for p in out.rglob("*") if p.is_file()]
    assert {p.name for p in written} >= {"table.csv", "report.md", "run-000000.npz"}
    readers = {".npz": lambda p: json.dumps(Rollout.load(p).meta),
               ".parquet": lambda p: str(_rows(p)), ".png": lambda p: ""}
    for p in written:  # the table, its chunks, the report, the summaries, the logs' meta
        assert str(tmp_path) not in readers.get(p.suffix, Path.read_text)(p), p
    assert _rows(out / "table.parquet")[0]["urdf"] == "../../arm.urdf"  # from the folder
    assert main(["replay", str(out / "logs" / "run-000001.npz"), "--html"]) == 0


def test_an_inline_base_reads_its_paths_from_the_sweep_files_folder(tmp_path, monkeypatch):
    """[base] urdf = "arm.urdf" beside the sweep file is found from any working folder, as a
    --config file's (and a base = "file.toml") paths are; a robot name stays a name."""
    folder = tmp_path / "sweeps"
    folder.mkdir()
    (folder / "arm.urdf").write_text("")  # load_sweep checks keys and types, not the URDF
    (folder / "s.toml").write_text('[base]\nurdf = "arm.urdf"\n[grid]\npayload = [0.0]\n')
    monkeypatch.chdir(tmp_path)  # not the file's folder
    assert load_sweep("sweeps/s.toml").base["urdf"] == str(Path("sweeps") / "arm.urdf")
    (folder / "s.toml").write_text('[base]\nrobot = "ur5"\n[grid]\npayload = [0.0]\n')
    assert load_sweep(folder / "s.toml").base["robot"] == "ur5"


def test_the_package_shipped_to_a_cluster_holds_the_robot_registry(tmp_path):
    """--address ships the package (py_modules); from a source checkout the registry's robots/
    sits outside it, and the workers then loaded example-robot-data's ur5 (another home)."""
    from manitrack.model.registry import registry_dirs
    from manitrack.sweep.ray_engine import shipped_package

    shipped = shipped_package(tmp_path)
    assert (shipped / "sweep" / "ray_engine.py").is_file()
    toml = shipped / "robots" / "ur5.toml"
    assert toml.read_text() == (registry_dirs()[-1] / "ur5.toml").read_text()
    assert not list(shipped.rglob("__pycache__"))


def test_the_next_sweep_in_one_process_reads_the_edited_urdf(tmp_path, write_urdf,
                                                              two_link_urdf, no_plots):
    """Nothing of a sweep outlives it: after an edit of the URDF, the next sweep of the same
    process runs the edited robot (its table is that of a copy of the edited file, never read
    before) and checks its reference against the edited limits (an effort limit too low for
    the reference: refused before any run)."""
    def table(name: str, text: str, urdf: str = "arm.urdf") -> list[dict]:
        spec = load_sweep(_write(tmp_path, f'[base]\nurdf = "{write_urdf(text, urdf)}"\n'
                                 'controllers = ["computed-torque"]\nduration = 0.1\n'
                                 '[grid]\npayload = [0.0, 0.1]\n'))
        run_sweep(spec, tmp_path / name, workers=1, progress=False)
        return [{k: v for k, v in r.items() if k != "urdf"}  # (the file's path)
                for r in _rows(tmp_path / name / "table.parquet")]

    heavy = two_link_urdf.replace('<mass value="1.0"/>', '<mass value="3.0"/>')
    (tmp_path / "copy").mkdir()
    light, edited = table("light", two_link_urdf), table("edited", heavy)
    assert _same_rows(edited, table("fresh", heavy, "copy/arm.urdf"))
    assert not _same_rows(edited, light)  # (the mass shows in the table)
    with pytest.raises(ManitrackError, match="elbow.*before simulating|before simulating.*elbow"):
        table("weak", two_link_urdf.replace('effort="30"', 'effort="0.01"'))
