"""What a sweep writes: chunk files as they finish, then the table, plots and report.

The folder's layout is in docs/results.md; list cells (per-joint metrics) are strict JSON text.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.results import relative_paths
from manitrack.rollout import write_bytes_atomic
from manitrack.sweep.spec import SweepSpec

#: (column, label, log scale) of the metrics that plots and the report show
HEADLINE = (
    ("max_error_after_transient_rad", "max |e| after transient [rad]", True),
    ("rms_error_rad", "RMS |e| [rad]", True),
    ("final_error_rad", "final |e| [rad]", True),
    ("ee_rms_error_m", "EE RMS error [m]", True),
    ("torque_rms_Nm", "RMS |tau| [N m]", False),
    ("saturated_fraction", "saturated fraction", False),
)
BINS = 8  # a random axis is shown in this many quantile bins
FP_KEY = "manitrack.chunk"  # the chunk file's metadata key holding its fingerprint


def chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk-{k:05d}.parquet"


def chunk_fingerprint(spec: SweepSpec, indices: list[int]) -> str:
    """What a chunk file must carry to count as this sweep's chunk: the sweep and its runs."""
    return hashlib.sha256(f"{spec.fingerprint()}:{indices}".encode()).hexdigest()[:16]


def _table(rows: list[dict[str, Any]], out: Path, fingerprint: str | None = None):
    import pyarrow as pa

    rows = relative_paths(rows, out)  # a URDF's, a CSV's path: relative to the folder
    columns = dict.fromkeys(c for row in rows for c in row)  # every row's, in first-seen order
    table = pa.table({c: pa.array([row.get(c) for row in rows]) for c in columns})
    return table if fingerprint is None else table.replace_schema_metadata({FP_KEY: fingerprint})


def _parquet_bytes(table) -> bytes:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def write_chunk(out: Path, k: int, rows: list[dict[str, Any]], fingerprint: str) -> None:
    write_bytes_atomic(chunk_path(out, k), _parquet_bytes(_table(rows, out, fingerprint)))


def read_chunk(out: Path, k: int, fingerprint: str) -> tuple[list[dict[str, Any]] | None, str]:
    """(rows of chunk k, "") if it is there and this sweep's, else (None, why not: "" if not
    written yet); a chunk that is not is run again."""
    import pyarrow.parquet as pq

    path = chunk_path(out, k)
    if not path.is_file():
        return None, ""
    try:
        table = pq.read_table(path)
    except Exception:  # noqa: BLE001 - a damaged chunk is simply run again
        return None, "is damaged"
    if (table.schema.metadata or {}).get(FP_KEY.encode()) != fingerprint.encode():
        return None, "is not this sweep's (its fingerprint differs)"
    if not {"run", "law", "status", "engine"} <= set(table.column_names):
        return None, "has other columns"
    return table.to_pylist(), ""


def write_table(out: Path, rows: list[dict[str, Any]]) -> None:
    """table.parquet and table.csv, rows in run order."""
    import pyarrow.csv as pcsv

    rows = sorted(rows, key=lambda r: r["run"])
    table = _table(rows, out)
    write_bytes_atomic(out / "table.parquet", _parquet_bytes(table))
    buf = io.BytesIO()
    pcsv.write_csv(table, buf)
    write_bytes_atomic(out / "table.csv", buf.getvalue())


# ---------------------------------------------------------------------- statistics
def _values(rows, column) -> np.ndarray:
    return np.array([np.nan if r.get(column) is None else float(r[column]) for r in rows
                     if r.get("status") == "ok"], float)


def _stats(x: np.ndarray) -> tuple[float, float, float]:
    x = x[np.isfinite(x)]
    if not x.size:
        return (np.nan,) * 3
    lo, med, hi = np.percentile(x, [5, 50, 95])
    return float(med), float(lo), float(hi)


def _axis_bins(spec: SweepSpec, rows, axis: str):
    """(x positions, labels, rows per position) for a grid axis (its values) or a random one."""
    if axis in spec.grid:
        values = list(spec.grid[axis])
        groups = [[r for r in rows if r.get(axis) == v] for v in values]
        x = [float(v) if isinstance(v, (int, float)) else k for k, v in enumerate(values)]
        return x, [str(v) for v in values], groups
    vals = np.array([float(r[axis]) for r in rows])
    edges = np.unique(np.quantile(vals, np.linspace(0, 1, BINS + 1))) if len(vals) else []
    bins = [(f"{a:.3g}-{b:.3g}", [r for r, v in zip(rows, vals, strict=True) if a <= v <= b])
            for a, b in zip(edges[:-1], edges[1:], strict=True)]
    bins = [(label, sel) for label, sel in bins if sel]
    return ([float(np.median([float(r[axis]) for r in sel])) for _, sel in bins],
            [label for label, _ in bins], [sel for _, sel in bins])


def _by_law(spec: SweepSpec, rows):
    return {law: [r for r in rows if r["law"] == law] for law in spec.laws}


# ---------------------------------------------------------------------- plots
def write_plots(out: Path, spec: SweepSpec, rows: list[dict[str, Any]],
                pool=None) -> list[str]:
    """Each metric against each axis (median and 5-95% band per law), then ``box.png``; one
    figure per file, the others drawn on the ``pool``'s workers (an Executor) beside this one."""
    jobs = [*spec.axes, None]  # None: the box plot
    futures = [pool.submit(_figure, out, spec, rows, a) for a in jobs[1:]] if pool else []
    return [*(_figure(out, spec, rows, a) for a in (jobs[:1] if pool else jobs)),
            *(f.result() for f in futures)]


def _figure(out: Path, spec: SweepSpec, rows, axis: str | None) -> str:
    from manitrack.report import fixed_layout, pyplot, save_png

    by_law = _by_law(spec, rows)
    metrics = [m for m in HEADLINE if np.isfinite(_values(rows, m[0])).any()]  # (NaN: no EE)
    ncol = 3
    nrow = max(1, -(-len(metrics) // ncol))
    fig, axes = pyplot().subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    numeric = all(isinstance(r.get(axis), (int, float)) and not isinstance(r.get(axis), bool)
                  for r in rows)
    for (col, label, log), ax in zip(metrics, axes.flat, strict=False):
        if axis is None:  # a box per law
            data = [d[np.isfinite(d)] for d in (_values(r, col) for r in by_law.values())]
            ax.boxplot([d if d.size else [np.nan] for d in data], whis=(5, 95), showfliers=True)
            ax.set_xticks(range(1, len(by_law) + 1), list(by_law), rotation=20)
            log = log and any(d.size and d.min() > 0 for d in data)
        for law, law_rows in by_law.items() if axis is not None else ():
            x, labels, groups = _axis_bins(spec, law_rows, axis)
            st = np.array([_stats(_values(g, col)) for g in groups]).reshape(-1, 3)
            if not len(x):
                continue
            xs = np.asarray(x, float) if numeric else np.arange(len(x))
            line, = ax.plot(xs, st[:, 0], marker="o", label=law)
            ax.fill_between(xs, st[:, 1], st[:, 2], color=line.get_color(), alpha=0.2)
            if not numeric:
                ax.set_xticks(xs, labels, rotation=30)
        if log:
            ax.set_yscale("log")
        if axis is not None:
            unit = spec.units.get(axis)
            ax.set_xlabel(axis if unit is None else f"{axis} [{unit}]")
        ax.set(ylabel=label)
        ax.grid(True, alpha=0.3)
    if axis is not None:
        axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"{spec.name}: " + (f"metrics against {axis} (median, 5-95% band)" if axis
                                     else "every run, by law (whiskers 5-95%)"))
    fixed_layout(fig, right=0.15, bottom=0.75)  # margins [in]: no tight-bbox search
    fig.subplots_adjust(wspace=0.45)  # room for the y labels between the columns
    name = f"vs_{axis.replace('.', '_')}.png" if axis else "box.png"
    return "plots/" + save_png(fig, out / "plots" / name)  # closes the figure


# ---------------------------------------------------------------------- report
def _g(v: float) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.3g}"


def _md(head, rows, rule: str = "---|") -> list[str]:
    """A Markdown table (``head`` and each row are lists of cells), then a blank line."""
    def line(cells) -> str:
        return f"| {' | '.join(map(str, cells))} |"

    return [line(head), "|---|" + rule * (len(head) - 1), *map(line, rows), ""]


def _median_table(title: str, corner: str, key: str, values, groups: dict):
    """``title``, then one row per group: the median of the first headline metric over the
    group's runs with ``key`` = each of ``values`` (one column each)."""
    return [title, "", *_md([corner, *values], [
        [name, *(_g(_stats(_values([r for r in group if r.get(key) == v], HEADLINE[0][0]))[0])
                 for v in values)] for name, group in groups.items()], "---:|")]


def summary_counts(rows) -> dict[str, int]:
    status = Counter(r["status"] for r in rows)
    return {"runs": len(rows), **{k: status[k] for k in ("ok", "diverged", "failed")}}


def write_report(out: Path, spec: SweepSpec, rows: list[dict[str, Any]], summary: dict,
                 plots: list[str]) -> str:
    lines = [f"# Sweep `{spec.name}`", ""]
    base = ", ".join(f"{k} = {json.dumps(v)}"
                     for k, v in relative_paths(spec.base, out).items()) or "defaults"
    lines += [f"{summary['runs']} runs: {len(spec.laws)} laws ({', '.join(spec.laws)}) at "
              f"{summary['runs'] // max(1, len(spec.laws))} points. Base experiment: {base}.", ""]
    if spec.axes:
        lines += _md(["swept key", "values"], [
            *([k, f"grid: {', '.join(str(x) for x in v)}"] for k, v in spec.grid.items()),
            *([k, f"{d} {f'mean {a:g}, std {b:g}' if d == 'normal' else f'[{a:g}, {b:g}]'}, "
                  f"{spec.draws} draws, seed {spec.seed}"]
              for k, (d, a, b) in spec.random.items())])
    if spec.draws and not spec.random:
        lines += [f"{spec.draws} draws of the run seed (initial error direction, random "
                  f"reference, noise) from seed {spec.seed}.", ""]
    eng = summary["engines"]
    lines.append(f"Engine: {summary['engine']}; {eng.get('lockstep', 0)} runs stepped in "
                 f"lockstep, {eng.get('serial', 0)} on the serial runner.")
    for note, count in summary.get("serial_reasons", {}).items():
        lines.append(f"- serial ({count} runs): {note}")
    lines += ["", f"Outcome: {summary['ok']} ok, {summary['diverged']} diverged, "
              f"{summary['failed']} failed; wall time {summary['wall_time_s']:.1f} s, set-up "
              f"and this report included ({summary['run_time_s']:.1f} s running the runs).", ""]
    by_law = _by_law(spec, rows)
    lines += ["Per law, median [5%, 95%] over the runs that finished:", "", *_md(
        ["law", *(lab.replace("|", "\\|") for _, lab, _ in HEADLINE)],
        [[law, *("{} [{}, {}]".format(*map(_g, _stats(_values(law_rows, col))))
                 for col, _, _ in HEADLINE)] for law, law_rows in by_law.items()])]
    # for each grid axis, the median of the first headline metric per value and law
    label = HEADLINE[0][1]
    pooled = " (median over the other axes)" if len(spec.axes) > 1 or spec.draws else ""
    grid = {k: v for k, v in spec.grid.items() if k in spec.axes}  # (not what names a law)
    for axis, values in grid.items():
        lines += _median_table(f"{label} against {axis}{pooled}:", "law", axis, values, by_law)
    if len(grid) == 2 and not spec.random and not spec.draws:
        (a, values_a), (b, values_b) = grid.items()
        for law, law_rows in by_law.items():
            lines += _median_table(
                f"{law}: {label} against {a} (rows) and {b} (columns):", f"{a} \\ {b}", b,
                values_b, {va: [r for r in law_rows if r.get(a) == va] for va in values_a})
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        lines += ["Runs that did not finish:", ""]
        for r in bad[:20]:
            why = r.get("diverged_reason") if r["status"] == "diverged" else r.get("error")
            lines.append(f"- run {r['run']} ({r['law']}): {r['status']}: {why}")
        if len(bad) > 20:
            lines.append(f"- ... and {len(bad) - 20} more (see table.csv)")
        lines.append("")
    lines += ["Plots: " + ", ".join(f"[{p}]({p})" for p in plots), ""]
    text = "\n".join(lines)
    write_bytes_atomic(out / "report.md", text.encode())
    return text

