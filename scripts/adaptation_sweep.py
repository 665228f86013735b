"""adaptive-pd's adaptation rate against measurement noise: convergence speed vs sensitivity.

The UR5 (or --robot) carries an unknown payload (plant only); adaptive-pd adapts its 10
parameters (``--adapt payload``) along a reference. For each adaptation rate gamma [1/s] and
each measurement noise on q [rad] (qdot noise 10x that, in rad/s) it prints the time for the
mass estimate to enter and stay within 10% of the true mass, the final estimate, its standard
deviation over the last 5 s, and the RMS joint error over the last 5 s. Run:

    python scripts/adaptation_sweep.py [--rates 0.5,2,8,32] [--noise 0,1e-4,1e-3]
        [--trajectory fourier] [--duration 20] [--payload 1.0]
"""

from __future__ import annotations

import argparse

import numpy as np

from manitrack import Experiment, run_experiment


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def settle_time(t: np.ndarray, x: np.ndarray, target: float, tol: float) -> float | None:
    """First time after which |x - target| <= tol * target for good (None if never)."""
    outside = np.flatnonzero(np.abs(x - target) > tol * target)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur5")
    ap.add_argument("--rates", type=floats, default=[0.5, 2.0, 8.0, 32.0])
    ap.add_argument("--noise", type=floats, default=[0.0, 1e-4, 1e-3])
    ap.add_argument("--trajectory", default="fourier")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--payload", type=float, default=1.0)
    args = ap.parse_args()
    tail = 5.0 if args.duration > 10 else args.duration / 2
    print(f"{args.robot}, {args.trajectory} reference, {args.duration:g} s, unknown payload "
          f"{args.payload:g} kg, adaptive-pd --adapt payload")
    print("| gamma [1/s] | noise q [rad] | mass within 10% after [s] | final mass [kg] | "
          f"std last {tail:g} s [kg] | RMS error last {tail:g} s [rad] |")
    print("|---|---|---|---|---|---|")
    for noise in args.noise:
        for rate in args.rates:
            exp = Experiment(robot=args.robot, controllers=("adaptive-pd",),
                             trajectory=args.trajectory, duration=args.duration,
                             payload=args.payload, adapt="payload", adaptation_rate=rate,
                             noise_q=noise, noise_qdot=10 * noise)
            ro = run_experiment(exp)["adaptive-pd"]
            m = ro.theta_hat[:, 0]
            last = ro.t >= ro.t[-1] - tail
            ts = settle_time(ro.t, m, args.payload, 0.1)
            rms = float(np.sqrt(np.mean(np.sum(ro.e[last] ** 2, axis=1))))
            print(f"| {rate:g} | {noise:g} | {'never' if ts is None else f'{ts:.1f}'} | "
                  f"{m[-1]:.3f} | {np.std(m[last]):.3f} | {rms:.2e} |"
                  + (" (diverged)" if ro.diverged else ""), flush=True)


if __name__ == "__main__":
    main()
