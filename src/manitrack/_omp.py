"""OpenMP's wait policy, set before Pinocchio loads its OpenMP runtime.

``manitrack sweep`` runs ``pinocchio.rneaInParallel`` (OpenMP threads) next to
``mujoco.batch.Batch`` (MuJoCo's own thread pool). With OpenMP's default wait policy, Pinocchio's
threads spin after each parallel call and starve MuJoCo's: measured on a 2-core machine, a
2-thread lockstep step of 256 runs went from about 2 us to 37 us per run (see
``scripts/bench_sweep.py``). The OpenMP runtime reads ``OMP_WAIT_POLICY`` once, when it loads, so
this module runs first in ``manitrack/__init__.py``: it sets the policy to ``passive`` unless the
user chose one, and records whether the policy in force is passive (it is not if Pinocchio was
imported before manitrack without the variable set): the sweep engine then gives Pinocchio one
thread and says so.
"""

from __future__ import annotations

import os
import sys

if "pinocchio" not in sys.modules:  # else too late to choose: the environment's policy holds
    os.environ.setdefault("OMP_WAIT_POLICY", "passive")
PASSIVE = os.environ.get("OMP_WAIT_POLICY", "").strip().lower() == "passive"
