"""An experiment described once: a frozen dataclass whose fields carry their metadata.

Each case (:mod:`manitrack.cases`) makes its Experiment's fields with :func:`param`; from them
this module derives the checks (:func:`validate`, one message naming the key and its flag), the
flags (:func:`add_flags`, ``--omega-n`` for ``omega_n``), the keys of a ``--config`` TOML file
(:func:`load_config`, the flags' names with ``_`` for ``-``) and the sweep axes with their units
(:func:`names`, :func:`units`). docs/experiments.md describes the metadata.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping
from dataclasses import MISSING
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from manitrack.errors import ConfigurationError
from manitrack.model.catalog import did_you_mean

KINDS = ("number", "numbers", "int", "bool", "str", "strs", "table")
#: the metadata of a field (:func:`param`) and its defaults
META = {"help": "", "kind": None, "unit": None, "range": (None, None), "optional": None,
        "choices": None, "what": None, "sizes": None, "flag": True, "type": None, "group": None,
        "metavar": None, "aliases": (), "path": None, "check": None}


def param(default: Any = None, help: str = "", *, factory=None, **meta):
    """A dataclass field with its metadata (:data:`META`; each key: docs/experiments.md).

    ``kind`` (one of :data:`KINDS`) defaults to the field's type's, ``optional`` to ``| None``
    in the type; ``range = (low, high[, "open"])`` bounds a number (inclusive; "open": low
    strict); ``check(key, value)`` replaces the generic checker; ``flag=False``: TOML only.
    """
    if set(meta) - set(META):
        raise TypeError(f"param() got unknown metadata {sorted(set(meta) - set(META))}")
    meta = {**META, "help": help, **meta}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_TYPES = {"float": "number", "tuple[float, ...]": "numbers", "tuple[str, ...]": "strs",
          "bool": "bool", "int": "int", "str": "str", "dict": "table"}


def meta_of(f: dataclasses.Field) -> dict[str, Any]:
    """The metadata of field ``f``, its kind and optional read from its type where not given."""
    meta, base = dict(f.metadata), str(f.type).removesuffix(" | None")
    if meta["kind"] is None:
        meta["kind"] = _TYPES.get(base, "custom")  # (then ``check`` and a flag ``type``)
    if meta["optional"] is None:
        meta["optional"] = str(f.type).endswith("| None")
    return meta


def names(cls) -> list[str]:
    """The keys of an experiment class (its fields, TOML keys and flags' dests)."""
    return [f.name for f in dataclasses.fields(cls)]


def units(cls) -> dict[str, str]:
    """The unit of each field that has one (``"-"``: dimensionless); a table field's unit is a
    dict, of its entries (``trajectory_params.amplitude``)."""
    out = {}
    for f in dataclasses.fields(cls):
        unit = f.metadata.get("unit")
        out.update({f"{f.name}.{k}": u for k, u in unit.items()} if isinstance(unit, dict)
                   else {f.name: unit} if unit else {})
    return out


def flag(key: str) -> str:
    return "--" + key.replace("_", "-")


# ----------------------------------------------------------------------------- validation
def bad(key: str, value: Any, what: str) -> ConfigurationError:
    """The one message of a wrong value: the key (as in the TOML file) and its flag."""
    return ConfigurationError(f"{key} ({flag(key.split('.')[0])}) must be {what}, got "
                              f"{value!r} ({type(value).__name__})")


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_))


def _range_text(range: tuple) -> str:
    """' in [low, high]', ' > low' ("open": low strict)...: the words of a range."""
    low, high, strict = *range[:2], len(range) > 2
    if low is not None and high is not None:
        return f" in {'(' if strict else '['}{low:g}, {high:g}]"
    return f" {'>' if strict else '>='} {low:g}" if low is not None else ""


def number(key: str, v: Any, range: tuple = (None, None)) -> float:
    (low, high, *rest), what = range, "a finite number" + _range_text(range)
    if not is_number(v) or not np.isfinite(v):
        raise bad(key, v, what)
    if low is not None and (v <= low if rest else v < low) or high is not None and v > high:
        raise bad(key, v, what)
    return float(v)


def numbers(key: str, v: Any, range: tuple = (None, None), sizes=None) -> tuple[float, ...]:
    """A number (broadcast to every joint) or a list of numbers (one per joint)."""
    items = v if isinstance(v, (list, tuple, np.ndarray)) else [v]
    if len(items) == 0:
        raise bad(key, v, "a number or a non-empty list of numbers")
    try:
        out = tuple(number(key, x, range) for x in items)
    except ConfigurationError:
        each = f", each{_range_text(range)}" if range[0] is not None else ""
        raise bad(key, v, "a number or a list of numbers" + ("" if sizes else " (one per joint)")
                  + each) from None
    if sizes and len(out) not in sizes:
        raise bad(key, v, f"{' or '.join(map(str, sizes))} numbers")
    return out


def check_value(cls, key: str, value: Any, field: dataclasses.Field | None = None) -> Any:
    """``value`` of field ``key`` of ``cls`` (or ``field``), normalised (tuples, floats)."""
    meta = meta_of(field or next(f for f in dataclasses.fields(cls) if f.name == key))
    kind, v = meta["kind"], value
    if v is None and meta["optional"]:
        return None
    if meta["check"] is not None:
        v = meta["check"](key, v)
    elif kind == "number":
        v = number(key, v, meta["range"])
    elif kind == "numbers":
        v = numbers(key, v, meta["range"], meta["sizes"])
    elif kind == "bool":
        if not isinstance(v, (bool, np.bool_)):
            raise bad(key, v, "true or false (a TOML boolean, not a string)")
        v = bool(v)
    elif kind == "int":
        low = meta["range"][0] or 0
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < low:
            raise bad(key, v, f"an integer >= {low}")
        v = int(v)
    elif kind == "strs":
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
            raise bad(key, v, "a list of strings")
        v = tuple(v)
    elif not isinstance(v, str) or not v:  # "str"
        raise bad(key, v, "a non-empty string")
    options = meta["choices"]
    for name in (v if isinstance(v, tuple) else (v,)) if options else ():
        if name not in options:
            raise ConfigurationError(f"unknown {meta['what'] or key} {name!r}."
                                     f"{did_you_mean(name, list(options))} Choose from "
                                     f"{', '.join(options)}")
    return v


def validate(exp) -> None:
    """Normalise and check every field of the frozen ``exp`` (call it in ``__post_init__``)."""
    for f in dataclasses.fields(exp):
        object.__setattr__(exp, f.name, check_value(type(exp), f.name, getattr(exp, f.name), f))


def as_dict(exp) -> dict[str, Any]:
    """The experiment as plain values (lists for tuples), for summary.json and tables."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(exp).items()}


def check_step_count(duration: float, dt_control: float, log_every: int = 1) -> None:
    """Refuse a run of over 5 million control steps (every command's limit), or one too short
    to log a step (a log needs its first sample and one more)."""
    if duration / dt_control > 5e6:
        raise ConfigurationError(f"{duration} s at {dt_control} s per step is over 5 million "
                                 "steps; shorten the run or lower the control rate")
    if duration < dt_control * log_every * (1 - 1e-9):  # (1e-9: the rounding of the product)
        raise ConfigurationError(
            f"--duration {duration:g} s is shorter than one logged step (--dt-control x "
            f"--log-every = {dt_control * log_every:g} s): lengthen the run or log more often")


# ----------------------------------------------------------------------------- flags
def floats(text: str) -> tuple[float, ...]:
    """'1,2,3' -> (1.0, 2.0, 3.0); one number is a scalar that broadcasts."""
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or comma-separated numbers, got {text!r}") from None


_FLAG_TYPES = {"number": float, "numbers": floats, "int": int, "str": str}


def add_flags(parser, cls, *, groups: Mapping[str, Any] | None = None) -> None:
    """One flag per field of ``cls`` (but ``flag=False`` ones), dest = the field.

    Flags default to None so that a ``--config`` file's value shows through; the help states
    the field's default. Switches come in pairs (``--saturate`` / ``--no-saturate``) so that a
    flag can turn off what a config file turns on. ``groups`` maps a field's group name to an
    argument group (created on first use otherwise).
    """
    groups = dict(groups or {})
    for f in dataclasses.fields(cls):
        meta, group, default = meta_of(f), f.metadata["group"], f.default
        if not meta["flag"]:
            continue
        if group not in groups:
            groups[group] = parser if group is None else parser.add_argument_group(group)
        text = meta["help"]
        if "(default" not in text and all(default is not x for x in (None, False, MISSING)):
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            text += f" (default: {shown})"
        kwargs: dict[str, Any] = {"dest": f.name, "default": None, "help": text}
        if meta["kind"] == "bool":
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = meta["type"] or _FLAG_TYPES[meta["kind"]]
            if meta["choices"] is not None and meta["kind"] == "str":
                kwargs["choices"] = list(meta["choices"])
            if meta["metavar"]:
                kwargs["metavar"] = meta["metavar"]
        groups[group].add_argument(flag(f.name), *meta["aliases"], **kwargs)


def from_args(args, cls) -> dict[str, Any]:
    """The values of ``cls``'s flags that were given (lists as tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k in names(cls)
            if (v := getattr(args, k, None)) is not None}


# ----------------------------------------------------------------------------- TOML files
def read_toml(path: Path, what: str) -> tuple[str, dict[str, Any]]:
    """(text, table) of a TOML file; a ConfigurationError naming ``what`` if it cannot be read."""
    if not path.is_file():
        raise ConfigurationError(f"{what} {path} does not exist")
    try:
        text = path.read_text()
        return text, tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigurationError(f"cannot read {what} {path}: {exc}") from exc


def beside(folder: Path, cls, key: str, value: Any) -> Any:
    """A file's relative paths (fields marked ``path``; a table's ``path`` entry) are read from
    its own folder where they are found there (as a sweep file's ``base``), else as given."""
    def at(v, exists):
        return str(folder / v) if isinstance(v, str) and exists(folder / v) else v

    kind = next((f.metadata["path"] for f in dataclasses.fields(cls) if f.name == key), None)
    if kind == "file":
        return at(value, Path.is_file)
    if kind == "dirs" and isinstance(value, list):
        return [at(v, Path.is_dir) for v in value]
    if kind == "table" and isinstance(value, dict) and "path" in value:
        return {**value, "path": at(value["path"], Path.is_file)}
    return value


def load_config(path: str | Path, cls, *, command: str, case: str, allowed=None,
                convert=None) -> dict[str, Any]:
    """The checked values of a ``--config`` TOML file for experiment class ``cls``: its
    top-level keys are the flags' names, refused unless ``allowed`` (default: the fields);
    ``case = "..."`` may name the case; a key of ``cls.RENAMED`` is refused with its new name;
    ``convert(table)`` turns a command's own keys into fields first. Relative paths are read
    from the file's folder (:func:`beside`)."""
    path = Path(path)
    data = read_toml(path, "experiment file")[1]
    if data.pop("case", case) != case:
        raise ConfigurationError(f"{path}: case is not {case!r}: 'manitrack {command}' reads "
                                 f"{case} experiments")
    for old, new in getattr(cls, "RENAMED", {}).items():
        if old in data:
            flags = ", ".join(flag(k) for k in new)
            raise ConfigurationError(f"{path}: key {old!r} is now {' and '.join(new)} (the "
                                     f"flags' names: {flags}); rename it")
    allowed = names(cls) if allowed is None else allowed
    if unknown := set(data) - set(allowed):
        raise ConfigurationError(
            f"{path}: unknown keys {sorted(unknown)}."
            f"{''.join(did_you_mean(k, sorted(allowed)) for k in sorted(unknown))} "
            f"'manitrack {command}' reads {', '.join(sorted(allowed))}")
    if convert is not None:
        convert(data)
    return {k: check_value(cls, k, beside(path.parent, cls, k, v)) for k, v in data.items()}
