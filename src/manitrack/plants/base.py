"""The plant interface shared by every simulator in manitrack.

A plant integrates the equations of motion M(q) qddot + C(q, qdot) qdot + g(q) + D qdot = f
(or their rigid-body / sphere analogues) one step at a time::

    plant.reset(q, v)            # -> PlantState
    plant.step(torque)           # -> PlantState after one step of length plant.dt
    plant.step_inplace(torque)   # the same without building a state: read q_view, v_view

and a closed-loop runner through :meth:`Plant.hot_loop_io` (live arrays, no per-step check).
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from typing import NamedTuple

import mujoco
import numpy as np

from manitrack.errors import ConfigurationError, positive

_F64 = np.dtype(np.float64)


#: a plant step [s]: finite and > 0, else a ConfigurationError
check_dt = functools.partial(positive, name="dt", error=ConfigurationError,
                             must="a positive number of seconds")


def finite_vector(x, n: int, name: str, unit: str, hint: str = "") -> np.ndarray:
    """``x`` (``None``: zeros) as a float n-vector copy with finite entries; else a
    ConfigurationError naming ``name``, its ``unit`` (or layout), the bad entries and ``hint``."""
    x = np.zeros(n) if x is None else np.array(x, dtype=float)
    if x.shape != (n,):
        raise ConfigurationError(f"{name} has shape {x.shape}, expected a {n}-vector {unit}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(x)).tolist()
        raise ConfigurationError(f"{name} is not finite at index {bad}: {x[bad]}{hint}")
    return x


class PlantState(NamedTuple):
    """State of a plant. ``q`` has nq entries (Pinocchio's configuration), ``v`` has nv."""

    t: float  # [s]
    q: np.ndarray
    v: np.ndarray


class Plant(ABC):
    """One small interface for every simulator: reset, step, state, time, dt.

    A plant keeps its state in two arrays that ``_step`` refreshes in place (:meth:`_hold`),
    checks a new state with ``_check_reset(q, v)`` and writes it with ``_load(q, v)``; it gets
    :attr:`state`, :attr:`q_view`, :attr:`v_view` and :meth:`hot_loop_io` from here.
    """

    #: integration step [s]
    dt: float
    nq: int
    nv: int
    _live: tuple[np.ndarray, np.ndarray]
    _t: float

    def reset(self, q: np.ndarray, v: np.ndarray | None = None, **checks) -> PlantState:
        """Set the state (``v`` default zero), time back to 0, and return it; ``q`` and ``v``
        are checked first (an arm plant takes ``check_limits=False``)."""
        self._load(*self._check_reset(q, v, **checks))
        self._t = 0.0
        return self.state

    def _load(self, q: np.ndarray, v: np.ndarray) -> None:
        """Write a checked state into the held arrays."""
        self._held[0][...], self._held[1][...] = q, v

    @abstractmethod
    def _step(self, torque: np.ndarray) -> None:
        """Advance one step with a validated torque."""

    def _hold(self, q: np.ndarray, v: np.ndarray) -> None:
        """Keep the state in the arrays q and v, which ``_step`` refreshes in place: ``_live``
        becomes read-only views of them; time 0."""
        self._held, self._live = (q, v), (q.view(), v.view())
        for a in self._live:
            a.setflags(write=False)
        self._t = 0.0

    @property
    def state(self) -> PlantState:
        """The current state (copies)."""
        q, v = self._live
        return PlantState(self.time, q.copy(), v.copy())

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._t

    @property
    def q_view(self) -> np.ndarray:
        """Read-only array holding the current q, refreshed in place by step / reset (copy it
        to keep it)."""
        return self._live[0]

    @property
    def v_view(self) -> np.ndarray:
        """Read-only array holding the current v, refreshed in place by step / reset."""
        return self._live[1]

    def step(self, torque: np.ndarray) -> PlantState:
        """Apply ``torque`` [N m] (length nv) for one step of ``dt`` and return the new state.

        A wrong-length or non-finite torque raises ConfigurationError and changes nothing.
        """
        self._step(self.check_torque(torque))
        return self.state

    def step_inplace(self, torque: np.ndarray) -> None:
        """Like :meth:`step` (same validation) but returns nothing; read q_view / v_view."""
        self._step(self.check_torque(torque))

    def hot_loop_io(self):
        """``(q_view, v_view, torque_in, advance)`` for a closed-loop runner's inner loop:
        ``advance()`` steps with whatever is in ``torque_in`` (nv), *without* the torque check
        (the caller checks; a plant keeps a non-finite state, so a bad torque shows)."""
        torque_in = np.zeros(self.nv)
        return (*self._live, torque_in, functools.partial(self._step, torque_in))

    def check_torque(self, torque: np.ndarray) -> np.ndarray:
        """Validate a torque vector: right length, finite; else ConfigurationError (its fast
        path: a float64 array nv long whose sum is finite has only finite entries)."""
        if type(torque) is np.ndarray and torque.dtype is _F64 and torque.shape == (self.nv,):
            s = sum(torque.tolist())
            if s - s == 0.0:
                return torque
        return finite_vector(torque, self.nv, "torque", "[N m], one entry per actuated joint, in "
                             "the model's joint order", "; the plant state is unchanged. Check "
                             "the controller for a division by zero or a diverging state.")


class MujocoEngine:
    """What every MuJoCo plant shares: ``model`` and ``data`` compiled from an ``MjSpec`` with the
    plant's step, integrator and gravity; a state written into a reset ``mjData`` as
    ``_mujoco_state(q, v)`` -> (qpos, qvel), then read back by ``_sync()``; MuJoCo's clock."""

    def _compile(self, spec: mujoco.MjSpec, integrator, gravity: bool) -> None:
        spec.option.timestep, spec.option.integrator = self.dt, integrator
        if not gravity:
            spec.option.gravity = (0.0, 0.0, 0.0)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)

    def _load(self, q: np.ndarray, v: np.ndarray) -> None:
        """The checked state into a reset ``mjData`` (applied forces 0)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:], self.data.qvel[:] = self._mujoco_state(q, v)
        self._sync()

    @property
    def time(self) -> float:
        return float(self.data.time)
