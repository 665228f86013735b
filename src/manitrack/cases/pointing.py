"""The pointing case: tracking on the sphere S^2 with Lemma 2's law (Section 7).

Examples::

    manitrack pointing --kp 4 --kd 3 --initial-error-deg 150 --reference tumble
    manitrack pointing --plant mujoco --out results/pointing --json
    manitrack pointing --compare --kp 1,4,16 --initial-error-deg 120

With --compare, every cross term (paper, covariant) runs with every --kp of a comma list, on one
manoeuvre, into one results folder.

Before running, the command reports whether the initial condition satisfies Lemma 2's gain
condition kp > |edot(0)|^2 / (pi^2 - dist(q(0), r(0))^2); q(0) = -r(0) is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manitrack.cases import _common as common
from manitrack.errors import ConfigurationError
from manitrack.experiment import param

CROSS_TERMS = ("paper", "covariant")
REFERENCES = {"rest": "a fixed direction", "circle": "a small circle at constant speed",
              "tumble": "the attitude tumble applied to a tilted vector"}

LAW_KEYS = ("kp", "cross_term")

@dataclass(frozen=True)
class Experiment(common.CurvedExperiment):
    """A pointing run (or, with ``compare``, both cross terms with every kp of a list)."""

    kp: tuple[float, ...] = param((4.0,), "kp [1/s^2] (unit point mass); with --compare a "
                                  "comma list", unit="1/s^2", sizes=range(1, 9),
                                  range=(0.0, 1e9, "open"))
    kd: float = param(3.0, "Kd [1/s]", unit="1/s", range=(0.0, 1e9, "open"))
    cross_term: str = param("paper", "Lemma 2's <<omega,q>>[q,qdot] or the exact covariant "
                            "[q, tau r_dot]", choices=CROSS_TERMS, what="cross term")
    reference: str = common.reference_field(REFERENCES)
    initial_error_deg: float = param(90.0, "dist(q(0), r(0)) [deg], in [0, 180)", unit="deg",
                                     range=(0.0, 180.0))
    direction: tuple[float, ...] | None = param(
        None, "tangent direction at r(0) 'x,y,z' along which q(0) is placed (random if "
        "omitted)", sizes=(3,))
    initial_rate_error: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), "edot(0) [1/s]; its normal part at q(0) is removed", sizes=(3,),
        unit="1/s", range=(-1e3, 1e3))
    compare: bool = param(False, "run both cross terms with every --kp on one manoeuvre")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.initial_error_deg >= 180 - 1e-9:
            raise ConfigurationError("q(0) = -r(0) (initial error 180 deg): Lemma 2 excludes "
                                     "antipodal initial conditions; use an error below 180 deg")
        if len(self.kp) > 1 and not self.compare:
            raise ConfigurationError(f"--kp {','.join(f'{k:g}' for k in self.kp)}: one gain per "
                                     "run; add --compare to run each gain of a comma list")

    def laws(self) -> list[tuple[float, str]]:
        """(kp, cross term) of each run."""
        return [(kp, ct) for kp in self.kp
                for ct in (CROSS_TERMS if self.compare else (self.cross_term,))]

    def label(self, law: tuple[float, str]) -> str:
        return f"kp={law[0]:g}+{law[1]}"


def plan(exp: Experiment, say=None) -> common.Plan:
    """Each run of ``exp`` as (label, run(progress) -> Rollout); ``say(text)`` is told whether
    Lemma 2's gain condition holds at the start of each run."""
    from manitrack.controllers.pointing import PointingController
    from manitrack.plants.sphere import MujocoSphere, NumpySphere
    from manitrack.trajectories.sphere import sphere_reference

    ref = sphere_reference(exp.reference, exp.speed)
    s0 = ref.sample(0.0)
    d = common.unit_vector(exp.direction, "--direction", np.random.default_rng(exp.seed))
    u = d - float(d @ s0.r) * s0.r  # q(0): at the initial error from r(0) along the tangent u
    if np.linalg.norm(u) < 1e-9:
        raise ConfigurationError("--direction is parallel to r(0); pick a direction tangent "
                                 "to the sphere at r(0)")
    u /= np.linalg.norm(u)
    angle = np.radians(exp.initial_error_deg)
    q0 = np.cos(angle) * s0.r + np.sin(angle) * u
    de = np.asarray(exp.initial_rate_error)
    de = de - float(de @ q0) * q0
    plant_cls = MujocoSphere if exp.plant == "mujoco" else NumpySphere
    ctrls = {law: PointingController(law[0], exp.kd, law[1]) for law in exp.laws()}

    def run_one(law, label, progress):
        ctrl = ctrls[law]
        v0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + de
        cond = ctrl.check_initial(q0, v0, s0.r, s0.r_dot)
        if say is not None:
            say(f"{label}: Lemma 2 gain condition kp = {cond.kp:g} "
                f"{'>' if cond.satisfied else '<='} |edot(0)|^2/(pi^2 - dist^2) = "
                f"{cond.kp_min:.4g}: "
                f"{'satisfied' if cond.satisfied else 'NOT satisfied (no guarantee)'}")
        return common.simulate_run(exp, plant_cls(exp.dt_control), ctrl, ref, q0, v0, progress,
                                   cross_term=law[1], label=label)

    return common.plan_of(exp, run_one)


labels = common.labels
run_experiment = common.runner(plan)
extra = common.meta_fields("initial_error_deg", "lemma2_satisfied", "lemma2_kp_min", "cross_term")
__all__ = ["Experiment", "LAW_KEYS", "extra", "labels", "plan", "run_experiment"]
