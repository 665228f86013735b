"""A sweep file (its format, with an example: docs/sweeps.md): ``[base]``, a base experiment of
any case, and axes over its keys (``[grid]`` lists, ``[random]`` draws), expanded into the grid
product x the draws x the laws (``controllers``; in the other cases one run per point, named by
its label). Everything is refused before any run starts, with the key named.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.cases import CASES
from manitrack.errors import ConfigurationError, ManitrackError
from manitrack.experiment import beside, check_value, is_number, names, read_toml, units
from manitrack.model.catalog import did_you_mean

#: the distributions of [random]: value drawn from (a, b)
DRAW = {"uniform": lambda rng, a, b: rng.uniform(a, b),
        "normal": lambda rng, a, b: rng.normal(a, b),  # mean, standard deviation
        "log-uniform": lambda rng, a, b: np.exp(rng.uniform(np.log(a), np.log(b)))}
DEFAULT_CHUNK = 64
LAW_KEY = "controllers"
MAX_RUNS = 1_000_000  # rows of one sweep table
RUN_BYTES = 16_000  # [B] a run's memory while its sweep runs: its experiment (2 kB) and its row


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its index (row), law, the swept values and the experiment."""

    index: int
    law: str
    point: dict[str, Any]  # swept key -> value (dotted keys for trajectory_params), and seed
    experiment: Any  # the case's Experiment
    case: str = "arm"


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring). ``runs()`` expands it."""

    name: str
    base: dict[str, Any]
    laws: tuple[str, ...]
    grid: dict[str, tuple]
    random: dict[str, tuple[str, float, float]]
    draws: int
    seed: int
    chunk_size: int = DEFAULT_CHUNK
    case: str = "arm"  # manitrack.cases
    _runs: list = field(default_factory=list, compare=False, repr=False)

    @property
    def axes(self) -> list[str]:
        """The swept keys, grid first (the law, and what names it, is not an axis)."""
        return [k for k in (*self.grid, *self.random) if k not in CASES[self.case].LAW_KEYS]

    @property
    def units(self) -> dict[str, str]:
        """The unit of each key that has one (the case's field metadata)."""
        return units(CASES[self.case].Experiment)

    @property
    def n_runs(self) -> int:
        per_point = len(self.laws) if self.case == "arm" else 1  # else: one run, its label
        return math.prod(len(v) for v in self.grid.values()) * max(1, self.draws) * per_point

    def fingerprint(self) -> str:
        """What makes two sweeps the same (for --resume): every value that defines the runs."""
        blob = json.dumps([self.case, self.base, self.laws,
                           {k: list(v) for k, v in self.grid.items()}, self.random, self.draws,
                           self.seed, self.chunk_size], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def points(self) -> list[dict[str, Any]]:
        """The swept values of each point (grid product x draws), in run order."""
        draws: list[dict[str, Any]] = [{}]
        if self.random or self.draws:  # per draw: its random values, then its seed
            rng = np.random.default_rng(self.seed)
            draws = [{**{k: float(DRAW[d](rng, a, b)) for k, (d, a, b) in self.random.items()},
                      "seed": int(rng.integers(2**31))} for _ in range(max(1, self.draws))]
        grid = [dict(zip(self.grid, combo, strict=True))
                for combo in itertools.product(*self.grid.values())]
        seed = {"seed": self.base.get("seed", 0)}  # a grid seed before a draw's, before the base's
        return [{**p, **{k: v for k, v in (d or seed).items() if k not in p}}
                for p in grid for d in draws]

    def runs(self) -> list[Run]:
        """Every run, in table order: points outer, laws inner. Raises naming the bad value."""
        if self._runs:
            return self._runs
        runs = []
        case = CASES[self.case]
        for point in self.points():
            kwargs = _apply(self.base, point)
            for law in self.laws if self.case == "arm" else (None,):
                try:
                    exp = case.Experiment(**kwargs, **({"controllers": (law,)} if law else {}))
                    law = law or case.labels(exp)[0]
                except (ManitrackError, TypeError, ValueError) as exc:
                    run = f"run {len(runs)} ({describe_point(point)}{', ' + law if law else ''})"
                    raise ConfigurationError(f"{self.name}: {run}: {exc}") from exc
                runs.append(Run(len(runs), law, point, exp, self.case))
        self._runs.extend(runs)
        return runs


def describe_point(point: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in point.items())


def _apply(base: dict[str, Any], point: dict[str, Any]) -> dict[str, Any]:
    sub = "trajectory_params."  # a point's dotted keys are entries of that table
    params = {**(base.get("trajectory_params") or {}),
              **{k.removeprefix(sub): v for k, v in point.items() if k.startswith(sub)}}
    kwargs = {**base, **{k: v for k, v in point.items() if not k.startswith(sub)}}
    return {**kwargs, "trajectory_params": params} if params else kwargs


def _known_keys(where: str, keys, known) -> None:
    """Refuse the first of ``keys`` not in ``known``, with the closest known ones."""
    for key in (k for k in keys if k not in known):
        raise ConfigurationError(f"{where}: unknown key {key!r}.{did_you_mean(key, list(known))}"
                                 f" Known keys: {', '.join(sorted(known))}")


def _flatten(where: str, table: dict[str, Any], fields) -> dict[str, Any]:
    """Axis tables: ``trajectory_params = {amplitude = ...}`` -> ``trajectory_params.amplitude``."""
    out = {}
    for key, value in table.items():
        if key == "trajectory_params" and isinstance(value, dict):
            out.update({f"trajectory_params.{sub}": v for sub, v in value.items()})
        else:
            out[key] = value
    _known_keys(where, [k for k in out if not k.startswith("trajectory_params.")], fields)
    return out


def _distribution(where: str, key: str, value: Any) -> tuple[str, float, float]:
    if not (isinstance(value, dict) and len(value) == 1):
        raise ConfigurationError(
            f"{where}: {key} must be one distribution, e.g. {key} = {{ uniform = [0.0, 1.0] }} "
            f"(one of {', '.join(DRAW)}), got {value!r}")
    (dist, params), = value.items()
    _known_keys(f"{where}: {key}: distribution", [dist], DRAW)
    ok = (isinstance(params, list) and len(params) == 2
          and all(is_number(p) and math.isfinite(p) for p in params))
    names = "mean, standard deviation" if dist == "normal" else "low, high"
    a, b = (float(params[0]), float(params[1])) if ok else (math.nan, math.nan)
    _refuse(f"{where}: {key}", [
        (not ok, f"{dist} takes two finite numbers [{names}], got {params!r}"),
        (dist == "normal" and not b > 0, f"the standard deviation must be > 0, got {b}"),
        (dist != "normal" and not a < b, f"{dist} needs low < high, got [{a}, {b}]"),
        (dist == "log-uniform" and not a > 0, f"log-uniform needs low > 0, got {a}")])
    return dist, a, b


def _refuse(where: str, checks) -> None:
    """Raise the message of the first (bad, message) pair of ``checks`` that is bad."""
    for bad, message in checks:
        if bad:
            raise ConfigurationError(f"{where}: {message}")


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file (see the module docstring); runs are not prepared yet."""
    path = Path(path)
    data = read_toml(path, "sweep file")[1]
    where = path.name
    _known_keys(f"{where}: section", data, ("sweep", "base", "grid", "random"))
    _refuse(where, [(not isinstance(data.get(s, {}), dict), f"[{s}] must be a table, got "
                     f"{data.get(s)!r}") for s in ("sweep", "grid", "random")])
    meta = data.get("sweep", {})
    _known_keys(f"{where}: [sweep]", meta, ("seed", "draws", "chunk_size", "name"))
    base_raw, base_path = data.get("base", {}), path
    if isinstance(base_raw, str):  # a --config file: its paths read from its own folder
        base_path = path.parent / base_raw
        base_raw = read_toml(base_path, "experiment file")[1]
    case_name = base_raw.pop("case", "arm") if isinstance(base_raw, dict) else "arm"
    _refuse(where, [(not isinstance(base_raw, dict),
                     "base must be a table or the path of a --config file"),
                    (not isinstance(case_name, str) or case_name not in CASES,  # (a list: no hash)
                     f"[base] case {case_name!r} is not a case."
                     f"{did_you_mean(str(case_name), list(CASES))} Choose from "
                     f"{', '.join(CASES)}")])
    cls = CASES[case_name].Experiment
    fields = names(cls)
    if case_name == "arm" and "controller" in base_raw:
        base_raw[LAW_KEY] = (base_raw.pop("controller"),)
    _known_keys(f"{where}: [base]", base_raw, fields)
    try:  # (the combination is checked with every run's, in runs())
        base = {k: check_value(cls, k, beside(base_path.parent, cls, k, v))
                for k, v in base_raw.items()}
    except (ManitrackError, TypeError, ValueError) as exc:
        raise ConfigurationError(f"{where}: [base]: {exc}") from exc
    grid = _flatten(f"{where}: [grid]", data.get("grid", {}), fields)
    random = _flatten(f"{where}: [random]", data.get("random", {}), fields)
    _refuse(where, [
        (base.get("compare"), "[base] compare = true runs several laws per point; a sweep runs "
         "one: put the key that varies (error, transport, ...) in [grid]"),
        *((not isinstance(values, list), f"[grid] {key} must be a list of values, got "
           f"{values!r} (a single value belongs in [base])") for key, values in grid.items()),
        *((not values, f"[grid] {key} is empty: give it at least one value")
          for key, values in grid.items()),
        (set(grid) & set(random),
         f"{sorted(set(grid) & set(random))} swept in both [grid] and [random]"),
        (LAW_KEY in random, f"[random] cannot draw {LAW_KEY}; list them in [grid]"),
        ("seed" in random, "[random] cannot draw seed: each draw gets its own seed from "
         "[sweep] seed already")])
    rand = {k: _distribution(f"{where}: [random]", k, v) for k, v in random.items()}
    laws = () if case_name != "arm" else tuple(grid.pop(LAW_KEY)) if LAW_KEY in grid else tuple(
        base.get(LAW_KEY, cls().controllers))
    draws, seed, chunk_size = (meta.get(k, d) for k, d in (
        ("draws", 0 if not rand else None), ("seed", 0), ("chunk_size", DEFAULT_CHUNK)))
    name = str(meta.get("name", path.stem))
    _refuse(where, [
        (draws is None, "[random] needs [sweep] draws = N (how many draws)"),
        *((not (isinstance(v, int) and not isinstance(v, bool) and v >= lo),
           f"[sweep] {key} must be an integer >= {lo}, got {v!r}")
          for key, v, lo in (("draws", draws, 0), ("seed", seed, 0),
                             ("chunk_size", chunk_size, 1))),
        (draws and not rand and "seed" in grid, f"draws = {draws} with a seed grid and no "
         "[random] axis would repeat every run; drop one"),
        (not name or name in (".", "..") or any(c in name for c in "/\\"),
         f"[sweep] name {name!r} names the folder results/sweep-<name>: give a plain name (no "
         "/ or \\, not . or ..), or choose the place with --out"),
        (case_name == "arm" and not laws, "no law to run: give [base] controllers = [...]"),
        (len(set(laws)) < len(laws), f"{', '.join(sorted({w for w in laws if laws.count(w) > 1}))}"
         " listed twice; list each law once")])
    base.pop(LAW_KEY, None)
    spec = SweepSpec(name=name, base=base, laws=laws, grid={k: tuple(v) for k, v in grid.items()},
                     random=rand, draws=draws, seed=seed, chunk_size=chunk_size, case=case_name)
    need, have = spec.n_runs * RUN_BYTES, os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if spec.n_runs > MAX_RUNS or need > have / 2:  # refused before any experiment is built
        raise ConfigurationError(
            f"{where}: {spec.n_runs:,} runs (about {need / 1e9:.1f} GB while it runs) are more "
            f"than one sweep takes (at most {MAX_RUNS:,} runs and half of this machine's "
            f"{have / 1e9:.0f} GB); use fewer draws or grid values, or split it into several "
            "sweep files")
    runs = spec.runs()  # types and ranges of every run, before anything runs
    if case_name != "arm":  # the laws are the runs' labels
        spec = dataclasses.replace(spec, laws=tuple(dict.fromkeys(r.law for r in runs)),
                                   _runs=runs)
    return spec

