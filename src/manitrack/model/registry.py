"""Finding robots: the TOML registry (``robots/*.toml``), example-robot-data, or any URDF path.

A registry file has ``name``, ``description``, ``[source]`` (``example_robot_data = NAME``, or
``urdf = PATH`` and ``package_dirs``, relative to the TOML file), ``[joints]`` (``locked``,
``home`` [rad], ``ee_frame``) and ``[limits]`` (``effort`` [N m], ``velocity`` [rad/s] by joint
name): see docs/robots.md.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
import tomllib

from manitrack.errors import ManitrackError, UnknownRobotError, URDFError
from manitrack.model.catalog import (
    catalog,
    did_you_mean,
    gripper_joints,
    kind_of,
    loader_urdf,
    moving_joints,
)
from manitrack.model.robot import RobotModel, joint_ranges, locked_configuration, urdf_text

_KNOWN_KEYS = {"name", "description", "source", "joints", "limits"}


def registry_dirs() -> list[Path]:
    """Folders searched for ``<name>.toml``: the installed copy, then a source checkout's."""
    installed = Path(str(resources.files("manitrack") / "robots"))  # a wheel's copy
    checkout = Path(__file__).resolve().parents[3] / "robots"
    return list(dict.fromkeys(d for d in (installed, checkout) if d.is_dir()))


def registry_names() -> list[str]:
    """Robots with a TOML file in the registry."""
    return sorted({p.stem for d in registry_dirs() for p in d.glob("*.toml")})


def known_robots_message() -> str:
    robots = catalog()  # (reads every example-robot-data URDF: once)
    names = {kind: ", ".join(n for n, k in robots.items() if k.kind == kind)
             for kind in ("arm", "floating-base", "other")}
    return (
        f"registry robots: {', '.join(registry_names())}; example-robot-data fixed-base arms: "
        f"{names['arm']}; other example-robot-data robots (floating-base, need --fixed-base): "
        f"{names['floating-base']}; (fixed-base, not arms): {names['other']}; or pass a URDF "
        "file path (--urdf PATH) or a robot TOML file"
    )


def load_robot(
    spec: str | Path,
    *,
    package_dirs: Sequence[str | Path] = (),
    locked_joints: Mapping[str, float] | None = None,
    ee_frame: str | None = None,
    fixed_base: bool = False,
) -> RobotModel:
    """Load a robot by registry name, example-robot-data name, URDF path or TOML path.

    ``locked_joints`` and ``ee_frame`` override the registry entry (or the defaults for a bare
    URDF); by default the gripper and finger joints are locked
    (:func:`~manitrack.model.catalog.gripper_joints`). A floating-base robot of
    example-robot-data is refused unless ``fixed_base=True`` welds its base to the world.
    Raises :class:`UnknownRobotError` listing the known robots (and the closest names) for an
    unknown name; :class:`URDFError` for a mimic joint left free or a non-physical link inertia.
    Each call reads the files again (nothing is cached: an edited URDF is seen at once).
    """
    locked = None if locked_joints is None else dict(sorted(locked_joints.items()))
    overrides, spec = (locked, ee_frame, fixed_base), str(spec)
    path = Path(spec).expanduser()
    if spec.endswith(".toml"):
        if not path.is_file():
            raise UnknownRobotError(f"robot file {spec} does not exist; {known_robots_message()}")
        return _from_toml(path, *overrides)
    if (spec.endswith(".urdf") or path.suffix.lower() in {".urdf", ".xml"} or "/" in spec
            or (path.is_file() and spec not in registry_names())):
        entry = {"source": {"urdf": str(path), "package_dirs": [str(p) for p in package_dirs]}}
        return _build(path.stem, entry, Path.cwd(), f"urdf:{path}", *overrides)
    for candidate in (d / f"{spec}.toml" for d in registry_dirs()):
        if candidate.is_file():
            return _from_toml(candidate, *overrides)
    import example_robot_data as erd

    if spec in erd.ROBOTS:
        entry = {"source": {"example_robot_data": spec}}
        return _build(spec, entry, Path.cwd(), f"example-robot-data:{spec}", *overrides)
    hint = did_you_mean(spec, sorted(set(registry_names()) | set(erd.ROBOTS)))
    raise UnknownRobotError(f"unknown robot {spec!r}.{hint} Known robots: {known_robots_message()}")


def _from_toml(path: Path, *overrides) -> RobotModel:
    try:
        entry = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ManitrackError(f"cannot read robot file {path}: {exc}") from exc
    unknown = set(entry) - _KNOWN_KEYS
    if unknown:
        raise ManitrackError(
            f"{path}: unknown keys {sorted(unknown)}; allowed: {sorted(_KNOWN_KEYS)}"
        )
    if "source" not in entry:
        raise ManitrackError(
            f"{path}: missing [source] table (example_robot_data = NAME, or urdf = PATH)"
        )
    # a value of the wrong type is refused naming the key, before any is read
    def refuse(key, what):
        return ManitrackError(f"{path}: {key} must be {what}, got {value!r}")

    def finite(x) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)

    source, joints = entry["source"], entry.get("joints", {})
    limits = entry.get("limits", {})
    for key, value, kind in (("source", source, dict), ("joints", joints, dict),
                             ("limits", limits, dict), ("name", entry.get("name", ""), str)):
        if not isinstance(value, kind):
            raise refuse(key, "a table" if kind is dict else "a string")
    unknown = set(source) - {"example_robot_data", "urdf", "package_dirs"}
    if unknown:
        raise ManitrackError(f"{path}: unknown [source] keys {sorted(unknown)}; allowed: "
                             "example_robot_data, urdf, package_dirs")
    value = source.get("package_dirs", [])
    if not isinstance(value, list) or not all(isinstance(d, str) for d in value):
        raise refuse("[source] package_dirs", "a list of folders")
    value = joints.get("home", [])
    if not isinstance(value, list) or not all(map(finite, value)):
        raise refuse("[joints] home", "a list of finite numbers [rad or m]")
    for key in ("velocity", "effort"):
        value = limits.get(key, {})
        if not isinstance(value, dict) or not all(
                finite(x) and x > 0 for x in value.values()):
            raise refuse(f"[limits] {key}", "a table {joint = value > 0}")
    name = entry.get("name", path.stem)
    return _build(name, entry, path.parent, f"registry:{path}", *overrides)


def _resolve_source(
    name: str, source: dict, base: Path
) -> tuple[Path, list[str], np.ndarray | None]:
    """Return the URDF path, package dirs and the source's own reference configuration (for
    example-robot-data, read as its loader reads them but without building the loader's meshes:
    docs/robots.md)."""
    if "example_robot_data" in source:
        import example_robot_data as erd
        from example_robot_data.utils import RobotLoader, getModelPath, readParamsFromSrdf

        erd_name = source["example_robot_data"]
        if erd_name not in erd.ROBOTS:
            hint = did_you_mean(erd_name, sorted(erd.ROBOTS))
            raise UnknownRobotError(
                f"{name}: example-robot-data has no robot {erd_name!r}.{hint} It has "
                f"{', '.join(sorted(erd.ROBOTS))}"
            )
        cls = erd.ROBOTS[erd_name]
        urdf = loader_urdf(cls)
        if urdf is None or cls.__init__ is not RobotLoader.__init__:
            wrapper = erd.load(erd_name)  # an SDF model or a loader of its own
            urdf, q0 = Path(wrapper.urdf), getattr(wrapper, "q0", None)
        else:
            model = pin.buildModelFromUrdf(str(urdf),
                                           *([pin.JointModelFreeFlyer()] if cls.free_flyer else []))
            q0 = pin.neutral(model)
            if cls.srdf_filename:
                srdf = f"{cls.path}/{cls.srdf_subpath}/{cls.srdf_filename}"
                q0 = readParamsFromSrdf(model, str(Path(getModelPath(srdf)) / srdf), False,
                                        cls.has_rotor_parameters, cls.ref_posture)
        urdf = urdf.resolve()
        # package:// URIs resolve against the folder holding the *_description packages
        pkg = [str(urdf.parents[2]), str(urdf.parents[3])]
        return urdf, pkg, None if q0 is None else np.asarray(q0, float)
    if "urdf" in source:
        urdf = Path(source["urdf"]).expanduser()
        urdf = urdf if urdf.is_absolute() else (base / urdf).resolve()
        return urdf, [str((base / p).resolve()) for p in source.get("package_dirs", [])], None
    raise ManitrackError(
        f"{name}: [source] needs example_robot_data = NAME or urdf = PATH, got {sorted(source)}"
    )


def read_urdf(urdf: Path) -> ET.Element:
    """The root element of a URDF file, or a URDFError saying what is wrong with it."""
    if not urdf.is_file():
        raise URDFError(f"URDF path {urdf} is not a file" if urdf.exists() else
                        f"URDF file {urdf} does not exist; check the path (or use a registry name)")
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise URDFError(f"cannot read URDF {urdf}: {exc}") from exc
    if root.tag != "robot":
        raise URDFError(
            f"{urdf} is XML but not a URDF (root element <{root.tag}>, expected <robot>)"
        )
    return root


#: the URDF numbers read before Pinocchio and MuJoCo see the file: (element, attribute) ->
#: (count, low, high); urdfdom misreads NaN, inf and text (C++ errors naming no joint)
URDF_NUMBERS = {("mass", "value"): (1, 0.0, 1e6), ("origin", "xyz"): (3, -1e3, 1e3),
                ("origin", "rpy"): (3, -1e3, 1e3), ("axis", "xyz"): (3, -1.0, 1.0),
                **{("limit", k): (1, -1e6, 1e6) for k in ("lower", "upper")},
                **{("limit", k): (1, 0.0, 1e9) for k in ("effort", "velocity")},
                **{("dynamics", k): (1, 0.0, 1e6) for k in ("damping", "friction", "armature")},
                **{("inertia", k): (1, -1e6, 1e6) for k in ("ixx", "iyy", "izz", "ixy", "ixz",
                                                            "iyz")}}


def _check_numbers(urdf: Path, root: ET.Element) -> None:
    r"""Refuse a URDF number that is not finite or out of :data:`URDF_NUMBERS`' range, a zero
    joint axis and limits lower > upper, naming the link or joint, the element and the fix;
    then a link whose rotational inertia no rigid body can have, naming the link: a physical
    inertia has principal moments 0 <= lambda_1 <= lambda_2 <= lambda_3 with
    lambda_3 = int (x^2 + y^2) dm <= int (x^2 + y^2 + 2 z^2) dm = lambda_1 + lambda_2 (z the
    axis of lambda_3), to 1e-6 lambda_3 + 1e-12 kg m^2 (docs/robots.md); a moving link with
    mass needs lambda_1 > 0."""
    for el in [*root.iter("link"), *root.iter("joint")]:
        where = f"{urdf.name}: {el.tag} {el.get('name')!r}"
        for (tag, attr), (count, low, high) in URDF_NUMBERS.items():
            for child in el.iter(tag):
                text = child.get(attr)
                try:
                    v = [] if text is None else [float(x) for x in text.split()]
                except ValueError:
                    v = [np.nan]
                if text is not None and not (len(v) == count and all(low <= x <= high
                                                                     for x in v)):
                    raise URDFError(f"{where}: <{tag} {attr}={text!r}> must be {count} finite "
                                    f"number(s) in [{low:g}, {high:g}]; fix the URDF")
        axis = el.find("axis")
        if el.get("type") not in (None, "fixed", "floating") and axis is not None and not any(
                float(x) for x in axis.get("xyz", "1 0 0").split()):
            raise URDFError(f"{where}: <axis xyz='0 0 0'> has no direction; give a unit axis")
        limit = el.find("limit")
        if limit is not None and float(limit.get("lower", 0)) > float(limit.get("upper", 0)):
            raise URDFError(f"{where}: <limit> lower {limit.get('lower')} > upper "
                            f"{limit.get('upper')}; swap them")
    # links moved by a joint: each is a simulated body (a point mass welded to one merges in)
    moved = {j.child for j in moving_joints(root)}
    for link in root.iter("link"):
        el = link.find("inertial/inertia")
        if el is None:
            continue
        g = [float(el.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
        lam = np.linalg.eigvalsh(np.take(g, [[0, 1, 2], [1, 3, 4], [2, 4, 5]]))  # (finite)
        tol = 1e-6 * abs(lam[2]) + 1e-12
        mass_el = link.find("inertial/mass")
        mass = float(mass_el.get("value", 0.0)) if mass_el is not None else 0.0
        if mass > 0 and link.get("name") in moved and lam[0] <= tol:
            raise URDFError(
                f"{urdf}: link {link.get('name')!r} ({mass:g} kg) has a degenerate inertia: "
                f"principal moments {np.array2string(lam, precision=4)} [kg m^2] include zero "
                "(a point or a line mass), which the simulator cannot integrate. Give the link "
                "a positive <inertia> (e.g. the moments of a box or cylinder of its size and "
                "mass)."
            )
        if lam[0] < -tol or lam[0] + lam[1] < lam[2] - tol:
            raise URDFError(
                f"{urdf}: link {link.get('name')!r} has a non-physical inertia: principal "
                f"moments {np.array2string(lam, precision=4)} [kg m^2] break "
                "lambda_1 + lambda_2 >= lambda_3 (or are negative), which no rigid body can "
                "have. Fix the link's <inertia> in the URDF (e.g. the moments of a box or "
                "cylinder of its size and mass)."
            )


def _default_locks(full: pin.Model, root: ET.Element, q_src) -> dict[str, float]:
    """Gripper and finger joints locked at the source's reference value (else 0 clipped into
    the limits)."""
    locks, lo, hi = {}, full.lowerPositionLimit, full.upperPositionLimit
    for jm in (full.joints[full.getJointId(j)] for j in gripper_joints(root)
               if full.existJointName(j)):
        k = jm.idx_q
        value = q_src[k] if q_src is not None and len(q_src) == full.nq and jm.nq == 1 else 0.0
        locks[full.names[jm.id]] = float(np.clip(value, lo[k], hi[k]) if jm.nq == 1 else value)
    return locks


#: a home whose end-effector Jacobian (linear rows divided by the arm's reach) has a smallest
#: singular value below this is singular for end-effector paths: the default home moves away
SINGULAR_HOME = 0.1


def _home_conditioning(model: pin.Model, ee: str):
    r"""Two measures of a posture theta (angles): c(theta) = (lambda_min(D^-1/2 M D^-1/2),
    sigma_min(S J)), the inertia's conditioning (D = diag M) and the end-effector Jacobian's
    (world-aligned, its linear rows S-scaled by 1 / reach, reach = the sum of the joint offsets;
    only for arms of 6 joints or more, which can follow a pose); and b(theta) / reach, b >= 0
    [m] how far the end effector is below 0.1 reach above the base's plane (z = 0)."""
    data, fid, neutral = model.createData(), model.getFrameId(ee), pin.neutral(model)
    reach = sum(np.linalg.norm(p.translation) for p in model.jointPlacements[1:])
    scale = np.r_[np.full(3, 1.0 / (reach + 1e-3)), np.ones(3)][:, None]

    def conditioning(angles):
        q = pin.integrate(model, neutral, angles)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        d = 1.0 / np.sqrt(np.diag(M))
        lam = float(np.linalg.eigvalsh(d[:, None] * M * d[None, :])[0])
        if model.nv < 6:
            return lam, np.inf
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        return lam, float(np.linalg.svd(scale * J, compute_uv=False)[-1])

    def below_table(angles) -> float:
        pin.framesForwardKinematics(model, data, pin.integrate(model, neutral, angles))
        return max(0.0, 0.1 * reach - float(data.oMf[fid].translation[2])) / max(reach, 1e-3)

    return conditioning, below_table


def _full_model(urdf: Path, root: ET.Element) -> pin.Model:
    """The URDF's Pinocchio model with its ``<dynamics armature>`` (which manitrack identify
    writes), refused unless every joint has one degree of freedom."""
    try:
        full = pin.buildModelFromXML(urdf_text(urdf))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Pinocchio cannot parse {urdf}: {exc}") from exc
    armature = full.armature.copy()  # (a number in range: _check_numbers)
    for j in root.findall("joint/dynamics[@armature]/.."):
        if full.existJointName(j.get("name")):
            armature[full.joints[full.getJointId(j.get("name"))].idx_v] = float(
                j.find("dynamics").get("armature"))
    full.armature = armature
    for jm in (jm for jm in list(full.joints)[1:] if jm.nv != 1):
        raise URDFError(
            f"{urdf}: joint {full.names[jm.id]!r} has {jm.nv} degrees of freedom "
            f"({jm.shortname()}); manitrack handles fixed-base arms with 1-dof joints "
            "(revolute, continuous, prismatic)"
        )
    return full


def _build(name, entry, base: Path, source_desc, locked_override, ee_override,
           fixed_base=False) -> RobotModel:
    notes: list[str] = []
    erd_name = entry["source"].get("example_robot_data")
    kind = kind_of(erd_name) if erd_name else None
    if kind is not None and kind.welded:
        notes.append(f"{name}: a single-chain arm that example-robot-data loads with a "
                     "free-flyer base, welded to the world")
    elif kind is not None and kind.kind == "floating-base":
        if not fixed_base:
            raise ManitrackError(
                f"{name} is a floating-base robot ({kind.reason}): manitrack's joint-space laws "
                "and plants are for fixed-base arms, and running it as one would weld its base "
                "to the world (a foot or the trunk as the end effector). Pass --fixed-base "
                "(load_robot(..., fixed_base=True)) to study it welded to the world anyway, or "
                "pick a fixed-base arm."
            )
        notes.append(f"{name} is a floating-base robot: its base is welded to the world "
                     "(--fixed-base)")
    urdf, pkg_dirs, q_src = _resolve_source(name, entry["source"], base)
    root = read_urdf(urdf)
    _check_numbers(urdf, root)
    full = _full_model(urdf, root)
    joints_cfg = entry.get("joints", {})

    if locked_override is not None or "locked" in joints_cfg:
        locked = dict(joints_cfg["locked"] if locked_override is None else locked_override)
    else:
        locked = _default_locks(full, root, q_src)
        if locked:
            notes.append(f"gripper / finger joints locked by default: {sorted(locked)}")
    # a moving mimic joint left free is not an independent actuator
    free = [(j.name, j.mimic) for j in moving_joints(root) if j.mimic and j.name not in locked]
    if free:
        which = ", ".join(f"{a!r} mimics {b!r}" for a, b in free)
        raise URDFError(
            f"{name}: {urdf.name} has mimic joints ({which}); manitrack would treat each as an "
            "independent actuated joint, which it is not. Lock them (TOML [joints] locked = "
            "{...}, or load_robot(..., locked_joints=...))."
        )
    full_names = list(full.names[1:])
    unknown = [j for j in locked if j not in full_names]
    if unknown:
        raise ManitrackError(
            f"{name}: cannot lock unknown joints {unknown}; the URDF's joints are {full_names}"
        )
    for jname, value in locked.items():
        jm = full.joints[full.getJointId(jname)]
        lo, hi = full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q]
        if jm.nq == 1 and not (lo - 1e-9 <= float(value) <= hi + 1e-9):
            raise ManitrackError(
                f"{name}: locked joint {jname!r} = {float(value)} is outside its limits "
                f"[{lo}, {hi}]; pick a lock value inside them"
            )
    model = pin.buildReducedModel(full, *locked_configuration(full, locked)) if locked else full

    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    empty = [jm for jm in list(model.joints)[1:] if jm.nq == 1 and not lo[jm.idx_q] < hi[jm.idx_q]]
    if empty:  # Pinocchio's parser warns that it ignores such limits: so do we, consistently
        k = [jm.idx_q for jm in empty]
        lo[k], hi[k] = -np.inf, np.inf
        model.lowerPositionLimit, model.upperPositionLimit = lo, hi
        notes.append(f"joints {[model.names[jm.id] for jm in empty]} have equal lower and upper "
                     "limits in the URDF (Pinocchio ignores such limits): treated as unlimited")

    massless = [model.names[j] for j in range(1, model.njoints) if model.inertias[j].mass <= 0.0]
    if massless:
        raise URDFError(
            f"{urdf}: the links moved by joints {massless} have no mass (no <inertial> in the "
            "URDF); dynamics needs the mass and inertia of every moving link. Add <inertial> "
            "elements, or lock those joints."
        )
    if model.nv == 0:
        raise URDFError(f"{urdf}: no moving joint{' once locked' if locked else ''}; manitrack "
                        "tracks arms of revolute, continuous or prismatic joints")
    joint_names = list(model.names[1:])

    ee = ee_override or joints_cfg.get("ee_frame")
    if ee is None:
        ee = model.frames[len(model.frames) - 1].name
        notes.append(f"end-effector frame not given: using the last frame, {ee!r}")
    if not model.existFrame(ee):
        raise ManitrackError(
            f"{name}: no frame {ee!r}; frames are {', '.join(f.name for f in model.frames)}"
        )

    q_home = _home(name, model, full, ee, joints_cfg, q_src, locked, notes)
    vel, eff = np.array(model.velocityLimit, float), np.array(model.effortLimit, float)
    limits = entry.get("limits", {})
    for key, arr in (("velocity", vel), ("effort", eff)):
        for jname, value in limits.get(key, {}).items():
            if jname not in joint_names:
                raise ManitrackError(
                    f"{name}: [limits] {key} names unknown joint {jname!r}; joints: {joint_names}"
                )
            arr[model.joints[model.getJointId(jname)].idx_v] = float(value)
        missing = [j for j, x in zip(joint_names, arr, strict=True) if not np.isfinite(x) or x <= 0]
        if missing:
            arr[[joint_names.index(j) for j in missing]] = np.inf
            notes.append(f"no {key} limit in the URDF for {missing}: treated as unlimited")

    robot = RobotModel(name=name, pin_model=model, urdf_path=urdf, package_dirs=tuple(pkg_dirs),
                       locked_joints=locked, q_home=q_home, ee_frame=ee, velocity_limit=vel,
                       effort_limit=eff, source=source_desc, notes=tuple(notes))
    robot.check_configuration(q_home, name=f"{name} home configuration")
    return robot


def _home(name, model, full, ee, joints_cfg, q_src, locked, notes: list[str]) -> np.ndarray:
    r"""The TOML's home; else the source's reference configuration if it is inside the limits
    and not singular (:data:`SINGULAR_HOME`); else a posture inside the middle half of each
    joint range, away from kinematic singularities and badly conditioned inertias
    (docs/robots.md): from ``start`` (the source's posture, or mid-range; zero for unlimited
    joints) the one that maximises
    log lambda_min + log sigma_min - 0.05 |theta - start|^2 [rad^2] - 1e3 (b / reach)^2
    (:func:`_home_conditioning`; L-BFGS-B, bounded), without the distance term if that posture
    is still singular. Says which in ``notes``."""
    start = None
    if "home" in joints_cfg:
        home_angles = np.asarray(joints_cfg["home"], float)
        if home_angles.shape != (model.nv,):
            raise ManitrackError(
                f"{name}: [joints] home has {home_angles.size} entries, expected {model.nv} "
                f"(one angle per actuated joint: {list(model.names[1:])})"
            )
        return pin.integrate(model, pin.neutral(model), home_angles)
    conditioning, below_table = _home_conditioning(model, ee)
    if q_src is not None and len(q_src) == full.nq:
        # the source's reference configuration without its locked coordinates
        keep = [k for j in range(1, full.njoints) if full.names[j] not in locked
                for k in range(full.joints[j].idx_q, full.joints[j].idx_q + full.joints[j].nq)]
        q_home = np.asarray(q_src)[keep]
        start = pin.difference(model, pin.neutral(model), q_home)
        if not all(abs(q_home[k] - mid) <= half + 1e-9 for _, k, mid, half in joint_ranges(model)):
            notes.append("the source's reference configuration is outside the URDF's joint "
                         "limits: using a default home instead")
            start = None
        elif conditioning(start)[1] < SINGULAR_HOME:
            notes.append("the source's reference configuration is a kinematic singularity of "
                         f"{ee!r}: using a default home near it instead")
        else:
            notes.append("home configuration: the source's reference configuration")
            return q_home
    notes.append("home configuration: chosen inside the middle half of every joint range, away "
                 "from kinematic singularities and postures where two joint axes line up")
    from scipy.optimize import minimize

    x0 = np.zeros(model.nv)
    bounds: list[tuple[float | None, float | None]] = [(None, None)] * model.nv
    for iv, _, mid, half in joint_ranges(model):
        bounds[iv] = (mid - 0.5 * half, mid + 0.5 * half)
        x0[iv] = mid if start is None else np.clip(start[iv], *bounds[iv])

    def cost(angles, weight=0.05):
        lam, sig = conditioning(angles)
        log_sig = np.log(sig + 1e-9) if np.isfinite(sig) else 0.0
        return float(weight * np.sum((angles - x0) ** 2) - np.log(lam + 1e-9) - log_sig
                     + 1e3 * below_table(angles) ** 2)

    for weight in (0.05, 0.0):  # the nearest sound posture; else the best-conditioned one
        x = minimize(cost, x0, (weight,), "L-BFGS-B", bounds=bounds, options={"maxiter": 100}).x
        if conditioning(x)[1] >= SINGULAR_HOME:
            break
    return pin.integrate(model, pin.neutral(model), np.asarray(x if cost(x) <= cost(x0) else x0))
