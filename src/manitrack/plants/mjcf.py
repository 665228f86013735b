r"""URDF -> MJCF: an inertial-only MuJoCo model built from the robot's own URDF, cached on disk.

MuJoCo cannot open the ``package://`` mesh URIs of most URDFs (nor DAE meshes), and dynamics needs
only the kinematic tree and the link inertias, so the conversion

1. parses the URDF XML and keeps only ``<link>`` (name and ``<inertial>``) and ``<joint>``
   (``origin``, ``parent``, ``child``, ``axis``, ``limit``, ``dynamics``): every ``<visual>``,
   ``<collision>``, ``<transmission>``, ``<gazebo>`` and ``<mimic>`` goes (Pinocchio's default URDF
   parser ignores ``<mimic>`` too);
2. welds each locked joint at its lock value: it becomes ``type="fixed"`` with the value folded
   into the joint origin, ``T_parent_child = T_origin * T_joint(value)``, i.e.

       revolute / continuous:  R <- R_origin Rot(axis, value),  p <- p_origin
       prismatic:              R <- R_origin,  p <- p_origin + R_origin axis value

   (exactly what ``pinocchio.buildReducedModel`` does with the same value);
3. adds ``<mujoco><compiler angle="radian" discardvisual="true" fusestatic="true"/></mujoco>``:
   fixed joints merge their child into the parent body (exact for the rigid-body dynamics: masses
   and inertias add, as Pinocchio merges them), which leaves one MuJoCo body per moving joint;
4. compiles it with MuJoCo (``MjSpec.from_string(...).compile()``); if MuJoCo rejects an inertia
   that violates the triangle inequality, it retries with ``balanceinertia="true"`` and says so in
   :attr:`MjcfBuild.notes` (MuJoCo's M(q) then differs from Pinocchio's, and the model report's
   consistency figures show by how much);
5. writes the resulting MJCF (``MjSpec.to_xml``) to ``$MANITRACK_CACHE/mjcf/<name>-<hash>.xml``
   (default ``~/.cache/manitrack/mjcf``), atomically (temporary file + ``os.replace``), so it can
   be read, diffed and loaded by hand (``python -m mujoco.viewer --mjcf <path>``), and the cleaned
   URDF beside it as ``<name>-<hash>.urdf``.

The plants compile the cleaned URDF, not the MJCF file: MuJoCo's XML writer prints numbers to about
6 significant digits, which moves M(q) by about 1e-6 (relative) against Pinocchio, while the cleaned
URDF keeps the original digits and agrees to about 1e-15 (measured on the Panda at its home pose).

The hash covers the cleaned URDF text, the MuJoCo version and :data:`CONVERTER_VERSION`, so a
changed URDF or lock value gives a new file. Joints keep their URDF names; the plants map them to
Pinocchio's order by name, never by index.
"""

from __future__ import annotations

import hashlib
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from manitrack.errors import URDFError
from manitrack.model.registry import read_urdf
from manitrack.model.robot import RobotModel
from manitrack.rollout import write_bytes_atomic

#: bump when the conversion changes, so stale cache files are not reused
CONVERTER_VERSION = "1"

_JOINT_CHILDREN_KEPT = ("origin", "parent", "child", "axis", "limit", "dynamics")


@dataclass(frozen=True)
class MjcfBuild:
    """The result of a conversion: where the MJCF is, its text, and what was assumed."""

    path: Path  # the cached MJCF file (for reading; numbers rounded by MuJoCo's writer)
    source_path: Path  # the cached cleaned URDF MuJoCo compiles (full precision)
    xml: str  # the MJCF text
    source: str  # the cleaned URDF text
    urdf_path: Path  # the original URDF
    balanced_inertia: bool  # True if MuJoCo's balanceinertia had to be switched on
    notes: tuple[str, ...] = ()

    def spec(self) -> mujoco.MjSpec:
        """A fresh MjSpec of the model, parsed from the full-precision cleaned URDF."""
        spec = mujoco.MjSpec.from_string(self.source)
        if self.balanced_inertia:
            spec.compiler.balanceinertia = True
        return spec


def cache_dir() -> Path:
    """``$MANITRACK_CACHE/mjcf`` if the variable is set, else ``~/.cache/manitrack/mjcf``."""
    base = os.environ.get("MANITRACK_CACHE")
    root = Path(base).expanduser() if base else Path.home() / ".cache" / "manitrack"
    return root / "mjcf"


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array(default if text is None else text.split(), dtype=float)


def _fmt(values) -> str:
    return " ".join(repr(float(x)) for x in values)


def _weld(joint: ET.Element, value: float, urdf: Path) -> None:
    """Turn ``joint`` into a fixed joint with ``value`` folded into its origin (see module doc)."""
    jtype = joint.get("type")
    name = joint.get("name")
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz = _floats(origin.get("xyz"), (0.0, 0.0, 0.0))
    rpy = _floats(origin.get("rpy"), (0.0, 0.0, 0.0))
    axis_el = joint.find("axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0))
    norm = float(np.linalg.norm(axis))
    if not norm > 0.0:
        raise URDFError(f"{urdf}: joint {name!r} has a zero axis; give <axis xyz=...> a direction")
    axis = axis / norm
    R = pin.rpy.rpyToMatrix(*rpy)
    if jtype in ("revolute", "continuous"):
        R = R @ pin.AngleAxis(float(value), axis).matrix()
    elif jtype == "prismatic":  # (the registry locks only 1-dof joints: these three kinds)
        xyz = xyz + R @ axis * float(value)
    origin.set("xyz", _fmt(xyz))
    origin.set("rpy", _fmt(pin.rpy.matrixToRpy(R)))
    joint.set("type", "fixed")
    for child in list(joint):
        if child.tag not in ("origin", "parent", "child"):
            joint.remove(child)


def clean_urdf(robot: RobotModel) -> str:
    """The URDF text MuJoCo compiles: inertial-only, locked joints welded, compiler block added."""
    urdf = Path(robot.urdf_path)
    root = read_urdf(urdf)
    out = ET.Element("robot", {"name": root.get("name", robot.name)})
    for el in root:
        if el.tag == "link":
            link = ET.SubElement(out, "link", {"name": el.get("name", "")})
            inertial = el.find("inertial")
            if inertial is not None:
                link.append(inertial)
        elif el.tag == "joint":
            joint = ET.SubElement(out, "joint", dict(el.attrib))
            for child in el:
                if child.tag in _JOINT_CHILDREN_KEPT:
                    joint.append(child)
    joints = {j.get("name"): j for j in out.findall("joint")}
    for name, value in robot.locked_joints.items():  # names the registry found in the URDF
        _weld(joints[name], value, urdf)
    mj = ET.SubElement(out, "mujoco")
    ET.SubElement(
        mj, "compiler", {"angle": "radian", "discardvisual": "true", "fusestatic": "true"}
    )
    return ET.tostring(out, encoding="unicode")


def _compile(text: str, urdf: Path) -> tuple[mujoco.MjSpec, bool, tuple[str, ...]]:
    """The compiled spec, whether balanceinertia was needed (step 4), and the note saying so."""
    for balanced in (False, True):
        spec = mujoco.MjSpec.from_string(text)
        spec.compiler.balanceinertia = balanced
        try:
            spec.compile()
            break
        except ValueError as exc:  # balanceinertia fixes the triangle inequality, not the rest
            if balanced or "balanceinertia" not in str(exc):
                raise URDFError(
                    f"MuJoCo cannot compile the inertial-only model of {urdf}: {exc}. Moving "
                    "links need a positive mass and inertia in their <inertial>."
                ) from exc
    note = ("MuJoCo rejected a link inertia (triangle inequality A + B >= C violated); compiled "
            "with balanceinertia=true, so MuJoCo's inertias differ from the URDF's (see the "
            "consistency figures)")
    return spec, balanced, (note,) if balanced else ()


def build_mjcf(robot: RobotModel) -> MjcfBuild:
    """Convert ``robot``'s URDF to MJCF (see the module docstring), reusing the cached files."""
    text = clean_urdf(robot)
    key = hashlib.sha256(
        "\n".join((CONVERTER_VERSION, mujoco.__version__, text)).encode()
    ).hexdigest()[:16]
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", robot.name) or "robot"
    path = cache_dir() / f"{stem}-{key}.xml"
    source_path = path.with_suffix(".urdf")
    notes_path = path.with_suffix(".notes")
    urdf = Path(robot.urdf_path)
    if path.is_file() and source_path.is_file():
        notes = tuple(notes_path.read_text().splitlines()) if notes_path.is_file() else ()
        balanced = any("balanceinertia" in n for n in notes)
        return MjcfBuild(path, source_path, path.read_text(), text, urdf, balanced, notes)
    spec, balanced, notes = _compile(text, urdf)
    header = (
        f"<!-- generated by manitrack from {urdf} (inertial-only, locked joints welded: "
        f"{dict(robot.locked_joints)}). MuJoCo's XML writer prints numbers to about 6 "
        f"significant digits; the plant compiles the full-precision {source_path.name} -->\n"
    )
    xml = header + spec.to_xml()
    write_bytes_atomic(source_path, text.encode())
    if notes:
        write_bytes_atomic(notes_path, ("\n".join(notes) + "\n").encode())
    write_bytes_atomic(path, xml.encode())
    return MjcfBuild(path, source_path, xml, text, urdf, balanced, notes)
