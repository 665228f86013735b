"""A finished closed-loop run: arrays on the time grid plus metadata.

Metrics, reports, plots and replay consume only a :class:`Rollout`, so a saved run can be
re-analysed and replayed without re-simulating. Rollouts are written atomically (a temporary file
in the same folder, then ``os.replace``), so an interrupted write never leaves a truncated file.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.arrays import load_npz
from manitrack.errors import ResultsError

FORMAT = "manitrack.rollout/2"


def umask() -> int:
    """The process umask (mkstemp and mkdtemp ignore it: 0o600 / 0o700)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@dataclass(frozen=True)
class Rollout:
    """Logged arrays (first axis is time) and JSON-serialisable metadata: one schema for every
    configuration space (``manitrack.rollout/2``; the table: docs/results.md). N samples of
    ``t`` [s]; ``q``, ``r`` (N, *shape); ``v``, ``r_dot``, ``r_ddot``, ``torque`` (as applied
    [N m]; [N] on S^2), ``e`` = q (-) r, ``edot`` = v - tau_(q, r) r_dot (Lemma 1) (N, nv);
    ``phi``, ``W_total`` = phi + 1/2 <<edot, edot>> (Appendix B), ``error`` = |e| [rad] (N,);
    extras: ``ee_pos``, ``ee_pos_ref`` (arms, [m]) and a kernel's ``extras(m)``.
    ``meta['kind']`` is the space's kind ("joint", "attitude", "pointing", ...),
    ``meta['space']`` its name. Arrays are read-only: a writable one is copied, a read-only one
    kept as given (its maker's promise that it is final, so that a long log is not held twice).
    Access them as attributes (``rollout.q``) or ``rollout.arrays['q']``.
    """

    arrays: Mapping[str, np.ndarray]
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if "t" not in self.arrays:
            raise ResultsError("a rollout needs a time array 't'")
        n = len(self.arrays["t"])
        frozen = {}
        for k, v in self.arrays.items():
            if not (isinstance(v, np.ndarray) and not v.flags.writeable):
                v = np.array(v, copy=True)  # a read-only copy, of any dtype
                v.setflags(write=False)
            if v.shape[:1] != (n,):
                raise ResultsError(f"rollout array {k!r} has {v.shape[:1]} samples, but t has {n}")
            frozen[k] = v
        object.__setattr__(self, "arrays", frozen)
        object.__setattr__(self, "meta", json.loads(json.dumps(dict(self.meta))))

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = object.__getattribute__(self, "arrays")
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def __len__(self) -> int:
        return len(self.arrays["t"])

    @property
    def diverged(self) -> bool:
        return bool(self.meta.get("diverged", False))

    def save(self, path: str | os.PathLike) -> Path:
        """Write a compressed ``.npz`` atomically and return its path."""
        meta = {**self.meta, "format": FORMAT}
        return write_atomic(Path(path).with_suffix(".npz"), lambda fh: savez_compressed(
            fh, {"__meta__": np.array(json.dumps(meta)), **self.arrays}))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Rollout:
        """Read a rollout written by :meth:`save`; a missing or corrupt file is a ResultsError."""
        path = Path(path)
        if not path.is_file():
            raise ResultsError(
                f"no rollout file at {path}: pass a .npz written by 'manitrack run' or "
                "'manitrack compare' (or the results folder that holds them)")
        try:
            arrays = load_npz(path, ResultsError, str(path))
            if "__meta__" not in arrays:
                raise ResultsError(f"{path} is an .npz but not a manitrack rollout (no metadata)")
            meta = json.loads(str(arrays.pop("__meta__")))
        except ResultsError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
            raise ResultsError(f"{path} is corrupt or not a manitrack rollout: {exc}") from exc
        if meta.get("format") != FORMAT:
            raise ResultsError(
                f"{path} has format {meta.get('format')!r}; this manitrack reads {FORMAT!r}: "
                "re-run it with this version")
        return cls(arrays=arrays, meta=meta)


def savez_compressed(fh, arrays: Mapping[str, np.ndarray]) -> None:
    """``np.savez_compressed(fh, **arrays)``, the same bytes, with each large C-contiguous array
    compressed straight from its buffer in 1 MB pieces (docs/results.md)."""
    fmt = np.lib.format
    with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for key, a in arrays.items():
            a = np.asanyarray(a)
            with archive.open(key + ".npy", "w", force_zip64=True) as out:
                if a.nbytes < 2**20 or not a.flags.c_contiguous or a.dtype.hasobject:
                    fmt.write_array(out, a, allow_pickle=False)
                    continue
                fmt.write_array_header_1_0(out, fmt.header_data_from_array_1_0(a))
                data = a.reshape(-1).view(np.uint8).data
                for k in range(0, len(data), 2**20):
                    out.write(data[k:k + 2**20])


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Write JSON atomically (temporary file + rename)."""
    return write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def write_bytes_atomic(path: str | os.PathLike, payload: bytes) -> Path:
    """Write bytes atomically (:func:`write_atomic`)."""
    return write_atomic(path, lambda fh: fh.write(payload))


def write_atomic(path: str | os.PathLike, write: Callable[[Any], Any]) -> Path:
    """Write a file atomically: ``write(fh)`` into a temporary file in the same folder, then
    ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
