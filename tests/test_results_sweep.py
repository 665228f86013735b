"""Sweep folders (issue 20): locked, fingerprinted chunks, damaged folders, bounds, one format.

The assertions are about folders, tables and refusals, so most tests draw no plots (the
``no_plots`` fixture); the first one keeps them, so its timing holds a whole sweep's set-up.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from manitrack.cli import main
from manitrack.errors import ManitrackError
from manitrack.results import FORMAT, claim
from manitrack.sweep import output
from manitrack.sweep.engine import chunks
from manitrack.sweep.run import run_sweep
from manitrack.sweep.spec import load_sweep

SWEEP = """
[base]
robot = "ur5"
plant = "pinocchio"
controllers = ["augmented-pd", "computed-torque"]
duration = 0.2
[sweep]
chunk_size = 2
[grid]
inertia_scale = [0.9, 1.1]
"""  # 4 runs in 2 chunks


def _spec(tmp_path: Path, text: str = SWEEP):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path, load_sweep(path)


def test_a_sweep_folder_is_a_results_folder_of_kind_sweep_and_is_locked(tmp_path, capsys):
    path, spec = _spec(tmp_path)
    out = tmp_path / "out"
    with claim(out):  # another command writing the folder: the sweep is refused, naming it
        assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
        assert "being written by another command (pid" in capsys.readouterr().err
    summary = run_sweep(spec, out, progress=False)
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["format"] == FORMAT and on_disk["kind"] == "sweep" == summary["kind"]
    # honest timing: the wall time holds the set-up (checks, pool, table, plots, report)
    assert summary["wall_time_s"] > summary["run_time_s"] + summary["check_time_s"] > 0
    assert "NaN" not in (out / "table.csv").read_text()  # per-joint lists are strict JSON
    # a second sweep, run, or compare into it is refused, naming --overwrite
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["run", "--plant", "pinocchio", "--duration", "0.1", "--out", str(out),
                 "--no-progress"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert (out / "table.parquet").is_file() and (out / "chunks").is_dir()  # untouched
    assert main(["sweep", str(path), "--out", str(out), "--no-progress", "--overwrite"]) == 0


def test_resume_reruns_chunks_that_are_not_this_sweeps(tmp_path, no_plots):
    path, spec = _spec(tmp_path)
    whole = tmp_path / "whole"
    run_sweep(spec, whole, progress=False)
    cut = tmp_path / "cut"
    shutil.copytree(whole, cut)
    # chunk 0 from another sweep (same runs, other fingerprint); chunk 1 with other columns
    other = tmp_path / "other.toml"
    other.write_text(SWEEP.replace("duration = 0.2", "duration = 0.25"))
    plan = chunks(spec)
    rows0 = output.read_chunk(whole, 0, output.chunk_fingerprint(spec, plan[0]))[0]
    output.write_chunk(cut, 0, [{**r, "rms_error_rad": 1.0} for r in rows0],
                       output.chunk_fingerprint(load_sweep(other), plan[0]))
    output.write_chunk(cut, 1, [{"x": 1}], output.chunk_fingerprint(spec, plan[1]))
    with pytest.warns(UserWarning, match=r"2 chunks in .* are run again \(chunk 0 is not this "):
        summary = run_sweep(spec, cut, resume=True, progress=False)
    assert summary["ran_now"] == 4 and summary["resumed_chunks"] == 0
    again, first = (pq.read_table(o / "table.parquet").to_pylist() for o in (cut, whole))
    assert [r["rms_error_rad"] for r in again] == [r["rms_error_rad"] for r in first]
    assert [r.keys() for r in again] == [r.keys() for r in first]


@pytest.mark.parametrize("damage, message", [
    (lambda out: (out / "sweep.json").write_text("[1, 2]"), "not a manitrack.sweep/1 manifest"),
    (lambda out: (out / "sweep.json").write_text("{"), "is unreadable"),
    (lambda out: (out / "sweep.json").unlink(), "no sweep.json"),
])
def test_a_damaged_sweep_folder_gives_one_clear_line(tmp_path, capsys, damage, message,
                                                    no_plots):
    path, spec = _spec(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, progress=False)
    damage(out)
    assert main(["sweep", str(path), "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and message in errors[0] and "Traceback" not in err


@pytest.mark.parametrize("extra, words", [
    ("[sweep]\ndraws = 10000000\n[random]\nnoise_q = { uniform = [0.0, 1e-4] }",
     ["20,000,000 runs", "at most 1,000,000 runs", "fewer draws"]),
    ("[grid]\n" + "\n".join(f"{k} = [{', '.join(str(1 + i / 1000) for i in range(300))}]"
                            for k in ("inertia_scale", "omega_n", "zeta")),
     ["54,000,000 runs", "split it into several"]),
    ("[grid]\ncontrollers = ['computed-torque', 'computed-torque']", ["computed-torque listed "
                                                                     "twice"]),
])
def test_huge_sweeps_and_a_law_twice_are_refused_before_any_experiment(tmp_path, extra, words):
    path = tmp_path / "big.toml"
    path.write_text('[base]\nrobot = "ur5"\ncontrollers = ["augmented-pd", "computed-torque"]\n'
                    + extra)
    start = time.perf_counter()
    with pytest.raises(ManitrackError) as err:
        load_sweep(path)
    assert time.perf_counter() - start < 5  # counted, not built (27 million experiments)
    for w in words:
        assert w in str(err.value)


def test_workers_are_capped_by_cores_and_chunks(tmp_path, no_plots):
    path, spec = _spec(tmp_path)
    with pytest.warns(UserWarning, match=r"--workers 64 capped to [12] \(\d+ cores, 2 chunks"):
        summary = run_sweep(spec, tmp_path / "out", workers=64, progress=False)
    assert summary["workers"] <= 2


def test_a_default_sweep_folder_that_holds_results_gets_a_numbered_sibling(tmp_path, capsys,
                                                                         monkeypatch, no_plots):
    path, _ = _spec(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(path), "--no-progress"]) == 0
    assert main(["sweep", str(path), "--no-progress"]) == 0
    assert "results: results/sweep-s-2/" in capsys.readouterr().out
    assert (tmp_path / "results" / "sweep-s" / "table.csv").is_file()


_PIDS: list[Path] = []


def _prepare_with_pid(sweep, indices=None):
    from manitrack.sweep import engine

    (_PIDS[0] / f"check-{os.getpid()}-{indices[0]}").write_text("")
    return engine.prepare_all(sweep, indices)


def test_every_run_is_checked_on_the_workers_before_any_runs(tmp_path, monkeypatch, no_plots):
    from manitrack.sweep import run as run_mod

    path, spec = _spec(tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "_PIDS", [tmp_path])
    monkeypatch.setattr(run_mod, "prepare_all", _prepare_with_pid)
    summary = run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    checks = sorted(p.name for p in tmp_path.glob("check-*"))
    assert len(checks) == 2 and all(str(os.getpid()) not in c for c in checks)  # one a chunk
    assert summary["ok"] == 4
    bad = tmp_path / "bad.toml"  # a bad run is still named before any run starts
    bad.write_text(SWEEP.replace("inertia_scale = [0.9, 1.1]",
                                 "trajectory_params = { frequency_hz = [0.5, 2.0] }"))
    with pytest.raises(ManitrackError, match="trajectory_params.frequency_hz=2.*before simulating"):
        run_sweep(load_sweep(bad), tmp_path / "bad", workers=2, progress=False)
    assert not (tmp_path / "bad").exists()


def test_a_write_error_in_a_sweep_is_one_line(tmp_path, monkeypatch, capsys):
    path, _ = _spec(tmp_path)

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output, "write_bytes_atomic", full)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device; the chunks written are kept" in err
    assert "Traceback" not in err
