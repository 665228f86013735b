"""The time a user waits, end to end, as ratios measured in one process (issue 23).

Figures (docs/main-job.md, "The time a user waits"): ``unit_s`` (100,000 ``mj_step`` of a
one-hinge model), ``deps_core_s`` / ``deps_s`` (importing the libraries), ``import_s``,
``compare_s`` / ``compare_html_s`` (``manitrack compare --robot ur5 --realistic``, with
``--html``), ``sim_s`` (its runs' ``wall_time_s``), ``sweep_wall_s`` / ``sweep_run_s``
(``examples/robustness_sweep.toml``) and ``adaptive_realistic_over_exact``. Targets in units:
``import_s <= deps_core_s + 0.5``, ``compare_s <= deps_s + sim_s + 5``,
``compare_html_s <= compare_s + 5``, ``sweep_wall_s <= 1.5 sweep_run_s + deps_s + 5`` and
``adaptive_realistic_over_exact <= 1.5``. Run:

    python scripts/bench_e2e.py [--json] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

ROOT = Path(__file__).resolve().parent.parent
HINGE = """<mujoco><worldbody><body><joint type="hinge"/>
<geom type="capsule" size="0.05" fromto="0 0 0 0.3 0 0" mass="1"/></body></worldbody></mujoco>"""
DEPS_CORE = "import numpy, scipy.interpolate, mujoco, pinocchio"
DEPS = DEPS_CORE + ", scipy, matplotlib.pyplot"


def unit_seconds(steps: int = 100_000) -> float:
    """[s] ``steps`` calls of ``mj_step`` on a one-hinge model (the best of three)."""
    model = mujoco.MjModel.from_xml_string(HINGE)
    data = mujoco.MjData(model)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - t0)
    return best


#: [s] the least user + system CPU time of each timed command, by its figure's name
CPU: dict[str, float] = {}


def timed(args: list[str], repeats: int, name: str) -> float:
    """[s] wall time of the best of ``repeats`` runs of a command (refused if it fails); its
    least CPU time (of the one child, from ``RUSAGE_CHILDREN``) goes into ``CPU[name]``."""
    best = float("inf")
    for _ in range(repeats):
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
        best = min(best, time.perf_counter() - t0)
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime
        CPU[name] = min(CPU.get(name, float("inf")), cpu)
        if done.returncode != 0:
            raise SystemExit(f"{' '.join(args)} failed (rc {done.returncode}):\n{done.stderr}")
    return best


def manitrack(*args: str) -> list[str]:
    return [sys.executable, "-m", "manitrack.cli", *args]


def runs(folder: Path) -> list[dict]:
    return json.loads((folder / "summary.json").read_text())["runs"]


def per_step(folder: Path, law: str) -> float:
    run = next(r for r in runs(folder) if r["controller"] == law)
    return run["wall_time_s"] / run["n_samples"]


def measure(repeats: int) -> dict:
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench_e2e_") as tmp:
        scratch = Path(tmp)
        fig = {"unit_s": unit_seconds(),
               "deps_core_s": timed([py, "-c", DEPS_CORE], repeats, "deps_core_s"),
               "deps_s": timed([py, "-c", DEPS], repeats, "deps_s"),
               "import_s": timed([py, "-c", "import manitrack"], repeats, "import_s")}
        compare = manitrack("compare", "--robot", "ur5", "--realistic", "--overwrite")  # repeats
        fig["compare_s"] = timed([*compare, "--out", str(scratch / "c")], repeats, "compare_s")
        fig["sim_s"] = sum(r["wall_time_s"] for r in runs(scratch / "c"))
        fig["compare_html_s"] = timed([*compare, "--out", str(scratch / "h"), "--html"], repeats,
                                      "compare_html_s")
        # adaptive-pd alone both ways (both runs share the plotting process's start),
        # alternating, the best per step of each of at least 5 (one run's 5,000 steps, 0.1 s,
        # scatter under load: 0.90 to 1.69 from 3 each, at load 1.3 to 2.1)
        alone = manitrack("compare", "--robot", "ur5", "--controllers", "adaptive-pd",
                          "--overwrite")
        best = {"exact": [], "realistic": []}
        for _ in range(max(repeats, 5)):
            for way, steps in best.items():
                flags = ["--realistic"] if way == "realistic" else []
                timed([*alone, *flags, "--out", str(scratch / way)], 1, f"adaptive_{way}_s")
                steps.append(per_step(scratch / way, "adaptive-pd"))
        fig["adaptive_realistic_over_exact"] = min(best["realistic"]) / min(best["exact"])
        sweep = scratch / "s"
        fig["sweep_wall_s"] = timed(manitrack("sweep", "examples/robustness_sweep.toml", "--out",
                                              str(sweep), "--no-progress", "--overwrite"),
                                    repeats, "sweep_wall_s")
        summary = json.loads((sweep / "summary.json").read_text())  # the last run's
        fig["sweep_run_s"] = summary.get("run_time_s", summary["wall_time_s"])
    unit = fig["unit_s"]
    units = {k.removesuffix("_s") + "_units": v / unit for k, v in fig.items()
             if k.endswith("_s") and k != "unit_s"}
    targets = {
        "import_s <= deps_core_s + 0.5 units": fig["import_s"] <= fig["deps_core_s"] + 0.5 * unit,
        "compare_s <= deps_s + sim_s + 5 units":
            fig["compare_s"] <= fig["deps_s"] + fig["sim_s"] + 5 * unit,
        "compare_html_s <= compare_s + 5 units":
            fig["compare_html_s"] <= fig["compare_s"] + 5 * unit,
        "sweep_wall_s <= 1.5 sweep_run_s + deps_s + 5 units":
            fig["sweep_wall_s"] <= 1.5 * fig["sweep_run_s"] + fig["deps_s"] + 5 * unit,
        "adaptive_realistic_over_exact <= 1.5": fig["adaptive_realistic_over_exact"] <= 1.5,
    }
    return {"figures": fig, "in_units": units, "cpu_s": dict(CPU),  # less disturbed by load
            "manitrack_compare_overhead_cpu_units":
                (CPU["compare_s"] - CPU["deps_s"] - fig["sim_s"]) / unit,
            "manitrack_compare_overhead_units":
                (fig["compare_s"] - fig["deps_s"] - fig["sim_s"]) / unit,
            "import_over_deps_core_units": (fig["import_s"] - fig["deps_core_s"]) / unit,
            "html_over_compare_units": (fig["compare_html_s"] - fig["compare_s"]) / unit,
            "targets": targets, "load_average": os.getloadavg(), "repeats": repeats}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=1,
                        help="runs of each timed command; the minimum is kept (default 1)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    result = measure(args.repeats)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for key, value in result["figures"].items():
        print(f"{key:32s} {value:10.3f}")
    for key, value in result["in_units"].items():
        print(f"{key:32s} {value:10.2f}")
    for key, ok in result["targets"].items():
        print(f"{'PASS' if ok else 'MISS'}  {key}")
    print("load average", " ".join(f"{x:.2f}" for x in result["load_average"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
