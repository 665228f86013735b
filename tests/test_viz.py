"""Replay (manitrack.viz): loading saved runs, the meshcat scene, the HTML file, the live viewer.

Rollouts here are synthetic (a sinusoid for r, the same sinusoid delayed for q) in the format the
runner saves, so these tests pin the replay contract without simulating. The browser test that
renders the HTML is in test_browser.py.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
import warnings

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from manitrack.cli import main as cli_main
from manitrack.errors import ManitrackError, ResultsError
from manitrack.geometry.so3 import exp as exp_so3
from manitrack.model import load_robot
from manitrack.rollout import Rollout, write_json_atomic
from manitrack.viz.replay import ReplayWarning, build_replay, serve, write_html
from manitrack.viz.results import load_runs
from manitrack.viz.scene import path_string
from manitrack.viz.visual import robot_visual

CONTROLLERS = ("augmented-pd", "computed-torque", "pd-gravity")


def synthetic_rollout(robot, controller, *, spec, duration=1.0, dt=0.01, lag=0.05, amp=0.4):
    """A joint run in the runner's format: r(t) a sinusoid about home, q(t) = r(t - lag)."""
    t = np.arange(0.0, duration + dt / 2, dt)
    home = robot.to_angles(robot.q_home)
    phases = np.arange(robot.nv)
    w = 2 * np.pi * 0.5  # [rad/s]
    ang_r = home + amp * np.sin(w * t[:, None] + phases)
    ang_q = home + amp * np.sin(w * (t[:, None] - lag) + phases)
    q = np.array([robot.from_angles(a) for a in ang_q])
    r = np.array([robot.from_angles(a) for a in ang_r])
    zeros = np.zeros((len(t), robot.nv))
    arrays = dict(
        t=t, q=q, qdot=zeros, r=r, r_dot=zeros, r_ddot=zeros, torque=zeros,
        phi=np.zeros(len(t)), e=ang_q - ang_r, edot=zeros, W_total=np.zeros(len(t)),
        ee_pos=robot.ee_positions(q), ee_pos_ref=robot.ee_positions(r),
    )  # fmt: skip
    meta = {
        "kind": "joint", "controller": controller, "label": controller,
        "robot": {"spec": spec, "name": robot.name, "joint_names": list(robot.joint_names),
                  "nq": robot.nq, "nv": robot.nv, "locked_joints": dict(robot.locked_joints),
                  "package_dirs": list(robot.package_dirs)},
        "plant": "mujoco", "dt_control": dt, "diverged": False, "reason": None,
    }  # fmt: skip
    return Rollout(arrays, meta)


def spinning_attitude_rollout(duration: float, axis) -> Rollout:
    """A rigid-body run in the runner's format: R(t) = exp(t axis) at 100 Hz, on its reference."""
    t = np.linspace(0.0, duration, int(round(duration * 100)) + 1)
    R = np.array([exp_so3(np.asarray(axis, dtype=float) * s) for s in t])
    z3 = np.zeros((len(t), 3))
    return Rollout(dict(t=t, q=R, v=z3, r=R, r_dot=z3, r_ddot=z3, torque=z3, e=z3, edot=z3,
                        phi=np.zeros(len(t)), W_total=np.zeros(len(t))),
                   {"kind": "attitude", "label": "augmented-pd"})


def write_results(folder, rollouts, *, summary=True):
    """A results folder as 'manitrack compare' writes it: one .npz per run + summary.json."""
    runs = []
    for ro in rollouts:
        name = f"{ro.meta['controller']}.npz"
        ro.save(folder / name)
        runs.append({"controller": ro.meta["controller"], "file": name})
    if summary:
        write_json_atomic(folder / "summary.json", {"format": "manitrack.results/1", "runs": runs})
    return folder


def page_commands(html_text: str) -> list[dict]:
    """Decode the meshcat commands embedded in a page written by static_page()."""
    match = re.search(r"var commands = (\[.*?\]);", html_text, re.S)
    assert match, "no embedded command list in the page"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(match.group(1))]


def f32(ext) -> np.ndarray:
    return np.frombuffer(ext.data, dtype="<f4")


@pytest.fixture(scope="module")
def ur5_runs(ur5):
    lags = (0.02, 0.05, 0.1)  # [s] a different tracking lag per "controller"
    return [
        synthetic_rollout(ur5, c, spec="ur5", lag=lag)
        for c, lag in zip(CONTROLLERS, lags, strict=True)
    ]


@pytest.fixture(scope="module")
def ur5_folder(tmp_path_factory, ur5_runs):
    return write_results(tmp_path_factory.mktemp("ur5-compare"), ur5_runs)


@pytest.fixture(scope="module")
def ur5_html(tmp_path_factory, ur5_folder):
    path = tmp_path_factory.mktemp("html") / "ur5.html"
    write_html(ur5_folder, path, fps=20, speed=0.5)
    return path


# ---------------------------------------------------------------- loading


def test_folder_is_read_in_summary_order(ur5_folder):
    summary = json.loads((ur5_folder / "summary.json").read_text())
    summary["runs"].reverse()  # not alphabetical: the summary decides
    folder = ur5_folder.parent / "reordered"
    folder.mkdir(exist_ok=True)
    for run in summary["runs"]:
        (folder / run["file"]).write_bytes((ur5_folder / run["file"]).read_bytes())
    write_json_atomic(folder / "summary.json", summary)
    runs = load_runs(folder)
    assert [r.label for r in runs] == list(reversed(CONTROLLERS))


def test_a_refused_run_in_the_summary_has_no_log_to_replay(tmp_path, ur5_runs):
    folder = write_results(tmp_path, ur5_runs[:1])
    summary = json.loads((folder / "summary.json").read_text())
    summary["runs"].append({"label": "refused-pair", "status": "refused", "file": None})
    write_json_atomic(folder / "summary.json", summary)
    assert [r.label for r in load_runs(folder)] == [ur5_runs[0].meta["controller"]]


def test_folder_without_summary_takes_sorted_npz(tmp_path, ur5_runs):
    folder = write_results(tmp_path, ur5_runs[::-1], summary=False)
    assert [r.label for r in load_runs(folder)] == sorted(CONTROLLERS)


def test_single_log_and_rollout_list(ur5_folder, ur5_runs):
    single = load_runs(ur5_folder / "computed-torque.npz")
    assert [r.label for r in single] == ["computed-torque"]
    assert single[0].robot.name == "ur5"
    assert [r.label for r in load_runs(ur5_runs)] == list(CONTROLLERS)


def test_missing_results(tmp_path):
    with pytest.raises(ResultsError, match="no results at .*nope.*manitrack compare"):
        load_runs(tmp_path / "nope")
    with pytest.raises(ResultsError, match="holds no runs"):
        load_runs(tmp_path)


def test_corrupt_log_names_the_file(tmp_path):
    bad = tmp_path / "augmented-pd.npz"
    bad.write_bytes(b"PK\x03\x04 this is not a zip archive")
    with pytest.raises(ResultsError, match="augmented-pd.npz is corrupt"):
        load_runs(tmp_path)


def test_corrupt_or_inconsistent_summary(tmp_path, ur5_runs):
    folder = write_results(tmp_path, ur5_runs[:1])
    (folder / "summary.json").write_text("{not json")
    with pytest.raises(ResultsError, match="summary.json is not valid JSON.*re-run"):
        load_runs(folder)
    write_json_atomic(folder / "summary.json", {"format": "manitrack.results/1",
                                                "runs": [{"file": "gone.npz"}]})
    with pytest.raises(ResultsError, match=r"lists gone.npz, which is not in .*re-run"):
        load_runs(folder)
    write_json_atomic(folder / "summary.json", {"runs": [{"file": "gone.npz"}]})
    with pytest.raises(ResultsError, match=r"has format None, expected 'manitrack.results/1'"):
        load_runs(folder)


def test_joint_count_mismatch_is_explained(ur5_runs, panda):
    ro = ur5_runs[0]
    meta = dict(ro.meta)
    # a UR5 log whose metadata names the Panda (fingers locked as in the registry)
    meta["robot"] = dict(meta["robot"], spec="panda", locked_joints=dict(panda.locked_joints))
    with pytest.raises(ResultsError, match=r"q has shape \(101, 6\).*nq = 7.*--robot SPEC"):
        load_runs([Rollout(ro.arrays, meta)])
    with pytest.raises(ResultsError, match="nq = 7"):
        load_runs(ur5_runs[:1], robot=panda)


def test_joint_name_mismatch(ur5_runs):
    ro = ur5_runs[0]
    meta = dict(ro.meta)
    names = list(meta["robot"]["joint_names"])
    meta["robot"] = dict(meta["robot"], joint_names=names[::-1])
    with pytest.raises(ResultsError, match="are not robot 'ur5''s joints"):
        load_runs([Rollout(ro.arrays, meta)])


def test_log_without_robot_or_of_another_kind(ur5_runs):
    ro = ur5_runs[0]
    no_robot = {k: v for k, v in ro.meta.items() if k != "robot"}
    with pytest.raises(ResultsError, match="does not say which robot.*--robot SPEC"):
        load_runs([Rollout(ro.arrays, no_robot)])
    with pytest.raises(ResultsError, match="'sweep' run; replay shows the cases"):
        load_runs([Rollout(ro.arrays, dict(ro.meta, kind="sweep"))])
    attitude = spinning_attitude_rollout(0.5, [0.3, 0.1, 0.0])
    with pytest.raises(ResultsError, match="several cases"):
        load_runs([ro, attitude])
    with pytest.raises(ResultsError, match="--robot/--urdf: for arm results only"):
        load_runs([attitude], robot=load_robot("ur5"))


def test_bad_rates_fail_before_work(ur5_runs, tmp_path):
    for kwargs, pattern in (({"fps": 0}, "fps must be"), ({"speed": -1}, "speed must be")):
        with pytest.raises(ManitrackError, match=pattern):
            write_html(ur5_runs, tmp_path / "x.html", **kwargs)
    with pytest.raises(ManitrackError, match="outside the runs' time span"):
        write_html(ur5_runs, tmp_path / "x.html", paused_at=5.0)
    with pytest.raises(ManitrackError, match="is a folder"):
        write_html(ur5_runs, tmp_path)
    assert not (tmp_path / "x.html").exists()


# ---------------------------------------------------------------- the scene


def test_urdf_primitives_of_different_sizes_keep_their_own_size(tmp_path):
    """URDF boxes are not meshes: two of them (Pinocchio names both "BOX") are two geometries."""
    inertial = ('<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" '
                'ixz="0" iyz="0"/></inertial>')
    (tmp_path / "boxes.urdf").write_text(
        '<robot name="boxes"><link name="base"><visual><geometry><box size="0.1 0.2 0.3"/>'
        f'</geometry></visual></link><link name="arm">{inertial}<visual><geometry>'
        '<box size="0.5 0.5 0.5"/></geometry></visual></link><joint name="j1" type="revolute">'
        '<parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="10" velocity="1"/></joint></robot>')
    vis = robot_visual(load_robot(tmp_path / "boxes.urdf", ee_frame="arm"))
    assert vis.source == "meshes"
    assert [(p.geometry["width"], p.geometry["depth"]) for p in vis.parts] == [(0.1, 0.3),
                                                                               (0.5, 0.5)]


def test_meshes_are_stored_once_for_a_comparison(ur5_html, ur5):
    commands = page_commands(ur5_html.read_text())
    robots = [
        c for c in commands if c["type"] == "set_object" and c["path"] == path_string("robots")
    ]
    assert len(robots) == 1
    obj = robots[0]["object"]
    vis = robot_visual(ur5)
    assert vis.source == "meshes" and vis.note is None
    mesh_geoms = [g for g in obj["geometries"] if "index" in g.get("data", {})]  # triangles
    # one geometry per UR5 visual (7 DAE files) for 3 robots + 3 ghosts; + 1 marker sphere;
    # + the actual and reference end-effector paths of each run (lines)
    assert len(mesh_geoms) == len(vis.parts) == 7
    assert len(obj["geometries"]) == len(vis.parts) + 1 + 2 * 3
    runs = obj["object"]["children"]
    assert [g["name"] for g in runs] == ["run0", "run1", "run2"]
    for group in runs:
        meshes = [m for m in group["children"] if "_robot_" in m["name"] or "_ghost_" in m["name"]]
        assert len(meshes) == 2 * len(vis.parts)
        assert {m["geometry"] for m in meshes} == {g["uuid"] for g in mesh_geoms}
    # each mesh's vertex buffer occurs exactly once in everything the page sends
    blob = b"".join(umsgpack.packb(c) for c in commands)
    for g in mesh_geoms:
        assert blob.count(g["data"]["attributes"]["position"]["array"].data) == 1


def test_side_by_side_offsets_and_labels(ur5_html, ur5_runs):
    from manitrack.viz.scene import view_axes

    commands = page_commands(ur5_html.read_text())
    groups = next(
        c for c in commands if c["type"] == "set_object" and c["path"] == path_string("robots")
    )["object"]
    offsets = [np.array(g["matrix"]).reshape(4, 4).T[:3, 3] for g in groups["object"]["children"]]
    toward, right, _ = view_axes()
    across = [float(o @ right) for o in offsets]  # side by side across the view ...
    assert across[0] < across[1] < across[2] and abs(across[1]) < 1e-12
    assert abs(across[0] + across[2]) < 1e-12
    assert max(abs(float(o @ toward)) for o in offsets) < 1e-12  # ... all at one depth
    # neighbours stand further apart than any run's end-effector sweep across the view
    sweep = max(np.ptp(np.asarray(ro.arrays["ee_pos"]) @ right) for ro in ur5_runs)
    assert across[1] - across[0] > sweep > 0.1  # [m] the UR5 paths sweep about 0.2 m across
    labels = [c for c in commands if c.get("path", "").startswith(path_string("labels"))]
    texts = [c["object"]["textures"][0]["text"] for c in labels]
    assert texts == list(CONTROLLERS)


def test_animation_tracks_follow_the_log(ur5_html, ur5_runs, ur5):
    commands = page_commands(ur5_html.read_text())
    anim = next(c for c in commands if c["type"] == "set_animation")
    (clip_entry,) = anim["animations"]
    assert clip_entry["path"] == path_string("robots")
    clip = clip_entry["clip"]
    assert clip["fps"] == 20.0
    tracks = {tr["name"]: tr for tr in clip["tracks"]}
    vis = robot_visual(ur5)
    wrist = vis.parts[-1]  # wrist_3: moved by every joint
    node = f"run2_robot_{wrist.name}"
    times = f32(tracks[f"{node}.position"]["times"])
    # speed 0.5, 20 frames/s: frame k shows t = 0.025 k; a 1 s log gives 41 frames
    assert len(times) == 41 and times[-1] == 40
    pos = f32(tracks[f"{node}.position"]["values"]).reshape(-1, 3)
    quat = f32(tracks[f"{node}.quaternion"]["values"]).reshape(-1, 4)
    ghost = f32(tracks[f"run2_ghost_{wrist.name}.position"]["values"]).reshape(-1, 3)
    run = ur5_runs[2]
    data = ur5.pin_model.createData()
    for k in (0, 17, 40):
        i = int(round(0.025 * k / 0.01))  # the logged sample at t = 0.025 k (dt = 0.01 s)
        for qs, got in ((run.q, pos[k]), (run.r, ghost[k])):
            pin.forwardKinematics(ur5.pin_model, data, qs[i])
            expected = (data.oMi[wrist.parent_joint].homogeneous @ wrist.placement)[:3, 3]
            # poses are relative to the run's group (its offset is the group's matrix) and
            # stored as float32: resolution about 1e-7 m at 1 m, so 1e-5 m is loose but exact
            np.testing.assert_allclose(got, expected, atol=1e-5)
        pin.forwardKinematics(ur5.pin_model, data, run.q[i])
        R = data.oMi[wrist.parent_joint].rotation @ wrist.placement[:3, :3]
        x, y, z, w = quat[k].astype(float)
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).matrix(), R, atol=1e-5)
    ee = f32(tracks["run2_ee.position"]["values"]).reshape(-1, 3)
    np.testing.assert_allclose(ee[17], run.ee_pos[int(round(0.025 * 17 / 0.01))], atol=1e-6)


def test_diverged_run_holds_its_last_finite_pose(ur5, ur5_runs):
    ro = ur5_runs[0]
    arrays = {k: np.array(v) for k, v in ro.arrays.items()}
    arrays["q"][60:] = np.nan  # the log of a run that blew up at t = 0.6 s
    diverged = Rollout(arrays, dict(ro.meta, diverged=True, reason="non-finite state"))
    (run,) = load_runs([diverged])
    assert len(run.t) == 60 and "diverged at 0.59 s" in run.label
    scene = build_replay([diverged, ur5_runs[1]], fps=10)
    anim = next(c for c in scene.commands if c["type"] == "set_animation")
    tracks = anim["animations"][0]["clip"]["tracks"]
    assert np.all(np.isfinite(np.concatenate([f32(t["values"]) for t in tracks])))
    assert {len(f32(t["times"])) for t in tracks} == {11}  # both runs span 1 s; 10 frames/s


def test_missing_meshes_fall_back_to_shapes(write_urdf, two_link_urdf, tmp_path):
    urdf = write_urdf(two_link_urdf)  # its <visual> mesh is package://nowhere/link1.dae
    robot = load_robot(str(urdf))
    vis = robot_visual(robot)
    assert vis.source == "simple shapes"
    assert "cannot be loaded" in vis.note and "package directories" in vis.note
    assert {p.parent_joint for p in vis.parts} == {0, 1, 2}
    ro = synthetic_rollout(robot, "computed-torque", spec=str(urdf))
    with pytest.warns(ReplayWarning, match="simple shapes"):
        path = write_html([ro], tmp_path / "two_link.html")
    assert path.stat().st_size < 2_000_000  # viewer script + a few analytic shapes


def test_cli_html_and_errors(ur5_folder, tmp_path, capsys):
    out = tmp_path / "sub" / "replay.html"
    assert cli_main(["replay", str(ur5_folder / "pd-gravity.npz"), "--html", str(out)]) == 0
    assert out.is_file() and f"wrote {out}" in capsys.readouterr().out
    assert cli_main(["replay", str(tmp_path / "missing"), "--html", str(out)]) == 2
    assert "no results at" in capsys.readouterr().err
    assert cli_main(["replay", str(ur5_folder), "--paused-at", "1"]) == 2
    assert "--paused-at applies to --html" in capsys.readouterr().err


# ---------------------------------------------------------------- live viewer


async def _receive_scene(ws_url: str, expected_paths: set[str], timeout: float) -> list[dict]:
    """What a browser receives on connecting: read until every object and the animation came."""
    from tornado.websocket import websocket_connect

    conn = await asyncio.wait_for(websocket_connect(ws_url), timeout)
    messages: list[dict] = []
    try:
        while not (
            expected_paths <= {m["path"] for m in messages if m["type"] == "set_object"}
            and any(m["type"] == "set_animation" for m in messages)
        ):
            raw = await asyncio.wait_for(conn.read_message(), timeout)
            assert raw is not None, "the meshcat server closed the websocket"
            messages.append(umsgpack.unpackb(raw))
    finally:
        conn.close()
    return messages


@pytest.fixture(scope="module")
def live_viewer(ur5_runs):
    """One live viewer (its own loopback server) for the tests of this section; closing it
    must stop the server."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReplayWarning)  # the UR5 meshes must load
        viewer = serve(ur5_runs[:2], fps=10)
    proc = viewer.server  # our loopback server (manitrack.viz.server)
    try:
        yield viewer
    finally:
        viewer.close()
    assert proc.poll() is not None, "close() left the meshcat server running"


def test_live_viewer_serves_the_scene(live_viewer):
    viewer = live_viewer
    assert viewer.url.startswith("http://127.0.0.1:")
    page = urllib.request.urlopen(viewer.url, timeout=10).read().decode()
    assert "MeshCat.Viewer" in page and "main.min.js" in page
    script = urllib.request.urlopen(viewer.url + "main.min.js", timeout=10).read()
    assert len(script) > 500_000  # meshcat's bundled three.js viewer
    ws_url = viewer.url.replace("http://", "ws://").replace("/static/", "/")
    sent = {c["path"] for c in viewer.scene.commands if c["type"] == "set_object"}
    messages = asyncio.run(_receive_scene(ws_url, sent, timeout=20))
    paths = {m["path"] for m in messages if m["type"] == "set_object"}
    assert path_string("robots") in paths
    robots = next(
        m for m in messages if m["type"] == "set_object" and m["path"] == path_string("robots")
    )
    groups = robots["object"]["object"]["children"]
    assert [g["name"] for g in groups] == ["run0", "run1"]
    assert "run1_ee_ref_path" in {m["name"] for m in groups[1]["children"]}  # the path, a line
    kinds = [m["type"] for m in messages]
    anim = messages[kinds.index("set_animation")]
    assert anim["options"]["play"] is True
    # a browser must receive the objects before the animation that moves them
    assert kinds.index("set_object") < kinds.index("set_animation")
    assert messages.index(robots) < kinds.index("set_animation")


# ----------------------------------------------------------------------------- the meshcat server


def _listening_addresses(pid: int) -> list[str]:
    """Local addresses ("0100007F:1B58" = 127.0.0.1:7000) of the TCP sockets ``pid`` listens on."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with contextlib.suppress(OSError):
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.read().splitlines()[1:]:
                cols = line.split()
                if cols[9] in inodes and cols[3] == "0A":  # state 0A: LISTEN
                    out.append(cols[1])
    return out


@pytest.mark.skipif(not os.path.isdir("/proc/net"), reason="reads Linux's /proc/net/tcp")
def test_meshcat_server_listens_on_loopback_only(live_viewer):
    addresses = _listening_addresses(live_viewer.server.pid)
    assert len(addresses) >= 2  # the web page (HTTP + websocket) and ZeroMQ
    # 0100007F is 127.0.0.1 (little-endian hex); meshcat's own server listens on 00000000
    assert all(a.split(":")[0] == "0100007F" for a in addresses), addresses


def test_static_pages_start_no_server(ur5_runs, tmp_path, monkeypatch):
    import meshcat

    from manitrack.viz import server

    def refuse(*args, **kwargs):
        raise AssertionError("a static page started a meshcat server")

    monkeypatch.setattr(server, "start", refuse)
    monkeypatch.setattr(meshcat, "Visualizer", refuse)
    assert write_html(ur5_runs[:1], tmp_path / "replay.html").is_file()
    page = write_html(spinning_attitude_rollout(0.5, [0.3, 0.1, 0.0]), tmp_path / "att.html")
    assert "MeshCat.Viewer" in page.read_text()


def test_meshcat_server_does_not_outlive_sigterm(tmp_path, ur5_runs):
    """``manitrack replay RESULTS`` (live) ended by SIGTERM takes its server with it."""
    folder = tmp_path / "results"
    folder.mkdir()
    ur5_runs[0].save(folder / "run.npz")
    proc = subprocess.Popen([sys.executable, "-m", "manitrack.cli", "replay",
                             str(folder / "run.npz")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 120
        while "open http" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        children = [int(p) for p in open(f"/proc/{proc.pid}/task/{proc.pid}/children")
                    .read().split()]
        assert children, "replay started no server process"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 143
        deadline = time.monotonic() + 10  # the server polls its parent ten times a second
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(c) for c in children), "the meshcat server outlived its command"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_meshcat_server_that_hangs_is_killed_at_the_timeout(tmp_path, monkeypatch):
    """A server that never prints its URLs is refused after ``timeout``, not waited for forever."""
    from manitrack.viz import server

    fake = tmp_path / "python"  # stands in for the interpreter: silent, exits after 3 s
    fake.write_text(f"#!/bin/sh\necho $$ > {tmp_path / 'pid'}\nexec sleep 3\n")
    fake.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(fake))
    started = time.monotonic()
    with pytest.raises(RuntimeError, match=r"printed no URLs within 0.3 s and was killed; run"):
        server.start(timeout=0.3)
    # well under the fake's 3 s: the timer killed it (2 s leaves room for a loaded machine)
    assert time.monotonic() - started < 2.0
    assert not _alive(int((tmp_path / "pid").read_text()))


def test_meshcat_server_that_exits_at_start_is_refused_with_its_stderr(tmp_path, monkeypatch):
    """A server that exits before printing both URLs is refused with the end of its stderr."""
    from manitrack.viz import server

    fake = tmp_path / "python"  # prints one URL and its error, then exits
    fake.write_text("#!/bin/sh\necho zmq_url=tcp://127.0.0.1:1\necho 'port in use' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(fake))
    with pytest.raises(RuntimeError, match="the meshcat server exited at start: port in use"):
        server.start(timeout=30.0)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"  # a zombie has exited
    except OSError:
        return False
