r"""RobotModel: an immutable description of a fixed-base, fully actuated arm, with its dynamics.

The dynamics follow Pinocchio's conventions:

    M(q) qddot + C(q, qdot) qdot + g(q) = f        (friction and damping are the plant's business)

* ``M(q)`` is the joint-space inertia (CRBA), the mechanical metric of the paper (Section 2.2).
* ``C(q, v)`` is the Christoffel-consistent Coriolis matrix, C_ij = Gamma_ijk v^k with
  Gamma the Christoffel symbols of the first kind of M; it satisfies Mdot = C + C^T and
  C(q, v) w = C(q, w) v (the symmetry that lets the feedforward of eq. 5.1 be computed from
  inverse-dynamics calls).
* ``g(q)`` is the generalised gravity, ``h(q, v) = C(q, v) v + g(q)`` the bias.

Configurations have ``nq`` coordinates and velocities ``nv``; they differ for continuous joints
(cos/sin pairs), so configuration errors go through :meth:`RobotModel.difference`, never ``q - r``.
"""

from __future__ import annotations

import functools
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.arrays import readonly
from manitrack.errors import ConfigurationError, ManitrackError, positive


def joint_ranges(model: pin.Model) -> list[tuple[int, int, float, float]]:
    """(idx_v, idx_q, mid, half) of every 1-coordinate joint (revolute, prismatic) whose lower
    and upper position limits are both finite: its range is [mid - half, mid + half]."""
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    plain = [(jm.idx_v, jm.idx_q) for jm in list(model.joints)[1:] if jm.nq == jm.nv == 1]
    return [(iv, k, 0.5 * (lo[k] + hi[k]), 0.5 * (hi[k] - lo[k])) for iv, k in plain
            if np.isfinite(lo[k]) and np.isfinite(hi[k])]


def urdf_text(urdf: Path) -> str:
    """The URDF's XML, a link that has a joint's name renamed ``<name>_link`` (docs/robots.md)."""
    text = Path(urdf).read_text()
    joints = set(re.findall(r'<joint\s+name="([^"]+)"', text))
    for link in set(re.findall(r'<link\s+name="([^"]+)"', text)) & joints:
        text = re.sub(rf'(<(?:link\s+name|parent\s+link|child\s+link)=)"{re.escape(link)}"',
                      rf'\1"{link}_link"', text)
    return text


def resolve_meshes(urdf: Path, package_dirs, kind: str) -> tuple[str, list[str]]:
    """The URDF text (:func:`urdf_text`) with the ``package://`` or relative path of every
    ``<kind>`` mesh found replaced by its absolute path, and the paths not found. Searched: the
    package folders given, the URDF's folder and its ancestors, then the installed
    example-robot-data (its share/ and robots/ folders); in each, the whole path, then the path
    without its leading folders, down to its last two parts (docs/robots.md)."""
    from example_robot_data.utils import getModelPath

    roots = [Path(d) for d in package_dirs] + list(Path(urdf).resolve().parents)
    try:
        robots = Path(getModelPath("ur_description"))
        roots += [robots.parents[1], robots]
    except OSError:  # pragma: no cover - a broken install
        pass
    root_el, missing = ET.fromstring(urdf_text(urdf)), []
    for mesh in (m for el in root_el.iter(kind) for m in el.iter("mesh")):
        uri = mesh.get("filename", "")
        parts = Path(uri.removeprefix("package://")).parts
        if uri.startswith("file://") or Path(uri).is_absolute():
            continue
        found = (c for r in roots for k in range(max(len(parts) - 1, 1))
                 if (c := r.joinpath(*parts[k:])).is_file())
        if (path := next(found, None)) is None:
            missing.append(uri)
        else:
            mesh.set("filename", str(path))
    return ET.tostring(root_el, encoding="unicode"), missing


def locked_configuration(model: pin.Model, locked: Mapping[str, float]
                         ) -> tuple[list[int], np.ndarray]:
    """The ids of the ``locked`` joints and the configuration neutral (+) their values (so a
    continuous joint gets (cos, sin) of its angle), for ``pin.buildReducedModel``."""
    ids = [model.getJointId(name) for name in locked]
    v = np.zeros(model.nv)
    for jid, value in zip(ids, locked.values(), strict=True):
        v[model.joints[jid].idx_v] = value
    return ids, pin.integrate(model, pin.neutral(model), v)


#: [N m] the Panda's Coulomb friction, phi_1 of Gaz et al. 2019, by joint name
GAZ_2019_PANDA_FRICTION = {"panda_joint1": 0.54615, "panda_joint2": 0.87224,
                           "panda_joint3": 0.64068, "panda_joint4": 1.2794,
                           "panda_joint5": 0.83904, "panda_joint6": 0.30301,
                           "panda_joint7": 0.56489}
TYPICAL_FRACTION = 0.01  # of the effort limit: F [N m], and D [N m s/rad] per rad/s


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An arm: its Pinocchio model (locked joints already removed), limits, frames and sources.

    Build one with :func:`manitrack.load_robot`. Instances are immutable;
    :meth:`with_scaled_inertia` and :meth:`with_payload` return modified copies (used to give a
    controller a wrong model).
    """

    name: str
    pin_model: pin.Model = field(repr=False)
    urdf_path: Path
    package_dirs: tuple[str, ...]
    locked_joints: Mapping[str, float]
    q_home: np.ndarray
    ee_frame: str
    velocity_limit: np.ndarray  # [rad/s] or [m/s], per velocity coordinate
    effort_limit: np.ndarray  # [N m] or [N], per velocity coordinate
    source: str  # how it was found: "registry:ur5", "example-robot-data:ur5", "urdf:/path"
    notes: tuple[str, ...] = ()  # defaults that were assumed, said in the model report
    inertia_note: str = "as in the URDF"
    _data: pin.Data = field(default=None, repr=False, compare=False)  # scratch, not state

    def __post_init__(self) -> None:
        for k in ("q_home", "velocity_limit", "effort_limit"):
            object.__setattr__(self, k, readonly(getattr(self, k)))
        object.__setattr__(self, "locked_joints", dict(self.locked_joints))
        object.__setattr__(self, "_data", self.pin_model.createData())

    # ------------------------------------------------------------------ description
    nq = property(lambda self: self.pin_model.nq)
    nv = property(lambda self: self.pin_model.nv)
    joint_names = property(lambda self: tuple(self.pin_model.names[1:]),
                           doc="Actuated joint names, in the order of the velocity vector.")
    frames = property(lambda self: tuple(f.name for f in self.pin_model.frames))
    lower_limit = property(lambda self: self._limits[0], doc="Lower position limits per "
                           "configuration coordinate (nq); -inf where unlimited.")
    upper_limit = property(lambda self: self._limits[1])
    damping = property(lambda self: readonly(self.pin_model.damping),
                       doc="Viscous damping D, the URDF's <dynamics damping> [N m s/rad] per dof.")
    friction = property(lambda self: readonly(self.pin_model.friction),
                        doc="Coulomb friction, the URDF's <dynamics friction> [N m] per dof.")
    armature = property(lambda self: readonly(self.pin_model.armature), doc="[kg m^2] per dof")

    @functools.cached_property
    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        m, lo, hi = self.pin_model, np.full(self.nq, -np.inf), np.full(self.nq, np.inf)
        for _, k, _, _ in joint_ranges(m):  # continuous joints (cos, sin) stay unlimited
            lo[k], hi[k] = m.lowerPositionLimit[k], m.upperPositionLimit[k]
        return readonly(lo), readonly(hi)

    @property
    def continuous(self) -> tuple[bool, ...]:
        """Per joint: True where the configuration has more coordinates than velocity."""
        return tuple(jm.nq != jm.nv for jm in list(self.pin_model.joints)[1:])

    def link_masses(self) -> dict[str, float]:
        """Mass carried by each joint's body (with fixed children merged) [kg]."""
        m = self.pin_model
        return {m.names[j]: float(m.inertias[j].mass) for j in range(1, m.njoints)}

    # ------------------------------------------------------------------ configuration space
    def neutral(self) -> np.ndarray:
        return pin.neutral(self.pin_model)

    def difference(self, r: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The tangent vector e (nv) with q = integrate(r, e): the configuration error q (-) r."""
        return pin.difference(self.pin_model, r, q)

    def integrate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """q (+) v: move from q along the tangent vector v (nv) for unit time."""
        return pin.integrate(self.pin_model, q, v)

    def from_angles(self, angles: np.ndarray) -> np.ndarray:
        """Configuration (nq) from one coordinate per dof (joint angle / displacement, nv)."""
        return self.integrate(self.neutral(), np.asarray(angles, float))

    def to_angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles / displacements (nv) of a configuration (continuous joints in (-pi, pi])."""
        return self.difference(self.neutral(), q)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
        """A configuration drawn uniformly inside the limits shrunk by ``margin`` [rad] each side.

        Unlimited joints are drawn in [-pi, pi]. Uses only the generator passed in.
        """
        a, b = np.full(self.nv, -np.pi), np.full(self.nv, np.pi)
        for iv, _, mid, half in joint_ranges(self.pin_model):
            a[iv], b[iv] = mid - max(half - margin, 0.0), mid + max(half - margin, 0.0)
        return self.from_angles(rng.uniform(a, b))

    def check_configuration(
        self, q: np.ndarray, *, name: str = "q", limits: bool = True, tol: float = 1e-9
    ) -> np.ndarray:
        """Validate a configuration: nq finite entries, unit cos/sin pairs, inside the limits."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            extra = (f" (this robot has continuous joints: pass {self.nq} configuration "
                     "coordinates, or use from_angles() on nv joint angles)" if self.nq != self.nv
                     else "")
            raise ConfigurationError(
                f"{name} has shape {q.shape}, expected ({self.nq},) for {self.name} with joints "
                f"{list(self.joint_names)}{extra}"
            )
        if not np.all(np.isfinite(q)):
            raise ConfigurationError(f"{name} is not finite: {q}")
        m = self.pin_model
        for jm in (jm for jm in list(m.joints)[1:] if jm.nq == 2 and jm.nv == 1):
            c, s = q[jm.idx_q], q[jm.idx_q + 1]
            if abs(c * c + s * s - 1.0) > 1e-6:
                raise ConfigurationError(
                    f"{name}: continuous joint {m.names[jm.id]!r} has (cos, sin) = ({c}, {s}), "
                    "not of unit norm; build configurations with from_angles()"
                )
        lo, hi = self.lower_limit, self.upper_limit
        bad = np.flatnonzero((q < lo - tol) | (q > hi + tol)) if limits else []
        if len(bad):
            names = [m.names[jm.id] + ("" if jm.nq == 1 else f"[{k}]")
                     for jm in list(m.joints)[1:] for k in range(jm.nq)]  # in idx_q order
            details = ", ".join(
                f"{names[i]} = {q[i]:.4f} not in [{lo[i]:.4f}, {hi[i]:.4f}]" for i in bad
            )
            raise ConfigurationError(f"{name} is outside the joint limits: {details}")
        return q

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg m^2], symmetric (CRBA fills the upper triangle; we mirror it)."""
        M, i = pin.crba(self.pin_model, self._data, q), np.arange(self.nv)
        return np.where(i[:, None] <= i, M, M.T)  # (np.triu's mask costs 4x CRBA)

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v), Christoffel-consistent: Mdot = C + C^T (Pinocchio computeCoriolisMatrix)."""
        return pin.computeCoriolisMatrix(self.pin_model, self._data, q, v).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) [N m]."""
        return pin.computeGeneralizedGravity(self.pin_model, self._data, q).copy()

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """h(q, v) = C(q, v) v + g(q) [N m]."""
        return pin.nonLinearEffects(self.pin_model, self._data, q, v).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """RNEA: M(q) a + C(q, v) v + g(q) [N m]."""
        return pin.rnea(self.pin_model, self._data, q, v, a).copy()

    def frame_poses(self, qs: np.ndarray, frame: str | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) [m] and rotations (N, 3, 3) in the world of a frame (default: the
        end effector) at configurations qs (N, nq)."""
        fid, m, d = self._frame_id(frame or self.ee_frame), self.pin_model, self._data
        pos, rot = np.empty((len(qs), 3)), np.empty((len(qs), 3, 3))
        for i, q in enumerate(qs):  # the joints' placements, then this frame's only
            pin.forwardKinematics(m, d, q)
            pos[i], rot[i] = (oMf := pin.updateFramePlacement(m, d, fid)).translation, oMf.rotation
        return pos, rot

    def ee_positions(self, qs: np.ndarray) -> np.ndarray:
        """End-effector positions for a batch of configurations, shape (N, 3) [m]."""
        return self.frame_poses(qs)[0]

    def _frame_id(self, frame: str, error: type[ManitrackError] = ManitrackError,
                  fix: str = "") -> int:
        """The frame's id; else ``error`` listing the body frames, all frames and ``fix``."""
        m = self.pin_model
        if not isinstance(frame, str) or not m.existFrame(frame):
            bodies = [f.name for f in m.frames if f.type == pin.FrameType.BODY]
            raise error(f"{self.name} has no frame {frame!r}; body frames: {', '.join(bodies)} "
                        f"(all frames: {', '.join(self.frames)}){fix}")
        return m.getFrameId(frame)

    # ------------------------------------------------------------------ modified copies
    def with_scaled_inertia(self, scale: float | Mapping[str, float], note: str | None = None):
        """A copy whose link masses and inertias are multiplied by ``scale``.

        ``scale`` is one factor for every link, or a mapping joint name -> factor. The centre of
        mass of each link stays where it is (the rotational inertia scales with the mass).
        """
        m = self.pin_model.copy()
        scales = scale if isinstance(scale, Mapping) else dict.fromkeys(self.joint_names, scale)
        unknown = set(scales) - set(self.joint_names)
        if unknown:
            raise ManitrackError(
                f"unknown joints {sorted(unknown)} in inertia scaling; joints are "
                f"{list(self.joint_names)}"
            )
        for j in range(1, m.njoints):
            s = positive(scales.get(m.names[j], 1.0), f"inertia scale for {m.names[j]!r}")
            inertia = m.inertias[j]
            m.inertias[j] = pin.Inertia(inertia.mass * s, inertia.lever, inertia.inertia * s)
        return replace(self, pin_model=m, inertia_note=note or f"link inertias scaled by {scale}")

    def with_payload(
        self,
        mass: float,  # [kg]
        offset: np.ndarray | None = None,  # [m], in the end-effector frame
        frame: str | None = None,
    ):
        """A copy carrying a point mass ``mass`` rigidly attached at ``offset`` in ``frame``."""
        positive(mass, "payload mass", "[kg]", zero=True)
        m = self.pin_model.copy()
        fr = m.frames[self._frame_id(frame or self.ee_frame)]
        lever = np.zeros(3) if offset is None else np.asarray(offset, float)
        payload = pin.Inertia(float(mass), lever, np.zeros((3, 3)))
        m.inertias[fr.parentJoint] = m.inertias[fr.parentJoint] + fr.placement.act(payload)
        note = f"{self.inertia_note}; payload {mass} kg at {frame or self.ee_frame}"
        return replace(self, pin_model=m, inertia_note=note)

    def with_typical_losses(self) -> RobotModel:
        """A copy whose joints without URDF damping D_i [N m s/rad] or Coulomb friction F_i
        [N m] get typical ones (a URDF value is kept), said in its notes: the Panda's F = phi_1
        identified by Gaz et al. 2019 (IEEE RA-L 4(4)); elsewhere F_i = D_i [per rad/s] =
        :data:`TYPICAL_FRACTION` of the effort limit (none where it is unlimited), an
        order-of-magnitude choice of ours. Sources: docs/damping-friction.md."""
        names, effort, damping, friction = (self.joint_names, self.effort_limit, self.damping,
                                            self.friction)
        typical = np.where(np.isfinite(effort), TYPICAL_FRACTION * effort, 0.0)
        gaz = np.array([GAZ_2019_PANDA_FRICTION.get(j, np.nan) for j in names])
        m = self.pin_model.copy()
        m.damping = np.where(damping > 0, damping, typical)
        m.friction = np.where(friction > 0, friction, np.where(np.isnan(gaz), typical, gaz))
        added = [j for j, d0, f0 in zip(names, damping, friction, strict=True)
                 if d0 <= 0 or f0 <= 0]
        source = ("Gaz et al. 2019 (Panda)" if np.any(np.isfinite(gaz))
                  else "1 % of the effort limit")
        note = (f"typical joint friction / damping added where the URDF gives none ({source}; "
                f"docs/robots.md) on {added}",) if added else ()
        return replace(self, pin_model=m, notes=self.notes + note)

    # ------------------------------------------------------------------ visuals
    def load_geometry(self, kind: str = "visual") -> pin.GeometryModel:
        """The URDF's visual (or collision) geometry, reduced like the model (locked joints),
        its meshes found by :func:`resolve_meshes`. Raises ManitrackError
        naming the first mesh not found, or if Pinocchio cannot load them."""
        gtype = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}[kind]
        urdf = Path(self.urdf_path)
        text, missing = resolve_meshes(urdf, self.package_dirs, kind)
        if missing:
            raise ManitrackError(
                f"{len(missing)} {kind} meshes of {urdf.name} not found, the first "
                f"{missing[0]!r} (searched the {len(self.package_dirs)} package folders given, "
                f"the folder of {urdf.name} and its ancestors, and the installed "
                "example-robot-data). Pass the folder that holds its package with "
                "--package-dir (package_dirs)."
            )
        full = pin.buildModelFromXML(text)
        mesh = pin.coal.MeshLoader(pin.coal.BV_OBB)  # 1.6x faster to build than BV_OBBRSS
        try:
            geom = pin.buildGeomFromUrdfString(full, text, gtype, package_dirs=[], mesh_loader=mesh)
        except (RuntimeError, ValueError, OSError) as exc:
            raise ManitrackError(f"cannot load the {kind} meshes of {urdf.name}: {exc}") from exc
        if not self.locked_joints:
            return geom
        return pin.buildReducedModel(full, geom,
                                     *locked_configuration(full, self.locked_joints))[1]

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly summary (used by the model report)."""
        masses, typical = self.link_masses(), self.with_typical_losses()
        return {
            "name": self.name, "source": self.source, "urdf": str(self.urdf_path),
            "nq": self.nq, "nv": self.nv, "joints": list(self.joint_names),
            "continuous": list(self.continuous), "locked_joints": dict(self.locked_joints),
            "ee_frame": self.ee_frame, "q_home": self.q_home.tolist(),
            **{f"{side}_limit": [float(x) if np.isfinite(x) else None for x in lim]
               for side, lim in (("lower", self.lower_limit), ("upper", self.upper_limit))},
            "velocity_limit": self.velocity_limit.tolist(),
            "effort_limit": self.effort_limit.tolist(),
            "link_masses_kg": masses, "total_mass_kg": float(sum(masses.values())),
            "damping": self.damping.tolist(), "friction": self.friction.tolist(),
            "armature": self.armature.tolist(),
            # what the realistic plant (--realistic) applies: these where the URDF gives none
            "realistic_damping": typical.damping.tolist(),
            "realistic_friction": typical.friction.tolist(),
            "inertia": self.inertia_note, "notes": list(self.notes),
        }
