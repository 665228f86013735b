"""Results folders: one whole run per folder, written atomically, with one summary schema.

Every command that simulates (``run``, ``compare``, ``attitude``, ``pointing``) writes the same
layout::

    <out>/summary.json     {"format": FORMAT, "command", "robot", "plant", "experiment",
                            "runs": [{"label", "file", <metrics>...}, ...], "plots", "html"}
    <out>/<label>.npz      one Rollout per run (Rollout.load)
    <out>/*.png            the plots that apply
    <out>/replay.html      with --html (no FILE)

How a folder stays whole (:class:`ResultsWriter`):

* the run is built in a hidden temporary sibling ``.<name>.<pid>.<random>.partial`` and moved
  into place by ``os.rename`` only once summary.json is written, so ``<out>`` is always one
  complete run; an interrupted or failed run removes its temporary folder and leaves ``<out>``
  as it was (the folder of a killed process is removed by the next run into the same place);
* the swap (old folder aside, new folder in, old folder deleted) runs under an exclusive
  ``flock`` on the parent folder, so two runs into the same ``--out`` never mix: each builds its
  own temporary folder and the last to finish wins whole;
* an existing ``<out>`` is replaced only if it is a manitrack results folder (summary.json with
  a ``format`` key, or a 0.1.0 summary) or empty; anything else is refused before any work;
* the destination is created (and found writable) before the simulation starts.

summary.json and ``--json`` are strict JSON (:func:`to_json`: NaN and infinities become null)
and hold no absolute path of the machine (:func:`portable`: paths become relative to the results
folder, the manitrack checkout, the Python environment or the home folder). A summary's run
``file`` entries are plain file names inside the folder (:func:`load_summary` refuses others).
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import json
import math
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.errors import ResultsError
from manitrack.rollout import Rollout, umask, write_bytes_atomic

FORMAT = "manitrack.results/1"
SUMMARY = "summary.json"
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the checkout (src/manitrack/..)


# ----------------------------------------------------------------------------- JSON and paths
def to_json(obj: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj``: NaN / inf -> null, numpy scalars and arrays -> lists."""
    return json.dumps(_plain(obj), indent=indent, allow_nan=False)


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):  # numpy scalars and arrays: Python's
        return _plain(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


_ABS_PATH = re.compile(r"(?:(?<=^)|(?<=[\s:=(\"']))(/[^\s:\"'(),;]+)")


def _roots(folder: Path | None) -> list[tuple[Path, str | None]]:
    """(root, label) in the order tried; label None: relative to the results folder."""
    return [*([] if folder is None else [(folder.resolve(), None)]), (_PACKAGE_ROOT, "<manitrack>"),
            (Path(sys.prefix).resolve(), "<python-env>"), (Path.home().resolve(), "~")]


def _portable_path(text: str, folder: Path | None) -> str:
    path = Path(text)
    if not Path("/" + path.parts[1] if len(path.parts) > 1 else "/").exists():
        return text  # not a path of this machine (e.g. a unit such as "/s" after a space)
    resolved = path.resolve()
    for root, label in _roots(folder):
        if resolved == root or root in resolved.parents:
            rel = resolved.relative_to(root).as_posix()
            if label is None:
                return rel or "."
            return f"{label}/{rel}" if rel != "." else label
    if folder is not None:
        return os.path.relpath(resolved, folder.resolve())
    return path.name


def portable(obj: Any, folder: str | os.PathLike | None = None) -> Any:
    """``obj`` with every absolute path inside its strings made machine-independent.

    A path under ``folder`` (the results folder) becomes relative to it; under the manitrack
    checkout ``<manitrack>/...``; under the Python environment ``<python-env>/...``; under the
    home folder ``~/...``; any other path relative to ``folder`` (or its bare name).
    """
    base = None if folder is None else Path(folder)
    if isinstance(obj, str):
        return _ABS_PATH.sub(lambda m: _portable_path(m.group(1), base), obj)
    if isinstance(obj, Mapping):
        return {k: portable(v, base) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [portable(v, base) for v in obj]
    return obj


def portable_robot_meta(info: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """The robot entry of a log, without machine paths but still loadable by replay.

    A registry or example-robot-data robot is found again by its name alone, so its package
    folders are dropped; a URDF's path and package folders become relative to ``folder``
    (``manitrack replay`` resolves them against the folder it reads).
    """
    info = dict(info)
    source = str(info.get("source", ""))
    if source.startswith(("registry:", "example-robot-data:")):
        info["package_dirs"] = []
        info["spec"] = info.get("name", info.get("spec"))
        if source.startswith("registry:"):
            info["source"] = "registry:" + str(info.get("name"))
    elif source.startswith("urdf:") or str(info.get("spec", "")).startswith("/"):
        info["paths_relative_to"] = "results folder"
        info["spec"] = _relative(info.get("spec"), folder)
        info["package_dirs"] = [_relative(p, folder) for p in info.get("package_dirs", [])]
        info["source"] = "urdf:" + info["spec"]
    return portable(info, folder)


def save_portable(rollout: Rollout, path: Path, folder: Path) -> None:
    """Save ``rollout`` at ``path``, its metadata without machine paths (relative to ``folder``,
    where it will be read from)."""
    meta = dict(rollout.meta)
    if isinstance(meta.get("robot"), dict):
        meta["robot"] = portable_robot_meta(meta["robot"], folder)
    Rollout(arrays=rollout.arrays, meta=json.loads(to_json(portable(meta, folder)))).save(path)


def _relative(path: Any, folder: Path) -> str:
    p = Path(str(path))
    if not p.is_absolute():
        p = Path.cwd() / p
    return os.path.relpath(p.resolve(), folder.resolve())


def resolve_robot_meta(info: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """Inverse of :func:`portable_robot_meta` for a folder read from disk (replay)."""
    info = dict(info)
    if info.get("paths_relative_to") == "results folder":
        info["spec"] = str((folder / str(info["spec"])).resolve())
        info["package_dirs"] = [str((folder / p).resolve()) for p in info.get("package_dirs", [])]
    return info


# ----------------------------------------------------------------------------- checks
def is_results_folder(path: Path) -> bool:
    """Whether ``path`` holds a summary.json written by manitrack (any version)."""
    try:
        data = json.loads((path / SUMMARY).read_text())
    except (OSError, ValueError):
        return False
    # 0.1.0 wrote no format key: its compare summaries have "runs", attitude's "controller"
    return isinstance(data, dict) and ("format" in data or "runs" in data or "controller" in data)


def _nearest_existing(path: Path) -> Path:
    return next(p for p in (path.absolute(), *path.absolute().parents) if p.exists())


def check_writable_file(path: str | os.PathLike, option: str = "--html",
                        suffixes: Sequence[str] = (".html", ".htm")) -> Path:
    """Refuse, before any work, a file that cannot be written (a folder, a read-only place)."""
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise ResultsError(f"{option} {path}: the file name must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ResultsError(f"{option} {path} is a folder; give a file name such as "
                           f"{path / ('replay' + suffixes[0])}")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise ResultsError(f"{option} {path}: {base} is a file, not a folder")
    target = path if path.exists() else base
    if not os.access(target, os.W_OK) or (target is base and not os.access(base, os.X_OK)):
        raise ResultsError(f"{option} {path}: {target} is not writable; choose another place")
    return path


def check_destination(dest: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse, before any work, a results folder that cannot be written or must not be replaced.

    ``dest`` may be absent (it is created), an empty folder, or a manitrack results folder (it is
    replaced whole); a file, a folder of other files, or a read-only place is refused.
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ResultsError(f"{option} {dest} exists and is a file, not a results folder; choose "
                           "another --out")
    if dest.is_dir() and any(dest.iterdir()) and not is_results_folder(dest):
        raise ResultsError(
            f"{option} {dest} is a folder that manitrack did not write (no {SUMMARY} with a "
            "'format' key); it would be replaced whole. Choose another --out, or empty it"
        )
    base = _nearest_existing(dest.parent)
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise ResultsError(f"{option} {dest}: {base} is not a writable folder; choose another "
                           "--out")
    return dest


def load_summary(folder: str | os.PathLike) -> dict[str, Any]:
    """The summary of a complete results folder; a ResultsError for anything else.

    Refuses a folder without summary.json (an interrupted 0.1.0 run), a summary without the
    ``format`` key or with another format, a run ``file`` that is not a plain name inside the
    folder, and a listed file that is missing.
    """
    folder = Path(folder)
    path = folder / SUMMARY
    if not path.is_file():
        raise ResultsError(
            f"{folder} has no {SUMMARY}: it is not a complete manitrack results folder (an "
            "interrupted run, or another folder). Re-run the command that writes it"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path} is not valid JSON ({exc}); re-run the command") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ResultsError(
            f"{path} has format {found!r}, expected {FORMAT!r} (a folder written by manitrack "
            "0.1.0 or by a newer version); re-run the command that wrote it"
        )
    runs = data.get("runs")
    if not isinstance(runs, list):
        raise ResultsError(f"{path} has no list of runs; re-run the command that wrote it")
    for run in runs:
        name = run.get("file") if isinstance(run, dict) else None
        if name is None:
            continue  # a refused run has no log
        if (not isinstance(name, str) or Path(name).name != name or name.startswith(".")
                or not name.endswith(".npz")):
            raise ResultsError(f"{path}: run file {name!r} is not a .npz file name inside "
                               f"{folder}; the summary is corrupt, re-run the command")
        if not (folder / name).is_file():
            raise ResultsError(f"{path} lists {name}, which is not in {folder}; re-run the "
                               "command that wrote the folder")
    return data


# ----------------------------------------------------------------------------- the writer
def safe_name(label: str) -> str:
    """A file stem for a run label ("trace+tau_L" -> "trace+tau_L"; no separators or dots)."""
    stem = re.sub(r"[^A-Za-z0-9_+=-]+", "_", label).strip("_")
    return stem or "run"


class ResultsWriter:
    """Build a results folder beside its destination and move it into place when complete.

    Use as a context manager, opened *before* simulating (it checks and reserves the place)::

        with ResultsWriter(out) as w:
            ...simulate...
            w.save_rollout("computed-torque", rollout)
            w.write_bytes("torque.png", png)
            w.commit(summary)      # summary.json written last, then the folder moves into place

    Leaving the block without :meth:`commit` (an error, Ctrl-C, SIGTERM) deletes the temporary
    folder and any parent folders it created, and leaves ``dest`` untouched.
    """

    def __init__(self, dest: str | os.PathLike, option: str = "--out"):
        self.dest = check_destination(dest, option)
        self.tmp: Path | None = None
        self._created: list[Path] = []
        self.committed = False

    def __enter__(self) -> ResultsWriter:
        parent = self.dest.absolute().parent
        missing = [p for p in (parent, *parent.parents) if not p.exists()]
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._created = missing  # deepest first
            _remove_orphans(parent, self.dest.name)
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.{os.getpid()}.",
                                             suffix=".partial", dir=parent))
            os.chmod(self.tmp, 0o777 & ~umask())
        except OSError as exc:
            self._cleanup()
            raise ResultsError(f"cannot create the results folder {self.dest}: {exc}") from exc
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.committed:
            self._cleanup()

    def _cleanup(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        for d in self._created:
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty

    # -- writing into the temporary folder
    @property
    def folder(self) -> Path:
        """The temporary folder being written (files go here until :meth:`commit`)."""
        if self.tmp is None:
            raise ResultsError("ResultsWriter used outside its 'with' block")
        return self.tmp

    def save_rollout(self, label: str, rollout: Rollout) -> str:
        """Save one run as ``<label>.npz`` (metadata made portable); return the file name."""
        name = safe_name(label) + ".npz"
        save_portable(rollout, self.folder / name, self.dest)
        return name

    def write_bytes(self, name: str, payload: bytes) -> str:
        if Path(name).name != name:
            raise ResultsError(f"results file name {name!r} must be a plain file name")
        write_bytes_atomic(self.folder / name, payload)
        return name

    def commit(self, summary: Mapping[str, Any]) -> dict[str, Any]:
        """Write summary.json (format key first) and move the folder into place; return it."""
        out = {"format": FORMAT, **{k: v for k, v in summary.items() if k != "format"}}
        out = json.loads(to_json(portable(out, self.dest)))
        self.write_bytes(SUMMARY, (to_json(out) + "\n").encode())
        parent = self.dest.absolute().parent
        fd = os.open(parent, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)  # one swap at a time in this parent folder
            old = None
            if self.dest.exists():
                check_destination(self.dest)  # may have changed while we simulated
                old = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.", suffix=".old",
                                            dir=parent))
                os.rename(self.dest, old / "previous")
            try:
                os.rename(self.folder, self.dest)
            except OSError:
                if old is not None:
                    os.rename(old / "previous", self.dest)
                raise
            self.committed = True
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        finally:
            os.close(fd)  # releases the lock
        return out


def _remove_orphans(parent: Path, name: str) -> None:
    """Delete temporary folders of ``name`` left by a killed run (SIGKILL, power loss).

    Each temporary folder carries the id of the process that writes it; one whose process no
    longer exists is an orphan. A folder of a live run is left alone.
    """
    for tmp in parent.glob(f".{glob.escape(name)}.*.partial"):
        pid = tmp.name[len(name) + 2:].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(tmp, ignore_errors=True)
        except PermissionError:
            pass  # alive, another user's


# ----------------------------------------------------------------------------- tables
def format_table(rows: Iterable[Mapping[str, Any]],
                 columns: Sequence[tuple[str, str, str]]) -> str:
    """The one table style of every command: fixed-width columns, a rule under the header;
    numbers right-aligned, text (the first column, notes) left-aligned. A column that is "-" on
    every row is left out, and a title wider than its cells is split over two header lines.

    ``columns`` are (key, title, format) with format a ``str.format`` spec such as ``"{:.2e}"``
    or ``"mm"`` (metres shown in millimetres); None shows "-", a non-finite number "n/a".
    """
    body = [[_cell(row.get(key), fmt) for key, _, fmt in columns] for row in rows]
    keep = [i for i in range(len(columns))
            if i == 0 or not body or any(r[i] != "-" for r in body)]
    body = [[r[i] for i in keep] for r in body]
    heads = [_split(columns[i][1], max((len(r[k]) for r in body), default=0))
             for k, i in enumerate(keep)]
    widths = [max(len(h[0]), len(h[1]), *(len(r[k]) for r in body)) for k, h in enumerate(heads)]
    text = [k == 0 or all(not _numeric(r[k]) for r in body) for k in range(len(keep))]
    table = [[h[0] for h in heads], *([[h[1] for h in heads]] if any(h[1] for h in heads)
                                      else []), *body]
    lines = []
    for k, row in enumerate(table):
        cells = [c.ljust(w) if left else c.rjust(w)
                 for c, w, left in zip(row, widths, text, strict=True)]
        lines.append("  ".join(cells).rstrip())
        if k == len(table) - len(body) - 1:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _split(title: str, width: int) -> tuple[str, str]:
    """A title as two header lines at the space that makes it narrowest, if wider than ``width``."""
    spaces = [i for i, c in enumerate(title) if c == " "]
    if len(title) <= width or not spaces:
        return title, ""
    i = min(spaces, key=lambda i: max(i, len(title) - i - 1))
    return title[:i], title[i + 1:]


def _numeric(cell: str) -> bool:
    try:
        float(cell.rstrip("%"))
    except ValueError:
        return cell in ("n/a", "True", "False")
    return True


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    if fmt == "mm":
        return f"{1e3 * value:.3f}"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)
