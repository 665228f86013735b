r"""URDF -> MJCF: an inertial-only MuJoCo model of the robot's own URDF, cached on disk.

Only the links' ``<inertial>`` and the joints' ``origin``, ``parent``, ``child``, ``axis``,
``limit`` and ``dynamics`` are kept; each locked joint is welded at its lock value into its
origin, as ``pinocchio.buildReducedModel`` does::

    revolute / continuous:  R <- R_origin Rot(axis, value),  p <- p_origin
    prismatic:              R <- R_origin,  p <- p_origin + R_origin axis value

Fixed joints merge (``fusestatic``); ``balanceinertia`` only when MuJoCo demands it (said in the
notes). Files: :func:`cache_dir`; joints keep their URDF names. See docs/plants.md.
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
    """The result of a conversion: where the MJCF is, the URDF MuJoCo compiles, what was assumed."""

    path: Path  # the cached MJCF file (for reading; numbers rounded by MuJoCo's writer)
    source: str  # the cleaned URDF text (full precision)
    notes: tuple[str, ...] = ()

    def spec(self) -> mujoco.MjSpec:
        """A fresh MjSpec of the model, parsed from the full-precision cleaned URDF (with
        balanceinertia if MuJoCo needed it: said in the notes)."""
        spec = mujoco.MjSpec.from_string(self.source)
        spec.compiler.balanceinertia = any("balanceinertia" in n for n in self.notes)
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


def _weld(joint: ET.Element, value: float) -> None:
    """Turn ``joint`` into a fixed joint with ``value`` folded into its origin (see module doc)."""
    jtype = joint.get("type")
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz = _floats(origin.get("xyz"), (0.0, 0.0, 0.0))
    rpy = _floats(origin.get("rpy"), (0.0, 0.0, 0.0))
    axis_el = joint.find("axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0))
    axis = axis / np.linalg.norm(axis)  # (a zero axis: refused by load_robot)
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
    root = read_urdf(Path(robot.urdf_path))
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
        _weld(joints[name], value)
    mj = ET.SubElement(out, "mujoco")
    ET.SubElement(
        mj, "compiler", {"angle": "radian", "discardvisual": "true", "fusestatic": "true"}
    )
    return ET.tostring(out, encoding="unicode")


def build_mjcf(robot: RobotModel) -> MjcfBuild:
    """Convert ``robot``'s URDF to MJCF (see the module docstring), reusing the cached files."""
    text = clean_urdf(robot)
    key = hashlib.sha256("\n".join((CONVERTER_VERSION, mujoco.__version__, text)).encode())
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", robot.name) or "robot"
    path = cache_dir() / f"{stem}-{key.hexdigest()[:16]}.xml"
    source_path, notes_path = path.with_suffix(".urdf"), path.with_suffix(".notes")
    if path.is_file() and source_path.is_file():
        notes = tuple(notes_path.read_text().splitlines()) if notes_path.is_file() else ()
        return MjcfBuild(path, text, notes)
    urdf = Path(robot.urdf_path)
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
    notes = ("MuJoCo rejected a link inertia (triangle inequality A + B >= C violated); compiled "
             "with balanceinertia=true, so MuJoCo's inertias differ from the URDF's (see the "
             "consistency figures)",) if balanced else ()
    header = (
        f"<!-- generated by manitrack from {urdf.name} (inertial-only, locked joints welded: "
        f"{dict(robot.locked_joints)}). MuJoCo's XML writer prints numbers to about 6 "
        f"significant digits; the plant compiles the full-precision {source_path.name} -->\n"
    )
    write_bytes_atomic(source_path, text.encode())
    if notes:
        write_bytes_atomic(notes_path, ("\n".join(notes) + "\n").encode())
    write_bytes_atomic(path, (header + spec.to_xml()).encode())
    return MjcfBuild(path, text, notes)
