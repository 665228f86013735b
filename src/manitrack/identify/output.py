"""The identification's results folder: summary.json, parameters.csv, identified.urdf,
torque_fit.png (and excitation.csv for a design).

``identified.urdf`` is the robot's URDF with, for every moving joint, its child link's
<inertial> replaced by the identified body (Pinocchio's joint body: the child link with every
link welded to it, or locked, merged in, so those links lose their own <inertial>), and its
<dynamics damping= friction= armature=> set to the identified viscous, Coulomb and armature
terms (``manitrack.load_robot`` reads the armature back; Pinocchio's parser reads damping and
friction). Offsets are the sensor's, not the arm's: they stay in parameters.csv.
"""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.identify.estimate import com_and_std
from manitrack.identify.pipeline import Identification
from manitrack.identify.regressor import INERTIAL, UNITS, Layout
from manitrack.model.catalog import moving_joints
from manitrack.model.registry import read_urdf


def summary(result: Identification) -> dict[str, Any]:
    robot, opts = result.robot, result.options
    out = {
        "command": "identify", "kind": "identify", "robot": robot.name,
        "params": opts.params, "cutoff_hz": opts.cutoff_hz, "heldout_fraction": opts.heldout,
        "regularisation": opts.regularisation, "friction_velocity": opts.friction_velocity,
        "condition_number": result.condition_number,
        "condition_number_note": "of the stacked base regressor, columns scaled to unit norm",
        "physically_consistent": result.physically_consistent,
        "heldout_torque_rmse_Nm": result.rmse(result.predicted),
        "nominal_heldout_torque_rmse_Nm": result.rmse(result.nominal),
        **result.info,
        "runs": [],
    }
    if result.layout.payload_frame:
        pi, std = result.theta[:10], result.std[:10]
        com, com_std = com_and_std(pi, std)
        out.update(payload_frame=result.layout.payload_frame, payload_mass_kg=float(pi[0]),
                   payload_mass_std_kg=float(std[0]), payload_com_m=com.tolist(),
                   payload_com_std_m=com_std.tolist())
    return out


def parameters_csv(result: Identification) -> bytes:
    """One row per parameter: body or joint, parameter, unit, identified, std, urdf."""
    layout, rows = result.layout, [("body", "parameter", "unit", "identified", "std", "urdf")]
    for b, name in enumerate(layout.body_names()):
        sl = slice(10 * b, 10 * b + 10)
        pi, std, ref = result.theta[sl], result.std[sl], result.theta_urdf[sl]
        for p, x, s, r in zip(INERTIAL, pi, std, ref, strict=True):
            rows.append((name, p, UNITS[p], x, s, r))
        com, com_std = com_and_std(pi, std)
        ref_com = ref[1:4] / ref[0] if ref[0] > 0 else np.full(3, np.nan)
        for axis, x, s, r in zip("xyz", com, com_std, ref_com, strict=True):
            rows.append((name, f"com_{axis}", "m", x, s, r))
    for term in layout.terms:
        sl = layout.term(term)
        for j, x, s, r in zip(result.robot.joint_names, result.theta[sl], result.std[sl],
                              result.theta_urdf[sl], strict=True):
            rows.append((j, term, UNITS[term], x, s, r))
    text = "\n".join(",".join(c if isinstance(c, str) else f"{c:.9g}" for c in row)
                     for row in rows)
    return (text + "\n").encode()


def identified_urdf(result: Identification) -> bytes:
    """The URDF with the identified bodies and <dynamics> (see the module docstring)."""
    robot = result.robot
    root = read_urdf(robot.urdf_path)
    theta = result.model_theta()
    full = Layout(robot, None, ("viscous", "coulomb", "armature"))
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}
    moving = {j.name for j in moving_joints(root)} - set(robot.locked_joints)
    children: dict[str, list[str]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j.get("name"))

    def merged(link: str) -> list[str]:  # links welded (or locked) below ``link``
        out = []
        for jname in children.get(link, []):
            if jname not in moving:
                child = joints[jname].find("child").get("link")
                out += [child, *merged(child)]
        return out

    for k, jname in enumerate(robot.joint_names):
        joint = joints[jname]
        child = joint.find("child").get("link")
        for other in (child, *merged(child)):
            for el in links[other].findall("inertial"):
                links[other].remove(el)
        body = pin.Inertia.FromDynamicParameters(theta[10 * k:10 * k + 10])
        inertial = ET.SubElement(links[child], "inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(f"{x:.9g}" for x in body.lever),
                      rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=f"{body.mass:.9g}")
        entries = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2),
                   "izz": (2, 2)}
        ET.SubElement(inertial, "inertia",
                      **{k: f"{body.inertia[ij]:.9g}" for k, ij in entries.items()})
        for el in joint.findall("dynamics"):
            joint.remove(el)
        ET.SubElement(joint, "dynamics", damping=f"{theta[full.term('viscous')][k]:.9g}",
                      friction=f"{theta[full.term('coulomb')][k]:.9g}",
                      armature=f"{theta[full.term('armature')][k]:.9g}")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode").encode() + b"\n"


def torque_fit_png(result: Identification) -> bytes:
    """Measured against predicted torque per joint on the held-out part."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot, held = result.robot, result.heldout
    n = robot.nv
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True, squeeze=False)
    rid, rnom = result.rmse(result.predicted), result.rmse(result.nominal)
    for i, (ax, name) in enumerate(zip(axes[:, 0], robot.joint_names, strict=True)):
        ax.plot(held.t, held.tau[:, i], color="black", lw=1.0, label="measured (filtered)")
        ax.plot(held.t, result.nominal[:, i], color="tab:orange", lw=0.8, ls="--",
                label=f"URDF model (RMSE {rnom[name]:.3g} N m)")
        ax.plot(held.t, result.predicted[:, i], color="tab:blue", lw=0.8,
                label=f"identified (RMSE {rid[name]:.3g} N m)")
        ax.set_ylabel(f"{name}\n[N m]", fontsize=7)
        ax.legend(fontsize=6, loc="upper right")
    axes[-1, 0].set_xlabel("t [s] (held-out part of the log)")
    fig.suptitle(f"{robot.name}: held-out torque, cut-off {result.options.cutoff_hz:g} Hz, "
                 f"condition number {result.condition_number:.3g}", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def excitation_csv(header: list[str], rows: np.ndarray) -> bytes:
    lines = [",".join(header)] + [",".join(f"{x:.9g}" for x in row) for row in rows]
    return ("\n".join(lines) + "\n").encode()

