"""Replay hostile, huge and malformed inputs against every ``manitrack`` command (issue 20).

Each case is an argv, the files it needs (written into its own scratch folder first), the exit
code it must end with and fragments its output must hold. Every case runs in a subprocess bounded
in time (``timeout``) and memory (``RLIMIT_AS``), in its scratch folder; besides its exit code and
fragments, a case fails on a Python traceback or on the scratch folder's absolute path in its
standard output (summaries, tables and JSON name paths as the user gave them).

    python scripts/fuzz_inputs.py            # every case
    python scripts/fuzz_inputs.py --fast     # the cases refused before any simulation
    python scripts/fuzz_inputs.py --slow     # the others (they simulate a little first)
    python scripts/fuzz_inputs.py --fast --in-process   # the same, in this process (the tests)
    python scripts/fuzz_inputs.py -k urdf    # the cases whose name holds 'urdf'

Prints one line per case and a total; exits 1 if any case fails. See docs/hostile-inputs.md.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

MEMORY_LIMIT = 3 << 30  # [B] address space of one case: a gigabyte allocation is a failure
FAST_TIMEOUT = 60.0  # [s] a refusal before work, on a loaded 2-core machine
SLOW_TIMEOUT = 300.0  # [s] the cases that simulate a little first
MAX_ROWS = 2_000_000  # rows of a table file (trajectories/files.py; tests/test_fuzz.py compares)


@dataclass(frozen=True)
class Case:
    name: str
    argv: tuple[str, ...]
    rc: int
    fragments: tuple[str, ...]  # each must appear in stdout + stderr (case-insensitive)
    files: dict[str, str | bytes] = field(default_factory=dict)
    fast: bool = True  # refused before any simulation: runs in the tests' subset
    setup: tuple[tuple[str, ...], ...] = ()  # commands run first in the same folder (rc 0)
    interrupt: float = 0.0  # [s] if > 0: Ctrl-C (SIGINT) after this long (subprocess only)


# ---------------------------------------------------------------------------- fixture files

ARM = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0" rpy="0 0 0"/><mass value="{mass}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="0.05"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.2 0.01 0" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="{origin}" rpy="0 0 0"/><axis xyz="{axis}"/>
    <limit lower="{lower}" upper="2.5" effort="{effort}" velocity="3"/>
    <dynamics damping="{damping}" friction="0.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link1"/><child link="link2"/>{mimic}
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="4"/>
  </joint>
</robot>
"""
ARM_VALUES = dict(mass="2.0", iyy="0.05", origin="0 0 0.1", axis="0 1 0", lower="-2.5",
                  effort="50", damping="0.2", mimic="")


def arm(**values: str) -> str:
    """The two-link arm's URDF with some attribute values replaced."""
    return ARM.format(**{**ARM_VALUES, **values})


def toml(*lines: str) -> str:
    return "\n".join(lines) + "\n"


ROBOT_TOML = toml('name = "arm"', "[source]", 'urdf = "arm.urdf"', "[joints]",
                  "home = [0.3, 0.5]", 'ee_frame = "link2"')
XXE = ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
       '<robot name="x"><link name="&x;"/></robot>')
LAUGHS = ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
          + "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(8))
          + ']><robot name="&i;"/>')
SWEEP = toml("[sweep]", 'name = "s"', "[base]", 'robot = "ur5"', 'controllers = ["pd-gravity"]',
             "duration = 0.05")


def npz_header(shape: tuple[int, ...]) -> bytes:
    """A .npz whose ``t`` member declares ``shape`` (float64) but holds a few bytes, after a
    rollout's metadata member (so a reader must not stop at a missing ``__meta__``)."""
    import json
    import zipfile

    import numpy as np

    header, meta = io.BytesIO(), io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": shape})
    np.save(meta, np.array(json.dumps({"format": "manitrack.rollout/2"})))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        archive.writestr("__meta__.npy", meta.getvalue())
        archive.writestr("t.npy", header.getvalue() + b"\0" * 64)
    return out.getvalue()


#: header-declared sizes of the crafted .npz members (float64): 7.5 GB and 75 GB
HUGE_SHAPES = {"1e9": (10**9,), "1e5x1e5": (10**5, 10**5)}
NPZ_FRAGMENTS = ("declares", "over the limit", "split it")  # (the member's size, the bound, fix)
LONG_CSV = "t\n" + "0\n" * (MAX_ROWS + 1)  # 4 MB of short rows, one over the limit
CSV_FRAGMENTS = (f"more than {MAX_ROWS:,} rows", "resample")


def npz_damaged() -> bytes:
    """A rollout-like .npz whose ``t`` member's deflate stream has 40 bytes inverted."""
    import json
    import zipfile

    import numpy as np

    out = io.BytesIO()
    np.savez_compressed(out, __meta__=np.array(json.dumps({"format": "manitrack.rollout/2"})),
                        t=np.arange(1000.0))
    data = bytearray(out.getvalue())
    info = zipfile.ZipFile(out).getinfo("t.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40  # (local header)
    data[start:start + 40] = bytes(b ^ 0xFF for b in data[start:start + 40])
    return bytes(data)


# ---------------------------------------------------------------------------- the cases


def _cases() -> list[Case]:
    cases: list[Case] = []

    def add(name, argv, rc, *fragments, files=None, fast=True, setup=(), interrupt=0.0):
        cases.append(Case(name, tuple(argv), rc, fragments, dict(files or {}), fast, setup,
                          interrupt))

    # -- the parser: every command
    for command in ("run", "compare", "attitude", "pointing", "pose", "sweep", "replay", "model",
                    "identify"):
        add(f"{command}-unknown-flag", [command, "--no-such-flag"], 2, "error")
    add("no-command", [], 2, "command")
    add("unknown-command", ["fly"], 2, "invalid choice")

    # -- numbers every simulating command takes, refused with the flag named
    curved = ("attitude", "pointing", "pose")
    for command in ("run",) + curved:
        dt = "--dt-control"
        add(f"{command}-duration-abc", [command, "--duration", "abc"], 2, "--duration")
        add(f"{command}-duration-nan", [command, "--duration", "nan"], 2, "--duration")
        add(f"{command}-duration-inf", [command, "--duration", "inf"], 2, "--duration")
        add(f"{command}-duration-negative", [command, "--duration", "-1"], 2, "--duration")
        add(f"{command}-duration-zero", [command, "--duration", "0"], 2, "--duration")
        add(f"{command}-dt-zero", [command, dt, "0"], 2, dt)
        add(f"{command}-dt-negative", [command, dt, "-0.001"], 2, dt)
        add(f"{command}-steps-huge", [command, "--duration", "1e7"], 2, "steps")
        add(f"{command}-log-every-zero", [command, "--log-every", "0"], 2, "--log-every")
        add(f"{command}-seed-negative", [command, "--seed", "-1"], 2, "--seed")
        add(f"{command}-seed-float", [command, "--seed", "1.5"], 2, "--seed")
        add(f"{command}-noise-huge", [command, "--noise-q", "1e300"], 2, "--noise-q")
        add(f"{command}-noise-negative", [command, "--noise-qdot", "-1"], 2, "--noise-qdot")
        add(f"{command}-out-empty", [command, "--out", ""], 2, "--out")
        add(f"{command}-out-dot", [command, "--out", "."], 2, "--out")
        add(f"{command}-out-file", [command, "--out", "f.txt"], 2, "is a file",
            files={"f.txt": "x"})
        add(f"{command}-out-proc", [command, "--out", "/proc/manitrack-x"], 2, "--out")
        add(f"{command}-out-long", [command, "--out", "x" * 300], 2, "--out")
        add(f"{command}-html-dir", [command, "--html", "d"], 2, "--html", files={"d/k": "x"})
        add(f"{command}-config-missing", [command, "--config", "no.toml"], 2, "no.toml")
        add(f"{command}-config-bytes", [command, "--config", "c.toml"], 2, "c.toml",
            files={"c.toml": b"\xff\xfe\x00duration = 1"})
        add(f"{command}-config-not-toml", [command, "--config", "c.toml"], 2, "c.toml",
            files={"c.toml": "duration = = 1"})
        add(f"{command}-config-unknown-key", [command, "--config", "c.toml"], 2, "colour",
            files={"c.toml": "colour = 1\n"})
        add(f"{command}-config-wrong-type", [command, "--config", "c.toml"], 2, "duration",
            files={"c.toml": 'duration = "long"\n'})
        add(f"{command}-config-is-folder", [command, "--config", "d"], 2, "d",
            files={"d/k": "x"})
    for command in curved:
        add(f"{command}-speed-huge", [command, "--speed", "1e300"], 2, "--speed")
        add(f"{command}-speed-zero", [command, "--speed", "0"], 2, "--speed")
        add(f"{command}-initial-error-nan", [command, "--initial-error-deg", "nan"], 2,
            "--initial-error-deg")
        add(f"{command}-initial-error-huge", [command, "--initial-error-deg", "1e308"], 2,
            "--initial-error-deg")
        add(f"{command}-kd-abc", [command, "--kd", "abc"], 2, "--kd")
        add(f"{command}-kd-negative", [command, "--kd", "-3"], 2, "kd")
    # the body's own values
    for command in ("attitude", "pose"):
        add(f"{command}-inertia-huge", [command, "--inertia", "1e300,1e300,1e300"], 2,
            "--inertia")
        add(f"{command}-inertia-tiny", [command, "--inertia", "1e-300,1e-300,1e-300"], 2,
            "1e-9 kg m^2")
        add(f"{command}-inertia-negative", [command, "--inertia", "-1,1,1"], 2, "inertia")
        add(f"{command}-inertia-triangle", [command, "--inertia", "1,1,5"], 2, "inertia")
        add(f"{command}-inertia-count", [command, "--inertia", "1,2"], 2, "--inertia")
        add(f"{command}-axis-zero", [command, "--axis", "0,0,0"], 2, "--axis")
    add("attitude-kp-huge", ["attitude", "--kp", "1e300"], 2, "--kp")
    add("attitude-kp-negative", ["attitude", "--kp", "-1"], 2, "kp")
    add("attitude-error-unknown", ["attitude", "--error", "cosine"], 2, "--error")
    add("pointing-direction-zero", ["pointing", "--direction", "0,0,0"], 2, "--direction")
    add("pointing-kp-huge", ["pointing", "--kp", "1e300"], 2, "--kp")
    add("pointing-kp-abc", ["pointing", "--kp", "abc"], 2, "--kp")
    add("pose-mass-huge", ["pose", "--mass", "1e300"], 2, "--mass")
    add("pose-mass-zero", ["pose", "--mass", "0"], 2, "--mass")
    add("pose-com-nan", ["pose", "--com", "nan,0,0"], 2, "--com")
    add("pose-stiffness-abc", ["pose", "--stiffness", "a,b"], 2, "--stiffness")
    add("pose-kd-count", ["pose", "--kd", "1,2,3"], 2, "--kd")
    add("pose-kp-rot-huge", ["pose", "--kp-rot", "1e300"], 2, "--kp-rot")
    add("pose-position-error-huge", ["pose", "--initial-position-error", "1e300"], 2,
        "--initial-position-error")
    add("pose-direction-zero", ["pose", "--direction", "0,0,0"], 2, "--direction")

    # -- arm flags (run and compare share them)
    for command in ("run", "compare"):
        add(f"{command}-kp-huge", [command, "--kp", "1e300", "--kd", "1"], 2, "--kp")
        add(f"{command}-kp-nan", [command, "--kp", "nan"], 2, "--kp")
        add(f"{command}-kp-count", [command, "--kp", "1,2,3", "--kd", "1,2,3"], 2, "kp")
        add(f"{command}-initial-velocity-huge", [command, "--initial-velocity", "1e300"], 2,
            "--initial-velocity")
        add(f"{command}-initial-error-huge", [command, "--initial-error", "1e300"], 2,
            "--initial-error")
        add(f"{command}-payload-huge", [command, "--payload", "1e300"], 2, "--payload")
        add(f"{command}-payload-negative", [command, "--payload", "-1"], 2, "--payload")
        add(f"{command}-inertia-scale-zero", [command, "--inertia-scale", "0"], 2,
            "--inertia-scale")
        add(f"{command}-inertia-scale-huge", [command, "--inertia-scale", "1e300"], 2,
            "--inertia-scale")
        add(f"{command}-dt-plant-above", [command, "--dt-plant", "0.01"], 2, "--dt-plant")
        add(f"{command}-dt-plant-tiny", [command, "--dt-plant", "1e-9"], 2, "steps")
        add(f"{command}-robot-unknown", [command, "--robot", "r2d2"], 2, "r2d2")
        add(f"{command}-urdf-missing", [command, "--urdf", "none.urdf"], 2, "none.urdf")
        add(f"{command}-params-not-json", [command, "--trajectory-params", "{amp"], 2,
            "--trajectory-params")
        add(f"{command}-params-list", [command, "--trajectory-params", "[1]"], 2,
            "--trajectory-params")
        add(f"{command}-params-unknown", [command, "--trajectory-params", '{"colour": 1}'], 2,
            "colour")
        add(f"{command}-amplitude-huge", [command, "--trajectory-params", '{"amplitude": 1e308}'],
            2, "amplitude")
        add(f"{command}-harmonics-huge",
            [command, "--trajectory", "fourier", "--trajectory-params", '{"n_harmonics": 1e9}'],
            2, "n_harmonics")
        add(f"{command}-ik-dt-tiny",
            [command, "--trajectory", "ee-line", "--trajectory-params", '{"ik_dt": 1e-9}'], 2,
            "ik_dt")
        add(f"{command}-gains-malformed", [command, "--gains", "augmented-pd:kp"], 2, "--gains")
        add(f"{command}-gains-unknown-law", [command, "--gains", "magic:kp=1:kd=1"], 2, "magic")
        add(f"{command}-trajectory-file-missing",
            [command, "--trajectory", "file", "--trajectory-params", '{"path": "no.csv"}'], 2,
            "no.csv")
        add(f"{command}-trajectory-file-nan",
            [command, "--trajectory", "file", "--trajectory-params", '{"path": "q.csv"}'], 2,
            "q.csv", files={"q.csv": "t,q_1,q_2,q_3,q_4,q_5,q_6\n0,0,0,0,0,0,0\n1,nan,0,0,0,0,0\n"})
        add(f"{command}-trajectory-file-rows",
            [command, "--trajectory", "file", "--trajectory-params", '{"path": "q.csv"}'], 2,
            "q.csv", files={"q.csv": "t,q_1\n0,0,0\n1\n"})
        file_args = [command, "--trajectory", "file", "--trajectory-params"]
        add(f"{command}-trajectory-file-rows-over", [*file_args, '{"path": "q.csv"}'], 2,
            "q.csv", *CSV_FRAGMENTS, files={"q.csv": LONG_CSV})
        add(f"{command}-trajectory-npz-damaged", [*file_args, '{"path": "q.npz"}'], 2, "q.npz",
            "damaged", files={"q.npz": npz_damaged()})
        for key, shape in HUGE_SHAPES.items():
            add(f"{command}-trajectory-npz-declares-{key}", [*file_args, '{"path": "q.npz"}'], 2,
                "q.npz", *NPZ_FRAGMENTS, files={"q.npz": npz_header(shape)})
    add("compare-controllers-unknown", ["compare", "--controllers", "magic"], 2, "magic")
    add("compare-controllers-twice", ["compare", "--controllers", "pd-gravity,pd-gravity"], 2,
        "pd-gravity")
    add("compare-controllers-empty", ["compare", "--controllers", ""], 2, "--controllers")
    add("compare-duration-5000", ["compare", "--duration", "5000"], 2, "GB")

    # -- robot files: a URDF or robot TOML, read by every arm command (model is the quickest)
    bad_urdfs = {
        "mass-abc": (arm(mass="abc"), "mass"),
        "mass-nan": (arm(mass="nan"), "mass"),
        "mass-inf": (arm(mass="inf"), "mass"),
        "mass-negative": (arm(mass="-2"), "mass"),
        "mass-huge": (arm(mass="1e300"), "mass"),
        "inertia-nan": (arm(iyy="nan"), "inertia"),
        "axis-zero": (arm(axis="0 0 0"), "axis"),
        "axis-abc": (arm(axis="0 a 1"), "axis"),
        "lower-above-upper": (arm(lower="3"), "lower"),
        "origin-nan": (arm(origin="0 nan 0.1"), "shoulder"),
        "effort-nan": (arm(effort="nan"), "effort"),
        "damping-negative": (arm(damping="-1"), "damping"),
        "broken-xml": ("<robot name='x'><link name='a'></robot>", "arm.urdf"),
        "not-urdf": ("<mujoco/>", "not a URDF"),
        "empty": ("", "arm.urdf"),
        "xxe": (XXE, "arm.urdf"),
        "billion-laughs": (LAUGHS, "arm.urdf"),
    }
    for key, (text, fragment) in bad_urdfs.items():
        add(f"urdf-{key}", ["model", "--urdf", "arm.urdf"], 2, fragment,
            files={"arm.urdf": text})
    add("urdf-mass-abc-run", ["run", "--urdf", "arm.urdf"], 2, "mass",
        files={"arm.urdf": arm(mass="abc")})
    add("urdf-mimic-locked", ["model", "--urdf", "arm.urdf", "--json"], 0, "elbow",
        files={"arm.urdf": arm(mimic='<mimic joint="shoulder" multiplier="1"/>')})
    bad_tomls = {
        "bytes": (b"name = \xff\xfe", "arm.toml"),
        "source-string": (toml('name = "arm"', 'source = "ur5"'), "source"),
        "joints-list": (toml('name = "arm"', "joints = [1]", "[source]", 'urdf = "arm.urdf"'),
                        "joints"),
        "limits-string": (toml('name = "arm"', 'limits = "x"', "[source]", 'urdf = "arm.urdf"'),
                          "limits"),
        "package-dirs-string": (toml('name = "arm"', "[source]", 'urdf = "arm.urdf"',
                                     'package_dirs = "abc"'), "package_dirs"),
        "source-unknown-key": (toml('name = "arm"', "[source]", 'urdf = "arm.urdf"',
                                    "colour = 1"), "colour"),
        "home-strings": (toml('name = "arm"', "[source]", 'urdf = "arm.urdf"', "[joints]",
                              'home = ["a", "b"]'), "home"),
        "effort-nan": (toml('name = "arm"', "[source]", 'urdf = "arm.urdf"', "[limits]",
                            "effort = nan"), "effort"),
        "urdf-missing": (toml('name = "arm"', "[source]", 'urdf = "none.urdf"'), "none.urdf"),
    }
    for key, (text, fragment) in bad_tomls.items():
        add(f"robot-toml-{key}", ["model", "arm.toml"], 2, fragment,
            files={"arm.toml": text, "arm.urdf": arm()})

    # -- model
    add("model-samples-negative", ["model", "ur5", "--samples", "-3"], 2, "> 0")
    add("model-samples-zero", ["model", "ur5", "--samples", "0"], 2, "> 0")
    add("model-samples-huge", ["model", "ur5", "--samples", "1000000000"], 2, "--samples")
    add("model-samples-abc", ["model", "ur5", "--samples", "abc"], 2, "--samples")
    add("model-seed-negative", ["model", "ur5", "--seed", "-1"], 2, "--seed")
    add("model-robot-unknown", ["model", "r2d2"], 2, "r2d2")
    add("model-two-robots", ["model", "ur5", "--robot", "panda"], 2, "")
    add("model-floating-base", ["model", "solo12"], 2, "--fixed-base")

    # -- sweep files
    sweeps = {
        "sweep-int": (toml("sweep = 5"), "sweep"),
        "grid-int": (SWEEP + "grid = 5\n", "grid"),
        "random-list": (SWEEP + "random = [1]\n", "random"),
        "draws-huge": (SWEEP + toml("[random]", "draws = 10000000", "payload = [0.0, 1.0]"),
                       "draws"),
        "grid-huge": (SWEEP + toml("[grid]", *(f"{k} = [{', '.join(['0.1'] * 300)}]" for k in
                                                ("payload", "noise_q", "noise_qdot"))), "runs"),
        "grid-unknown-key": (SWEEP + toml("[grid]", "colour = [1, 2]"), "colour"),
        "grid-empty-list": (SWEEP + toml("[grid]", "payload = []"), "payload"),
        "grid-bad-value": (SWEEP + toml("[grid]", "payload = [-1.0, 1.0]"), "payload"),
        "law-twice": (SWEEP.replace('["pd-gravity"]', '["pd-gravity", "pd-gravity"]'),
                      "pd-gravity"),
        "name-slash": (SWEEP.replace('name = "s"', 'name = "../../x"'), "name"),
        "not-toml": ("[sweep\n", "s.toml"),
        "bytes": (b"\xff\xfe[sweep]", "s.toml"),
        "steps-huge": (SWEEP.replace("duration = 0.05", "duration = 1e7"), "steps"),
    }
    for key, (text, fragment) in sweeps.items():
        add(f"sweep-{key}", ["sweep", "s.toml", "--out", "o"], 2, fragment,
            files={"s.toml": text})
    add("sweep-file-missing", ["sweep", "none.toml"], 2, "none.toml")
    add("sweep-workers-zero", ["sweep", "s.toml", "--workers", "0"], 2, "--workers",
        files={"s.toml": SWEEP})
    add("sweep-workers-negative", ["sweep", "s.toml", "--workers", "-4"], 2, "--workers",
        files={"s.toml": SWEEP})
    add("sweep-out-file", ["sweep", "s.toml", "--out", "f.txt"], 2, "is a file",
        files={"s.toml": SWEEP, "f.txt": "x"})
    add("sweep-out-dot", ["sweep", "s.toml", "--out", "."], 2, "--out", files={"s.toml": SWEEP})
    add("sweep-resume-nothing", ["sweep", "s.toml", "--resume", "--out", "o"], 2, "--resume",
        files={"s.toml": SWEEP})
    add("sweep-resume-json-list", ["sweep", "s.toml", "--resume", "--out", "o"], 2, "did not write",
        files={"s.toml": SWEEP, "o/sweep.json": "[1, 2]"})
    add("sweep-resume-and-overwrite", ["sweep", "s.toml", "--resume", "--overwrite", "--out",
                                       "o"], 2, "--resume", files={"s.toml": SWEEP})

    # -- replay
    add("replay-missing", ["replay", "none"], 2, "none")
    add("replay-empty-folder", ["replay", "d"], 2, "d", files={"d/k.txt": "x"})
    add("replay-not-npz", ["replay", "x.npz"], 2, "x.npz", files={"x.npz": "not a zip"})
    add("replay-npz-huge-header", ["replay", "x.npz"], 2, "x.npz",
        files={"x.npz": npz_header((1 << 29, 8))})
    for key, shape in HUGE_SHAPES.items():
        add(f"replay-npz-declares-{key}", ["replay", "x.npz"], 2, "x.npz", *NPZ_FRAGMENTS,
            files={"x.npz": npz_header(shape)})
    add("replay-npz-damaged", ["replay", "x.npz"], 2, "x.npz", "damaged",
        files={"x.npz": npz_damaged()})
    ran = (("run", "--duration", "0.05", "--out", "r"),)  # a saved run to replay
    for key, flags in {"fps-zero": ("--fps", "0"), "fps-huge": ("--fps", "1e9"),
                       "speed-zero": ("--speed", "0"), "speed-nan": ("--speed", "nan"),
                       "paused-negative": ("--html", "p.html", "--paused-at", "-1")}.items():
        name = flags[-2 if key[0] == "p" else 0]
        add(f"replay-{key}", ["replay", "r", *flags], 2, name[2:].replace("-", "_"), fast=False,
            setup=ran)
    add("replay-live-ctrl-c", ["replay", "r"], 130, "interrupted", fast=False, setup=ran,
        interrupt=20.0)

    # -- identify
    log_csv = "t,q_1,tau_1\n0,0,0\n0.1,0.1,0.2\n"
    add("identify-out-missing", ["identify", "--robot", "ur5", "--design"], 2, "--out")
    add("identify-log-missing", ["identify", "--robot", "ur5", "--log", "none.csv", "--out",
                                 "o"], 2, "none.csv")
    add("identify-no-log", ["identify", "--robot", "ur5", "--out", "o"], 2, "--log")
    add("identify-csv-columns", ["identify", "--robot", "ur5", "--log", "l.csv", "--out", "o"],
        2, "l.csv", files={"l.csv": log_csv})
    add("identify-csv-ragged", ["identify", "--robot", "ur5", "--log", "l.csv", "--out", "o"],
        2, "l.csv", files={"l.csv": "t,q_1\n0,0\n1\n2,3,4\n"})
    add("identify-npz-huge-header", ["identify", "--robot", "ur5", "--log", "l.npz", "--out",
                                     "o"], 2, "l.npz", files={"l.npz": npz_header((1 << 29, 8))})
    log_args = ["identify", "--robot", "ur5", "--out", "o", "--log"]
    for key, shape in HUGE_SHAPES.items():
        add(f"identify-npz-declares-{key}", [*log_args, "l.npz"], 2, "l.npz", *NPZ_FRAGMENTS,
            files={"l.npz": npz_header(shape)})
    add("identify-npz-damaged", [*log_args, "l.npz"], 2, "l.npz", "damaged",
        files={"l.npz": npz_damaged()})
    add("identify-csv-rows-over", [*log_args, "l.csv"], 2, "l.csv", *CSV_FRAGMENTS,
        files={"l.csv": LONG_CSV})
    for flag, value in (("--cutoff", "0"), ("--cutoff", "nan"), ("--heldout", "1.5"),
                        ("--heldout", "-0.1"), ("--regularisation", "-1"),
                        ("--friction-velocity", "0"), ("--duration", "1e9"), ("--seed", "-1")):
        add(f"identify{flag}-{value}", ["identify", "--robot", "ur5", "--design", flag, value,
                                        "--out", "o"], 2, flag)
    add("identify-out-file", ["identify", "--robot", "ur5", "--design", "--out", "f.txt"], 2,
        "exists", files={"f.txt": "x"})

    # -- cases that simulate first (not in the fast subset)
    short = ["--duration", "0.05", "--out", "r"]
    add("run-ok", ["run", *short], 0, "results", fast=False)
    add("run-out-finished-sweep", ["run", "--duration", "0.05", "--out", "o"], 2, "sweep",
        fast=False, files={"s.toml": SWEEP}, setup=(("sweep", "s.toml", "--out", "o"),))
    add("run-diverges-first-step", ["run", "--initial-velocity", "1000", *short], 3,
        "at t = 0.0000 s", fast=False)  # |v(0)| = 2.4e3 rad/s > the speed bound at t = 0
    add("run-out-holds-results", ["run", *short], 2, "--overwrite", fast=False,
        setup=(("run", *short),))
    add("replay-speed-tiny", ["replay", "r", "--html", "p.html", "--speed", "1e-6"], 2,
        "--speed", fast=False, setup=(("run", *short),))  # (1.5 million frames for 0.05 s)
    add("replay-robot-toml-path", ["replay", "r", "--html", "p.html"], 0, "p.html", fast=False,
        files={"arm.toml": ROBOT_TOML, "arm.urdf": arm()},
        setup=(("run", "--robot", "arm.toml", *short),))
    add("replay-log-long-t", ["replay", "x.npz", "--html", "p.html"], 2, "frames", fast=False,
        files={"x.npz": "placeholder"}, setup=(("run", *short),))
    add("sweep-out-twice", ["sweep", "s.toml", "--out", "o"], 2, "--overwrite", fast=False,
        files={"s.toml": SWEEP}, setup=(("sweep", "s.toml", "--out", "o"),))
    add("sweep-workers-huge", ["sweep", "s.toml", "--workers", "1000000", "--out", "o"], 0,
        "workers", fast=False, files={"s.toml": SWEEP})
    add("attitude-ok", ["attitude", "--duration", "0.05", "--out", "a", "--no-plot"], 0,
        "results", fast=False)
    add("compare-ok-html", ["compare", "--duration", "0.05", "--out", "c", "--html"], 0,
        "replay.html", fast=False)
    return cases


CASES = _cases()


# ---------------------------------------------------------------------------- running


def _write_files(folder: Path, files: dict[str, str | bytes]) -> None:
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _subprocess(argv, folder: Path, timeout: float, interrupt: float = 0.0
                ) -> tuple[int, str, str]:
    path = [os.path.abspath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1",  # (cwd is the case's)
           "PYTHONPATH": os.pathsep.join(path)}
    with subprocess.Popen([sys.executable, "-m", "manitrack.cli", *argv], cwd=folder, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=_limit_memory, stdin=subprocess.DEVNULL) as proc:
        try:
            if interrupt:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(interrupt)
                proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            return -1, "", f"timed out after {timeout:.0f} s"
    return proc.returncode, out, err


def _in_process(argv, folder: Path, timeout: float) -> tuple[int, str, str]:
    from manitrack.cli import main

    out, err = io.StringIO(), io.StringIO()
    previous = os.getcwd()

    def on_alarm(signum, frame):
        raise TimeoutError(f"timed out after {timeout:.0f} s")

    handler = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(int(timeout))
    try:
        os.chdir(folder)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(list(argv))
            except SystemExit as exc:  # argparse
                rc = exc.code if isinstance(exc.code, int) else 1
    except Exception:  # a traceback is a failure of the case, not of the script
        import traceback

        rc = -1
        err.write(traceback.format_exc())
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, handler)
        os.chdir(previous)
    return rc, out.getvalue(), err.getvalue()


def run_case(case: Case, scratch: Path, in_process: bool = False) -> tuple[bool, str]:
    """Run one case in its own folder under ``scratch``; (passed, reason)."""
    folder = scratch / case.name
    folder.mkdir(parents=True)
    _write_files(folder, case.files)
    timeout = FAST_TIMEOUT if case.fast else SLOW_TIMEOUT
    run = _in_process if in_process else _subprocess
    for argv in case.setup:
        rc, out, err = run(argv, folder, timeout)
        if rc != 0:
            output = out + err
            return False, f"setup {' '.join(argv)} ended with {rc}: {output.strip()[-300:]}"
    if case.name == "replay-log-long-t":  # the saved log, its time axis stretched to 1e9 s
        _stretch_log(folder)
    if case.interrupt and in_process:
        raise ValueError(f"{case.name} sends SIGINT: it runs in a subprocess only")
    rc, out, err = (run(case.argv, folder, timeout) if in_process else
                    _subprocess(case.argv, folder, timeout, case.interrupt))
    output = out + err
    text = output.lower()
    missing = [f for f in case.fragments if f.lower() not in text]
    if rc != case.rc:
        return False, f"exit {rc}, expected {case.rc}: {output.strip()[-400:]}"
    if "traceback (most recent call last)" in text:
        return False, f"traceback: {output.strip()[-400:]}"
    if str(scratch.resolve()) in out or str(scratch) in out:  # summaries, tables, JSON
        return False, f"absolute path in stdout: {out.strip()[-300:]}"
    if missing:
        return False, f"missing {missing}: {output.strip()[-400:]}"
    return True, output.strip().splitlines()[-1][:100] if output.strip() else ""


def _stretch_log(folder: Path) -> None:
    import numpy as np

    log = next((folder / "r").glob("*.npz"))
    with np.load(log) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["t"] = np.linspace(0.0, 1e9, arrays["t"].size)
    np.savez(folder / "x.npz", **arrays)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="only the cases refused before work")
    parser.add_argument("--slow", action="store_true", help="only the cases that simulate first")
    parser.add_argument("--in-process", action="store_true",
                        help="call manitrack.cli.main in this process (no memory bound)")
    parser.add_argument("-k", default="", help="only the cases whose name holds this")
    parser.add_argument("--list", action="store_true", help="list the cases and stop")
    args = parser.parse_args(argv)
    selected = [c for c in CASES if (c.fast or not args.fast) and (not c.fast or not args.slow)
                and args.k in c.name
                and not (c.interrupt and args.in_process)]  # (SIGINT: subprocess only)
    if args.list:
        for case in selected:
            print(f"{case.name}: manitrack {' '.join(case.argv)} -> {case.rc}")
        return 0
    failed = []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="manitrack-fuzz-") as scratch:
        for case in selected:
            tic = time.perf_counter()
            passed, reason = run_case(case, Path(scratch), args.in_process)
            status = "ok  " if passed else "FAIL"
            reason = re.sub(r"\s+", " ", reason)[:200]
            print(f"{status} {case.name} ({time.perf_counter() - tic:.1f} s): {reason}", flush=True)
            if not passed:
                failed.append(case.name)
    print(f"{len(selected) - len(failed)} of {len(selected)} cases passed "
          f"in {time.perf_counter() - start:.0f} s" + (f"; failed: {', '.join(failed)}"
                                                        if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
