"""Results folders (manitrack.results): whole or absent, never mixed, strict JSON, no paths."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from manitrack.errors import ResultsError
from manitrack.results import (
    FORMAT,
    ResultsWriter,
    check_destination,
    check_writable_file,
    claim,
    format_table,
    load_summary,
    relative_paths,
    to_json,
)
from manitrack.rollout import Rollout


def _rollout(label: str = "a") -> Rollout:
    t = np.linspace(0.0, 1.0, 11)
    return Rollout(arrays={"t": t, "q": np.zeros((11, 2))}, meta={"label": label})


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


def _write(dest: Path, labels=("a",), extra=(), **options) -> dict:
    with ResultsWriter(dest, **{"overwrite": True, **options}) as w:
        runs = [{"label": k, "file": w.save_rollout(k, _rollout(k))} for k in labels]
        for name in extra:
            w.write_bytes(name, b"x")
        return w.commit({"runs": runs})


def test_a_committed_folder_is_whole_and_a_rerun_replaces_every_file(tmp_path):
    dest = tmp_path / "res"
    _write(dest, labels=("a", "b"), extra=("replay.html",))
    assert sorted(p.name for p in dest.iterdir()) == ["a.npz", "b.npz", "replay.html",
                                                      "summary.json"]
    summary = _write(dest, labels=("c",))
    # the stale logs and replay of the first run are gone: the folder is the second run only
    assert sorted(p.name for p in dest.iterdir()) == ["c.npz", "summary.json"]
    assert summary["format"] == FORMAT
    assert load_summary(dest)["runs"] == [{"label": "c", "file": "c.npz"}]
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # no temporary sibling left


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_an_interrupted_run_leaves_the_previous_folder_untouched(tmp_path, error):
    dest = tmp_path / "res"
    _write(dest, labels=("old",))
    before = {p.name: p.read_bytes() for p in dest.iterdir()}
    with pytest.raises(type(error)), ResultsWriter(dest, overwrite=True) as w:
        w.save_rollout("new", _rollout("new"))
        raise error
    assert {p.name: p.read_bytes() for p in dest.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


def test_an_interrupted_first_run_leaves_nothing(tmp_path):
    dest = tmp_path / "deep" / "er" / "res"
    with pytest.raises(KeyboardInterrupt), ResultsWriter(dest) as w:
        w.save_rollout("a", _rollout())
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []  # even the parent folders it created are gone


def test_the_temporary_folder_of_a_killed_run_is_removed_by_the_next(tmp_path):
    orphan = tmp_path / ".res.999999999.abc.partial"  # no such process id on Linux (max 2^22)
    orphan.mkdir()
    (orphan / "a.npz").write_bytes(b"half")
    live = tmp_path / f".res.{os.getppid()}.xyz.partial"  # a live process: left alone
    live.mkdir()
    _write(tmp_path / "res")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["res", live.name])


def test_a_folder_manitrack_did_not_write_is_never_replaced(tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("precious")
    with pytest.raises(ResultsError, match="did not write"):
        ResultsWriter(theirs)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ResultsError, match="is a file"):
        check_destination(tmp_path / "afile")
    with pytest.raises(ResultsError, match="not a writable folder"):
        check_destination(tmp_path / "afile" / "res")
    empty = tmp_path / "empty"
    empty.mkdir()
    _write(empty)  # an empty folder may be used
    assert (empty / "summary.json").is_file()
    assert (theirs / "thesis.tex").read_text() == "precious"


def test_html_target_is_checked(tmp_path):
    with pytest.raises(ResultsError, match="must end in"):
        check_writable_file(tmp_path / "replay.txt")
    (tmp_path / "d.html").mkdir()
    with pytest.raises(ResultsError, match="is a folder"):
        check_writable_file(tmp_path / "d.html")
    (tmp_path / "f").write_text("")
    with pytest.raises(ResultsError, match="is a file, not a folder"):
        check_writable_file(tmp_path / "f" / "x.html")
    assert check_writable_file(tmp_path / "new" / "x.html") == tmp_path / "new" / "x.html"


def test_summary_json_is_strict_and_has_no_machine_paths(tmp_path):
    dest = tmp_path / "res"
    urdf = tmp_path / "robots" / "arm.urdf"
    home = Path.home() / ".cache" / "manitrack" / "x.xml"
    with ResultsWriter(dest) as w:
        meta = {"robot": {"spec": str(urdf), "source": f"urdf:{urdf}", "name": "arm",
                          "package_dirs": [str(tmp_path / "robots")]},
                "mjcf": str(home)}
        name = w.save_rollout("a", Rollout(arrays={"t": np.zeros(1)}, meta=meta))
        summary = w.commit({"runs": [{"file": name, "rate": float("nan"),
                                      "peak": np.float64(np.inf), "unit": "N m/rad",
                                      "where": str(dest / "a.npz"), "mjcf": str(home)}]})
    text = (dest / "summary.json").read_text()
    on_disk = _strict(text)
    assert on_disk == summary
    run = on_disk["runs"][0]
    assert run["rate"] is None and run["peak"] is None  # NaN / inf are null
    assert run["where"] == "a.npz"  # relative to the results folder
    assert not run["mjcf"].startswith("/")
    assert run["unit"] == "N m/rad"  # units are not paths
    assert str(tmp_path) not in text
    ro_meta = Rollout.load(dest / name).meta
    assert str(tmp_path) not in json.dumps(ro_meta)
    assert ro_meta["robot"]["spec"] == "../robots/arm.urdf"
    assert ro_meta["robot"]["paths_relative_to"] == "results folder"


def test_relative_paths_keeps_text_that_is_not_a_path(tmp_path):
    assert relative_paths("1/s^2 and N m s/rad", tmp_path) == "1/s^2 and N m s/rad"
    assert relative_paths({"k": [str(tmp_path / "a" / "b.csv")]}, tmp_path) == {"k": ["a/b.csv"]}
    assert "NaN" not in to_json({"a": [float("nan"), 1.0]})


@pytest.mark.parametrize("file, message", [
    ("../outside.npz", "not a .npz file name inside"),
    ("/etc/passwd", "not a .npz file name inside"),
    ("sub/a.npz", "not a .npz file name inside"),
    ("missing.npz", "which is not in"),
])
def test_a_summary_cannot_point_outside_its_folder(tmp_path, file, message):
    dest = tmp_path / "res"
    _write(dest)
    data = json.loads((dest / "summary.json").read_text())
    data["runs"][0]["file"] = file
    (dest / "summary.json").write_text(json.dumps(data))
    with pytest.raises(ResultsError, match=message):
        load_summary(dest)


def test_an_incomplete_or_old_folder_is_refused(tmp_path):
    half = tmp_path / "half"
    half.mkdir()
    _rollout().save(half / "a.npz")  # logs without a summary: an interrupted 0.1.0 run
    with pytest.raises(ResultsError, match="no summary.json"):
        load_summary(half)
    (half / "summary.json").write_text(json.dumps({"runs": [{"file": "a.npz"}]}))
    with pytest.raises(ResultsError, match="format None"):
        load_summary(half)
    with pytest.raises(ResultsError, match="did not write"):  # no format key: not ours
        ResultsWriter(half, overwrite=True)


def test_one_table_style():
    rows = [{"name": "a", "x": 1.23456, "d": None}, {"name": "bb", "x": float("nan"), "d": 0.5}]
    text = format_table(rows, [("name", "run", "{}"), ("x", "x [rad]", "{:.2f}"),
                               ("d", "d [mm]", "mm")])
    lines = text.splitlines()
    # "x [rad]" is wider than its cells: split over two header lines; "d [mm]" is not
    assert lines[0].split() == ["run", "x", "d", "[mm]"] and lines[1].split() == ["[rad]"]
    assert set(lines[2].replace(" ", "")) == {"-"}
    assert lines[3].split() == ["a", "1.23", "-"]
    assert lines[4].split() == ["bb", "n/a", "500.000"]
    assert "|" not in text
    # a column that is "-" on every row says nothing: left out
    assert format_table(rows[:1], [("name", "run", "{}"), ("d", "d [mm]", "mm")]) == "run\n---\na"


def test_results_are_never_replaced_without_overwrite(tmp_path):
    dest = tmp_path / "res"
    first = _write(dest, labels=("a",), kind="compare")
    assert first["kind"] == "compare" and load_summary(dest)["kind"] == "compare"
    with pytest.raises(ResultsError, match="pass --overwrite"):
        ResultsWriter(dest)  # an explicit --out that holds results
    # a default folder that holds results: the first free numbered sibling, path given back
    with ResultsWriter(dest, default=True) as w:
        assert w.dest == tmp_path / "res-2"
        w.commit({"runs": []})
    with ResultsWriter(dest, default=True) as w:
        assert w.dest == tmp_path / "res-3"
    assert not (tmp_path / "res-3").exists()  # not committed: the folder it made is gone
    assert load_summary(dest)["runs"][0]["label"] == "a"  # never touched


def test_a_folder_is_locked_while_a_command_writes_it(tmp_path):
    dest = tmp_path / "res"
    with ResultsWriter(dest, kind="compare"):
        with pytest.raises(ResultsError, match=r"being written by another command \(pid "
                                               rf"{os.getpid()}"):
            claim(dest, keep=True)
        with claim(dest, default=True) as other:  # a default destination takes the next one
            assert other.path == tmp_path / "res-2"
    with claim(dest, keep=True) as again:  # released
        assert again.path == dest


def test_a_swap_cut_short_is_put_back_by_the_next_command(tmp_path):
    dest = tmp_path / "res"
    _write(dest, labels=("old",))
    # what a SIGKILL between the two renames leaves: the old folder aside, no <out>
    aside = tmp_path / ".res.999999999.old"
    aside.mkdir()
    os.rename(dest, aside / "previous")
    (tmp_path / ".res.999999999.abc.partial").mkdir()
    with pytest.raises(ResultsError, match="pass --overwrite"):
        ResultsWriter(dest)  # the old folder is back, so it is refused as any results are
    assert load_summary(dest)["runs"][0]["label"] == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


@pytest.mark.parametrize("out, message", [(".", "give a folder name"),
                                          ("", "give a folder name"),
                                          ("x" * 300, "longer than")])
def test_bad_destination_names_are_refused(tmp_path, monkeypatch, out, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ResultsError, match=message):
        check_destination(Path(out) if out else out)
    with pytest.raises(ResultsError, match=message.replace("folder", "file")):
        check_writable_file(out + (".html" if out.startswith("x") else ""))


def test_a_write_error_is_one_line_and_nothing_is_committed(tmp_path, monkeypatch):
    import manitrack.results as results

    dest = tmp_path / "res"

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    with ResultsWriter(dest) as w:
        monkeypatch.setattr(results, "write_bytes_atomic", full)
        with pytest.raises(ResultsError, match="No space left on device; nothing was saved"):
            w.commit({"runs": []})
    assert list(tmp_path.iterdir()) == []
