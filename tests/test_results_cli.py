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
