"""The results folder from the command line: --overwrite, numbered siblings, a swap not cut."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from manitrack.cli import main
from manitrack.results import load_summary

RUN = ["run", "--plant", "pinocchio", "--duration", "0.1", "--no-progress"]


def test_nothing_is_replaced_without_overwrite(tmp_path, capsys, monkeypatch, no_plots):
    monkeypatch.chdir(tmp_path)
    assert main(RUN) == 0
    assert main(RUN) == 0  # the default folder holds results: a numbered sibling, printed
    captured = capsys.readouterr()
    assert "writing results/run-ur5-2/" in captured.err
    assert "results: results/run-ur5-2/" in captured.out
    first = Path("results/run-ur5")
    assert load_summary(first)["kind"] == "run"
    before = (first / "summary.json").read_bytes()
    assert main([*RUN, "--out", str(first)]) == 2  # explicit: refused, naming --overwrite
    assert "pass --overwrite" in capsys.readouterr().err
    assert (first / "summary.json").read_bytes() == before
    assert main([*RUN, "--out", str(first), "--overwrite", "--controller", "pd-gravity"]) == 0
    assert load_summary(first)["runs"][0]["label"] == "pd-gravity"
    assert sorted(p.name for p in Path("results").iterdir()) == ["run-ur5", "run-ur5-2"]


def test_a_sigterm_during_the_swap_waits_until_the_folder_is_whole(tmp_path, monkeypatch,
                                                                  no_plots):
    import manitrack.results as results

    out = tmp_path / "res"
    assert main([*RUN, "--out", str(out), "--json"]) == 0
    rename = os.rename
    calls = []

    def rename_then_signal(src, dst):
        calls.append(dst)
        if len(calls) == 1:  # between the two renames: the old folder is aside, none in place
            os.kill(os.getpid(), signal.SIGTERM)
        rename(src, dst)

    monkeypatch.setattr(results.os, "rename", rename_then_signal)
    assert main([*RUN, "--out", str(out), "--overwrite", "--controller", "pd-gravity",
                 "--json"]) == 143  # terminated, but only once the swap was done
    assert len(calls) == 2
    assert load_summary(out)["runs"][0]["label"] == "pd-gravity"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


@pytest.mark.parametrize("argv, message", [
    (["--out", "."], "give a folder name"),
    (["--out", ""], "give a folder name"),
    (["--out", "x" * 250], "longer than"),
    (["--html", "."], "give a file name"),
])
def test_destinations_are_checked_before_any_work(tmp_path, capsys, monkeypatch, argv,
                                                  message):
    monkeypatch.chdir(tmp_path)
    assert main([*RUN, *argv]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_plots_drawn_in_their_process_and_their_error_leaves_the_folder_as_it_was(
        tmp_path, capsys, monkeypatch):
    import manitrack.report as report
    from manitrack.errors import ResultsError

    out = tmp_path / "res"
    assert main([*RUN, "--out", str(out), "--json"]) == 0  # the real plots, drawn by forks
    assert sorted(load_summary(out)["plots"]) == sorted(p.name for p in out.glob("*.png"))
    assert {"joint_error.png", "torque.png"} <= {p.name for p in out.glob("*.png")}
    before = sorted((p.name, p.read_bytes()) for p in out.iterdir())
    capsys.readouterr()

    def fails(folder, rollouts, more=None):  # in the forked process: a plot that cannot be drawn
        (Path(folder) / "half.png").write_bytes(b"half a plot")
        raise ResultsError("the plot could not be drawn")

    forks, forked = [], report.Forked.__init__

    def recorded(self, work, **kw):  # (the parent's side: the child never returns from it)
        forked(self, work, **kw)
        forks.append(self.pid)

    monkeypatch.setattr(report, "plot_results", fails)
    monkeypatch.setattr(report.Forked, "__init__", recorded)
    assert main([*RUN, "--out", str(out), "--overwrite"]) == 2  # its error, as one line
    assert "the plot could not be drawn" in capsys.readouterr().err
    assert sorted((p.name, p.read_bytes()) for p in out.iterdir()) == before  # nothing lost
    assert not list(tmp_path.glob(".res.*"))  # nor left beside it
    assert forks  # (other tests' children, e.g. a sweep's pool, are not this test's)
    for pid in forks:
        with pytest.raises(ChildProcessError):  # the plotting process ended and was waited for
            os.waitpid(pid, os.WNOHANG)
