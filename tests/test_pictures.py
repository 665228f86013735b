"""Pictures: one colour per law in plots and replays, the plots' content, the reference ghost and
the attitude replay's floor, legend and clock. (The framing is checked in a browser:
test_browser.py.)"""

from __future__ import annotations

import numpy as np
import pytest
from test_viz import CONTROLLERS, page_commands, spinning_attitude_rollout, synthetic_rollout

from manitrack.rollout import Rollout
from manitrack.viz import palette
from manitrack.viz.replay import build_replay


@pytest.fixture(scope="module")
def panda_runs(panda):
    runs = {}
    for k, c in enumerate(CONTROLLERS):
        ro = synthetic_rollout(panda, c, spec="panda", lag=0.05 * (k + 1), amp=0.3)
        arrays = dict(ro.arrays)
        n = len(arrays["t"])
        # torques [N m] up to 80 on joints 1-4 (limit 87) and 11 on 5-7 (limit 12)
        arrays["torque"] = (np.sin(0.05 * np.arange(n)[:, None] + np.arange(7))
                            * np.array([80, 80, 80, 80, 11, 11, 11.0]))
        arrays["phi"] = np.exp(-0.05 * np.arange(n))
        meta = dict(ro.meta)
        meta["robot"] = dict(meta["robot"], effort_limit=list(map(float, panda.effort_limit)))
        runs[c] = Rollout(arrays, meta)
    return runs


@pytest.fixture(scope="module")
def figs(panda_runs):
    import matplotlib.pyplot as plt

    from manitrack.report import figures

    out = {name: build() for name, build in figures(panda_runs).items()}
    for fig in out.values():
        fig.canvas.draw()
    yield out
    for fig in out.values():
        plt.close(fig)


def test_each_law_has_one_colour_in_plots_and_replay(figs, panda_runs):
    from matplotlib.colors import to_hex

    want = {c: palette.hex_color(palette.LAW_COLORS[c]) for c in CONTROLLERS}
    for name in ("joint_error.png", "phi.png", "ee_error.png"):
        ax = figs[name].axes[0]
        got = {line.get_label(): to_hex(line.get_color()) for line in ax.get_lines()}
        assert got == want, name
    scene = build_replay(list(panda_runs.values()))
    assert list(scene.colors) == [palette.LAW_COLORS[c] for c in CONTROLLERS]
    assert palette.LAW_COLORS["augmented-pd"] == 0x1F77B4  # blue, in the plots and the replay


def test_labels_that_are_not_laws_get_distinct_colours():
    colors = palette.colors_for(["computed-torque", "my run", "another run"])
    assert colors[0] == palette.LAW_COLORS["computed-torque"]
    assert len(set(colors)) == 3 and not set(colors[1:]) & set(palette.LAW_COLORS.values())


def test_legends_cover_no_curve(figs):
    for name, fig in figs.items():
        renderer = fig.canvas.get_renderer()
        legends = [a.get_legend() for a in fig.axes if a.get_legend()] + fig.legends
        assert legends, name
        for leg in legends:
            box = leg.get_window_extent(renderer)
            for ax in fig.axes:
                if ax.axison:
                    assert not box.overlaps(ax.get_window_extent(renderer)), name


def test_axis_labels_are_words(figs):
    assert figs["joint_error.png"].axes[0].get_ylabel() == "joint error |q - r| [rad]"
    for fig in figs.values():
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert "(-)" not in label
            if ax.get_xlabel():
                assert ax.get_xlabel() == "time t [s]"


def test_per_joint_error_plot_has_every_joint(figs, panda):
    axes = [a for a in figs["joint_error_per_joint.png"].axes if a.axison]
    assert [a.get_title() for a in axes] == list(panda.joint_names)
    for ax in axes:
        assert len(ax.get_lines()) == len(CONTROLLERS)
        assert ax.get_yscale() == "log"


def test_torque_plot_draws_each_joints_own_limit(figs, panda):
    axes = [a for a in figs["torque.png"].axes if a.axison]
    assert [a.get_title() for a in axes] == list(panda.joint_names)  # a panel per joint
    for ax, lim in zip(axes, panda.effort_limit, strict=True):
        flat = {round(float(line.get_ydata()[0]), 6) for line in ax.get_lines()
                if line.get_color() == "k"}
        # joint 4's 87 N m and joint 5's 12 N m: each panel its own joint's, and only it
        assert flat == {round(lim, 6), round(-lim, 6)}
        assert len(ax.get_lines()) == len(CONTROLLERS) + 2


def test_decimated_lines_keep_every_extremum():
    from manitrack.report import COLUMNS, decimate

    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 5.0, 5001)
    y = np.sin(7 * t) + 0.1 * rng.standard_normal(len(t))
    y[1234], y[4321] = 9.0, -9.0  # one-sample spikes
    td, yd = decimate(t, y)
    assert len(yd) <= 2 * COLUMNS + 2 and np.all(np.diff(td) > 0)
    assert yd.max() == 9.0 and yd.min() == -9.0 and td[0] == 0.0 and td[-1] == 5.0
    # every run of consecutive samples keeps its own extrema: the envelope is exact
    size = -(-len(y) // COLUMNS)
    for k in range(0, len(y), size):
        seg = (td >= t[k]) & (td <= t[min(k + size, len(t)) - 1])
        assert yd[seg].max() == y[k:k + size].max() and yd[seg].min() == y[k:k + size].min()
    short = np.arange(10.0)
    assert decimate(short, short)[1].tolist() == short.tolist()


def test_reference_ghost_is_glass_not_a_law_colour(panda_runs):
    commands = build_replay(list(panda_runs.values())).commands
    robots = next(c for c in commands if c["type"] == "set_object"
                  and c["path"].endswith("/robots"))["object"]
    materials = {m["uuid"]: m for m in robots["materials"]}
    ghosts = [materials[m["material"]] for g in robots["object"]["children"]
              for m in g["children"] if "_ghost_" in m["name"]]
    solids = [materials[m["material"]] for g in robots["object"]["children"]
              for m in g["children"] if "_robot_" in m["name"]]
    assert ghosts and solids
    for g in ghosts:
        assert g["color"] == palette.GHOST and g["transparent"] and g["opacity"] <= 0.35
    for s in solids:
        assert s["color"] in palette.LAW_COLORS.values() and not s.get("transparent", False)
        # far from the ghost's near-white in RGB
        dist = np.linalg.norm(np.array([s["color"] >> 16, (s["color"] >> 8) & 255,
                                        s["color"] & 255]) - [0xF5, 0xF5, 0xF5])
        assert dist > 150


def test_attitude_replay_stands_above_a_floor_with_legend_and_clock(tmp_path):
    from manitrack.viz.replay import write_html

    page = write_html(spinning_attitude_rollout(1.0, [0.4, 0.2, 0.1]),
                      tmp_path / "att.html").read_text()
    assert 'id="manitrack-legend"' in page and "manitrack-time" in page  # legend, clock
    assert f"#{palette.LAW_COLORS['augmented-pd']:06x}" in page  # the law's colour
    commands = page_commands(page)
    floor = next(c for c in commands if c["type"] == "set_object"
                 and c["path"].endswith("/floor"))
    grid = floor["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    z_floor = np.frombuffer(grid.data, "<f4").reshape(-1, 3)[:, 2]  # the grid's vertices
    assert np.all(z_floor < -1.3)  # [m] below the longest triad (1.3 m) turning about the origin
    hidden = {c["path"] for c in commands if c["type"] == "set_property"
              and c["property"] == "visible" and c["value"] is False}
    assert {"/Grid", "/Axes"} <= hidden  # meshcat's floor through the body is gone
