"""Robustness to model error: each law's tracking error as the controller's model gets worse.

Sweeps the controller's inertia scale (its link masses and inertias x s; the plant keeps the
URDF's) and an unknown end-effector payload, runs augmented PD, computed torque and PD + gravity
on the MuJoCo plant for each setting, and prints the max joint error after the transient. Writes
``robustness.png`` and ``robustness.json`` into --out. Every run is seeded.

Run:  python scripts/robustness_sweep.py --robot panda [--duration 3] [--out results/robustness]
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from manitrack import Experiment, compute_metrics, run_experiment
from manitrack.rollout import write_bytes_atomic, write_json_atomic

LAWS = ("augmented-pd", "computed-torque", "pd-gravity")


def sweep(robot: str, axis: str, values, duration: float) -> dict[str, list[float]]:
    out = {law: [] for law in LAWS}
    for k, value in enumerate(values):
        print(f"  [{k + 1}/{len(values)}] {axis} = {value:g}", file=sys.stderr, flush=True)
        exp = Experiment(robot=robot, duration=duration, initial_error=0.0,
                         controllers=LAWS, **{axis: float(value)})
        for law, ro in run_experiment(exp).items():
            m = compute_metrics(ro)
            out[law].append(float("nan") if m["diverged"]
                            else m["max_error_after_transient_rad"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur5")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--scales", default="0.6,0.8,0.9,1.0,1.1,1.2,1.4")
    ap.add_argument("--payloads", default="0,0.5,1,2")
    ap.add_argument("--out", type=Path, default=Path("results/robustness"))
    args = ap.parse_args()
    scales = [float(x) for x in args.scales.split(",")]
    payloads = [float(x) for x in args.payloads.split(",")]
    print(f"{args.robot}: inertia-scale sweep", file=sys.stderr)
    by_scale = sweep(args.robot, "inertia_scale", scales, args.duration)
    print(f"{args.robot}: payload sweep", file=sys.stderr)
    by_payload = sweep(args.robot, "payload", payloads, args.duration)

    for title, xs, table in (("controller inertia scale", scales, by_scale),
                             ("unknown payload [kg]", payloads, by_payload)):
        print(f"\nmax |e| after the transient [rad] vs {title} ({args.robot}, MuJoCo plant)")
        print(f"{'':>16s} " + " ".join(f"{x:>9g}" for x in xs))
        for law in LAWS:
            print(f"{law:>16s} " + " ".join(f"{v:9.2e}" for v in table[law]))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (title, xs, table) in zip(axes, (("controller inertia scale", scales, by_scale),
                                             ("unknown payload [kg]", payloads, by_payload)),
                                      strict=True):
        for law in LAWS:
            ax.semilogy(xs, np.maximum(table[law], 1e-12), "o-", label=law)
        ax.set(xlabel=title, ylabel="max |e| after transient [rad]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"{args.robot}: robustness to model error")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    write_bytes_atomic(args.out / "robustness.png", buf.getvalue())
    write_json_atomic(args.out / "robustness.json", {
        "robot": args.robot, "duration_s": args.duration,
        "inertia_scale": {"values": scales, **by_scale},
        "payload_kg": {"values": payloads, **by_payload},
    })
    print(f"\nwrote {args.out}/robustness.png and robustness.json")


if __name__ == "__main__":
    main()
