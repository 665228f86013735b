"""Results folders: one format for every command, written whole, locked while written.

``<out>/summary.json`` (``{"format": FORMAT, "kind", ..., "runs": [{"label", "file", ...}]}``),
one ``<label>.npz`` Rollout per run, the plots, ``replay.html``; a sweep's folder (kind
"sweep") holds its table and chunks instead (:mod:`manitrack.sweep.run`). :func:`claim` checks
and locks the destination before any work; :class:`ResultsWriter` builds the folder in a hidden
sibling and swaps it in once summary.json is written; every write error is one
:class:`~manitrack.errors.ResultsError` line. JSON is strict (:func:`to_json`) and paths are
written relative to the folder. The rules, the swap and the leftovers: docs/results.md.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.errors import ResultsError
from manitrack.rollout import Rollout, umask, write_bytes_atomic

FORMAT = "manitrack.results/1"
KINDS = ("run", "compare", "attitude", "pointing", "pose", "sweep")
SUMMARY = "summary.json"
HOLDER = ".manitrack-lock"  # who holds the folder's lock (read only to name them)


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


def relative_paths(obj: Any, folder: str | os.PathLike) -> Any:
    """``obj`` with every string that is an absolute path (a whole value, not "N m/rad")
    written relative to ``folder``."""
    if isinstance(obj, str):
        kind, colon, rest = obj.partition(":")
        if colon and kind in ("urdf", "registry") and os.path.isabs(rest):  # a model's source
            return f"{kind}:{relative_paths(rest, folder)}"
        return os.path.relpath(obj, Path(folder).absolute()) if os.path.isabs(obj) else obj
    if isinstance(obj, os.PathLike):
        return relative_paths(os.fspath(obj), folder)
    if isinstance(obj, Mapping):
        return {k: relative_paths(v, folder) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [relative_paths(v, folder) for v in obj]
    return obj


def save_portable(rollout: Rollout, path: Path, folder: Path) -> None:
    """Save ``rollout`` at ``path``, its paths relative to ``folder`` (where it will be read).
    Its robot entry stays loadable by replay: a registry robot by its name alone, a URDF's
    paths relative to ``folder`` (:func:`resolve_robot_meta` reads them back)."""
    meta = relative_paths(dict(rollout.meta), folder)
    if isinstance(info := rollout.meta.get("robot"), dict):
        info, spec, source = dict(info), str(info.get("spec", "")), str(info.get("source", ""))
        file = spec.endswith(".toml")  # a robot file given by its path
        if source.startswith(("registry:", "example-robot-data:")) and not file:
            info.update(package_dirs=[], spec=info.get("name", info.get("spec")))
            if source.startswith("registry:"):
                info["source"] = f"registry:{info.get('name')}"
        elif source.startswith("urdf:") or os.path.isabs(spec) or file:
            spec = os.path.relpath(Path(spec).resolve(), folder.resolve())
            kind = source.partition(":")[0]
            info.update(paths_relative_to="results folder", spec=spec, source=f"{kind}:{spec}",
                        package_dirs=[os.path.relpath(Path(p).resolve(), folder.resolve())
                                      for p in info.get("package_dirs", [])])
        meta["robot"] = relative_paths(info, folder)
    Rollout(arrays=rollout.arrays, meta=json.loads(to_json(meta))).save(path)


def resolve_robot_meta(info: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """Inverse of :func:`save_portable` on a robot entry read from disk (replay)."""
    info = dict(info)
    if info.get("paths_relative_to") == "results folder":
        info["spec"] = str((folder / str(info["spec"])).resolve())
        info["package_dirs"] = [str((folder / p).resolve()) for p in info.get("package_dirs", [])]
    return info


# ----------------------------------------------------------------------------- checks
def read_summary(path: Path) -> dict[str, Any] | None:
    """The summary.json of ``path`` if manitrack wrote it (a ``format`` key), else None."""
    try:
        data = json.loads((path / SUMMARY).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("format"), str) else None


def _nearest_existing(path: Path) -> Path:
    return next(p for p in (path.absolute(), *path.absolute().parents) if p.exists())


def _check_name(path: Path, option: str, what: str) -> Path:
    if str(path) in ("", ".") or path.name in ("", ".", ".."):
        raise ResultsError(f"{option} {str(path)!r}: give a {what} name, such as "
                           f"{option} results/mine")
    if "\0" in str(path):
        raise ResultsError(f"{option} {str(path)!r} holds a NUL byte; choose another name")
    limit = os.pathconf(_nearest_existing(path.parent), "PC_NAME_MAX")
    if len(os.fsencode(path.name)) > limit - 40:  # room for the .<name>.<pid>.<random>.partial
        raise ResultsError(f"{option} {path.name[:40]}...: the name is longer than the "
                           f"{limit - 40} bytes this file system allows here; choose a shorter one")
    return path


def check_writable_file(path: str | os.PathLike) -> Path:
    """Refuse, before any work, an --html file that cannot be written (a folder, read-only)."""
    path = _check_name(Path(path), "--html", "file")
    if path.suffix.lower() not in (".html", ".htm"):
        raise ResultsError(f"--html {path}: the file name must end in .html or .htm")
    if path.is_dir():
        raise ResultsError(f"--html {path} is a folder; give a file name such as "
                           f"{path / 'replay.html'}")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise ResultsError(f"--html {path}: {base} is a file, not a folder")
    target = path if path.exists() else base
    if not os.access(target, os.W_OK) or (target is base and not os.access(base, os.X_OK)):
        raise ResultsError(f"--html {path}: {target} is not writable; choose another place")
    return path


def check_destination(dest: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse, before any work, a folder that cannot be created or written, or that manitrack
    did not write (a file, a folder of other files)."""
    dest = _check_name(Path(dest), option, "folder")
    if dest.exists() and not dest.is_dir():
        raise ResultsError(f"{option} {dest} exists and is a file, not a results folder; choose "
                           "another --out")
    if _contents(dest) and read_summary(dest) is None:
        raise ResultsError(
            f"{option} {dest} is a folder that manitrack did not write (no {SUMMARY} with a "
            "'format' key); it would be replaced whole. Choose another --out, or empty it")
    base = _nearest_existing(dest if dest.is_dir() else dest.parent)
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise ResultsError(f"{option} {dest}: {base} is not a writable folder; choose another "
                           "--out")
    return dest


def _contents(folder: Path) -> list[str]:
    """The names in ``folder`` (none if absent), the lock holder's note aside."""
    return [n for n in os.listdir(folder) if n != HOLDER] if folder.is_dir() else []


def load_summary(folder: str | os.PathLike) -> dict[str, Any]:
    """The summary of a complete results folder; a ResultsError for anything else (no or
    another format, a sweep's folder, a run ``file`` not a plain name inside it, or missing)."""
    folder = Path(folder)
    path = folder / SUMMARY
    if not path.is_file():
        raise ResultsError(
            f"{folder} has no {SUMMARY}: it is not a complete manitrack results folder (an "
            "interrupted run, or another folder). Re-run the command that writes it")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path} is not valid JSON ({exc}); re-run the command") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise ResultsError(f"{path} has format {found!r}, expected {FORMAT!r} (a folder written "
                           "by another version); re-run the command that wrote it")
    if data.get("kind") == "sweep":
        raise ResultsError(f"{folder} is a sweep's folder: its runs are the rows of table.csv "
                           "(with --keep-logs, their logs are in logs/)")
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


# ----------------------------------------------------------------------------- the lock
class Claim(contextlib.AbstractContextManager):
    """A destination folder taken by :func:`claim`: it exists and this process holds its lock;
    :meth:`release` (or the ``with`` block's end) lets it go, removing the folders it created
    if still empty."""

    def __init__(self, path: Path, fd: int, created: list[Path]):
        self.path, self.fd, self.created = path, fd, created

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                if os.fstat(self.fd).st_ino == os.stat(self.path).st_ino:  # still our folder
                    os.unlink(self.path / HOLDER)
            os.close(self.fd)  # releases the lock
            self.fd = -1
        for d in self.created:  # deepest first
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty


def claim(dest: str | os.PathLike, *, option: str = "--out", keep: bool = False,
          default: bool = False) -> Claim:
    """Take and lock ``dest`` for this command; refuse what must not be used. A folder that
    holds results is taken only with ``keep`` (``--overwrite``, ``--resume``); with ``default``
    (no ``--out``) the first free sibling ``<dest>-2``, ... instead (:attr:`Claim.path`)."""
    dest = Path(dest)
    for k in range(1, 1000):
        path = dest if k == 1 else dest.with_name(f"{dest.name}-{k}")
        _remove_leftovers(path)
        try:
            check_destination(path, option)
            taken = _take(path, option)
        except ResultsError:
            if default and path.exists():
                continue  # another's folder, or one being written: the next number
            raise
        if keep or not _contents(path):
            return taken
        taken.release()
        if not default:
            what = read_summary(path) or {}
            sweep = what.get("kind") == "sweep"
            raise ResultsError(
                f"{option} {path} holds results already ({what.get('kind', 'a run')}"
                f"{' ' + str(what['name']) if sweep else ''}); pass --overwrite to replace "
                f"them{', --resume to finish it' if sweep else ''}, or choose another --out")
    raise ResultsError(f"{dest}: 999 numbered folders exist already; give --out")


def _take(path: Path, option: str) -> Claim:
    """Create ``path`` (and its parents) if missing, and lock it; refuse if another holds it."""
    missing = [p for p in (path.absolute(), *path.absolute().parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise ResultsError(f"{option} {path}: cannot create the folder ({exc.strerror}); "
                           "choose another --out") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        try:
            holder = (path / HOLDER).read_text().strip()
        except OSError:
            holder = "a process that is starting"
        raise ResultsError(f"{option} {path} is being written by another command ({holder}); "
                           "wait for it to finish, or choose another --out") from None
    taken = Claim(path, fd, missing)
    if os.fstat(fd).st_ino != os.stat(path).st_ino:  # swapped while we opened it: the new one
        taken.release()
        return _take(path, option)
    with contextlib.suppress(OSError):
        who = f"pid {os.getpid()}: manitrack {' '.join(sys.argv[1:])}"
        write_bytes_atomic(path / HOLDER, (who + "\n").encode())
    return taken


def _remove_leftovers(dest: Path) -> None:
    """Remove the ``.partial`` / ``.old`` folders of dead processes beside ``dest``; a ``.old``
    (a swap cut short) is put back first if ``dest`` is missing or empty."""
    pattern = re.compile(rf"\.{re.escape(dest.name)}\.(\d+)\.(?:[^.]+\.partial|old)")
    parent = dest.absolute().parent
    for name in os.listdir(parent) if parent.is_dir() else []:
        match = pattern.fullmatch(name)
        if match is None or int(match[1]) == os.getpid() or _alive(int(match[1])):
            continue
        if name.endswith(".old") and not _contents(dest) and (parent / name / "previous").is_dir():
            with contextlib.suppress(OSError):
                if dest.is_dir():
                    shutil.rmtree(dest)
                os.rename(parent / name / "previous", dest)
        shutil.rmtree(parent / name, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # alive, another user's
    return True


# ----------------------------------------------------------------------------- the writer
class ResultsWriter:
    """Build a results folder beside its destination and swap it into place when complete.

    Opened before simulating (it claims ``dest``: :attr:`dest` is the folder taken), then
    ``save_rollout`` / ``write_bytes`` and ``commit(summary)`` (summary.json last, then the
    swap). Leaving the block without :meth:`commit` leaves ``dest`` as it was.
    """

    def __init__(self, dest: str | os.PathLike, *, kind: str = "run", option: str = "--out",
                 overwrite: bool = False, default: bool = False):
        if kind not in KINDS:
            raise ResultsError(f"unknown results kind {kind!r}; one of {', '.join(KINDS)}")
        self.kind, self.tmp, self.committed, self.saving = kind, None, False, None
        self.saver = ThreadPoolExecutor(1, thread_name_prefix="save")
        self.claim = claim(dest, option=option, keep=overwrite, default=default)
        self.dest = self.claim.path

    def __enter__(self) -> ResultsWriter:
        try:
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.{os.getpid()}.",
                                             suffix=".partial", dir=self.dest.absolute().parent))
            os.chmod(self.tmp, 0o777 & ~umask())
        except OSError as exc:
            self.claim.release()
            raise ResultsError(f"cannot create the results folder {self.dest}: {exc}") from exc
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.saver.shutdown()  # the run being saved is written (its error, if any, is moot)
        if self.tmp is not None and not self.committed:
            shutil.rmtree(self.tmp, ignore_errors=True)
        self.claim.release()

    @property
    def folder(self) -> Path:
        """The temporary folder being written (files go here until :meth:`commit`), once the run
        being saved is written (what comes next, the plots, has its memory back)."""
        if self.tmp is None:
            raise ResultsError("ResultsWriter used outside its 'with' block")
        self._saved()
        return self.tmp

    def save_rollout(self, label: str, rollout: Rollout) -> str:
        """Save one run as ``<label>.npz`` (no separators or dots: "trace+tau_L.npz"; paths
        relative to the folder) by a thread, one at a time, and return its name; a write error
        is raised by the next folder or commit."""
        name = (re.sub(r"[^A-Za-z0-9_+=-]+", "_", label).strip("_") or "run") + ".npz"
        path = self.folder / name  # (after the previous save)
        self.saving = self.saver.submit(save_portable, rollout, path, self.dest)
        return name

    def _saved(self) -> None:
        """Wait for the run being saved; its write error as one ResultsError line."""
        saving, self.saving = self.saving, None
        if saving is not None:
            with write_errors(self.dest):
                saving.result()

    def write_bytes(self, name: str, payload: bytes) -> str:
        if Path(name).name != name:
            raise ResultsError(f"results file name {name!r} must be a plain file name")
        with write_errors(self.dest):
            write_bytes_atomic(self.folder / name, payload)
        return name

    def commit(self, summary: Mapping[str, Any]) -> dict[str, Any]:
        """Write summary.json (once the run being saved is written) and swap the folder in;
        return the summary."""
        with write_errors(self.dest):
            out = write_summary(self.folder, self.kind, summary, self.dest)
        old = self.dest.absolute().parent / f".{self.dest.name}.{os.getpid()}.old"
        with _signals_held():  # no signal between the two renames: the old folder never aside
            with write_errors(self.dest):
                old.mkdir()
                os.rename(self.dest, old / "previous")
                try:
                    os.rename(self.folder, self.dest)
                except OSError:
                    os.rename(old / "previous", self.dest)
                    raise
            self.committed = True
            shutil.rmtree(old, ignore_errors=True)
        return out


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM noted, and handled as before once the block is done."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    held = {s: signal.signal(s, lambda n, _: pending.append(n))
            for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in held.items():
            signal.signal(s, handler)
        for s in pending[:1]:  # delivered again: to its handler, or its default action
            signal.raise_signal(s)


def write_summary(folder: Path, kind: str, summary: Mapping[str, Any],
                  dest: Path | None = None) -> dict[str, Any]:
    """Write ``folder/summary.json`` (format and kind first, paths relative to ``dest``, by
    default ``folder``); return it as written."""
    out = {"format": FORMAT, "kind": kind,
           **{k: v for k, v in summary.items() if k not in ("format", "kind")}}
    out = json.loads(to_json(relative_paths(out, dest or folder)))
    write_bytes_atomic(folder / SUMMARY, (to_json(out) + "\n").encode())
    return out


@contextlib.contextmanager
def write_errors(dest: Path, kept: str = "nothing was saved there"):
    """A write error (a full disk, a folder gone read-only) as one ResultsError line."""
    try:
        yield
    except OSError as exc:
        raise ResultsError(f"cannot write the results folder {dest}: {exc.strerror or exc}; "
                           f"{kept}") from exc


# ----------------------------------------------------------------------------- tables
def format_table(rows: Iterable[Mapping[str, Any]],
                 columns: Sequence[tuple[str, str, str]]) -> str:
    """The one table style of every command: fixed-width columns, a rule under the header,
    numbers right-aligned, text left-aligned; a column "-" on every row is left out, a title
    wider than its cells split over two header lines. ``columns``: (key, title, format), format
    a ``str.format`` spec or ``"mm"`` (metres in millimetres); None shows "-", non-finite "n/a".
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
