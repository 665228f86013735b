"""The cases, one per configuration space: each module gives an ``Experiment`` (a frozen
dataclass whose fields carry their metadata, :mod:`manitrack.experiment`) and
``run_experiment(exp, *, progress=False) -> {label: Rollout}``; the curved cases also give
``labels(exp)``, ``plan(exp, say)`` (the runs, checked, before any simulation) and
``extra(rollout)`` (their summary fields); every case gives ``LAW_KEYS``, the keys a run's
label names (its law in a sweep's table, not an axis). The registry is this one table."""

from manitrack.cases import arm, attitude, pointing, pose

CASES = {"arm": arm, "attitude": attitude, "pointing": pointing, "pose": pose}

__all__ = ["CASES"]
