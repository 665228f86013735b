"""Summary keys and the ``parameters.png`` plot of the adaptive law's estimates (legends right
of the axes).

Consumes only finished rollouts (``theta_hat``, ``projection_active`` and the controller's
description in the metadata), so a saved run can be re-reported.
"""

from __future__ import annotations

import numpy as np


def _true_payload(rollout) -> float | None:
    """The plant's payload mass [kg] when the experiment says it (a point mass at the EE)."""
    payload = (rollout.meta.get("experiment") or {}).get("payload")
    return None if payload is None else float(payload)


def adaptive_summary(rollout) -> dict:
    """Summary keys of one adaptive run (empty for the other laws).

    ``payload_mass_estimate_kg`` and ``payload_com_estimate_m`` (final values, in the
    adaptation frame) for ``--adapt payload``; ``link_mass_estimates_kg`` for ``--adapt all``;
    and, for both, whether the physical-consistency projection was active and how often.
    """
    if "theta_hat" not in rollout.arrays or len(rollout) == 0:
        return {}
    cfg = rollout.meta.get("controller_config") or {}
    theta = rollout.theta_hat[-1]
    active = rollout.arrays.get("projection_active")
    out: dict = {"adapt": cfg.get("adapt"),
                 "projection_active": None if active is None else bool(active.any()),
                 "projection_active_steps": None if active is None else int(active.sum())}
    if cfg.get("adapt") == "payload":
        m = float(theta[0])
        out["payload_mass_estimate_kg"] = m
        out["payload_com_estimate_m"] = (theta[1:4] / m).tolist() if m > 1e-9 else None
        out["adapt_frame"] = cfg.get("adapt_frame")
        true = _true_payload(rollout)
        if true is not None:
            out["payload_mass_true_kg"] = true
    else:
        names = cfg.get("parameters") or []
        out["link_mass_estimates_kg"] = {names[k].rsplit(".", 1)[0]: float(theta[k])
                                         for k in range(0, min(len(theta), len(names)), 10)}
    return out


def parameter_lines(rollout, name: str) -> dict:
    """The :func:`manitrack.report.decimate`'d lines of ``parameters.png`` of one run (empty
    for the other laws): ``{"parameters": [(panel 0 (mass) or 1 (centre of mass), label,
    line options, t, y), ...]}``, labelled ``name: ...``."""
    if "theta_hat" not in rollout.arrays or len(rollout) == 0:
        return {}
    from manitrack.report import decimate

    t, th = rollout.t, rollout.theta_hat
    if (rollout.meta.get("controller_config") or {}).get("adapt") == "payload":
        m = th[:, 0]
        # c = h / m is meaningless while the mass estimate is still near zero
        ok = np.abs(m) > 0.05 * max(float(np.abs(m).max()), 1e-12)
        c = np.where(ok[:, None], th[:, 1:4] / np.where(ok, m, 1.0)[:, None], np.nan)
        out = [(0, f"{name}: payload mass", {}, m)]
        out += [(1, f"{name}: c_{axis}", {}, 1e3 * c[:, k]) for k, axis in enumerate("xyz")]
    else:
        names = (rollout.meta.get("controller_config") or {}).get("parameters") or []
        out = []
        for k in range(0, th.shape[1], 10):  # each link's m, h (3), I (6)
            label = f"{name}: " + (names[k].rsplit(".", 1)[0] if k < len(names) else str(k // 10))
            m = th[:, k]
            ok = np.abs(m) > 1e-6
            cn = np.where(ok, np.linalg.norm(th[:, k + 1:k + 4], axis=1) / np.where(ok, m, 1.0),
                          np.nan)
            out += [(0, label, {"lw": 0.9}, m), (1, label, {"lw": 0.9}, 1e3 * cn)]
    return {"parameters": [(panel, label, kw, *decimate(t, y)) for panel, label, kw, y in out]}


def parameter_figures(rollouts: dict) -> dict:
    """``{"parameters.png": build}`` of Rollouts or :class:`manitrack.report.PlotRun` objects
    (empty without an adaptive run): the payload mass and centre of mass estimates against time
    (true value dashed when the plant's is known), or each link's mass for ``--adapt all``."""
    from manitrack.report import _fixed, _outside, plot_run, pyplot

    runs = [plot_run(ro, more=lambda r, n=n: parameter_lines(r, n)) for n, ro in rollouts.items()]
    if not (runs := [ro for ro in runs if ro.lines.get("parameters")]):
        return {}

    def build():
        fig, (ax_m, ax_c) = pyplot().subplots(2, 1, figsize=(9, 6), sharex=True)
        for ro in runs:
            cfg = ro.meta.get("controller_config") or {}
            for panel, label, kw, t, y in ro.lines["parameters"]:
                (ax_m, ax_c)[panel].plot(t, y, label=label, **kw)
            if cfg.get("adapt") == "payload":
                true = _true_payload(ro)
                if true is not None:  # a point mass at the frame origin
                    ax_m.axhline(true, ls="--", color="k", lw=1, label=f"true payload {true:g} kg")
                    ax_c.axhline(0.0, ls="--", color="k", lw=1, label="true centre of mass")
                ax_c.set_ylabel(f"payload centre of mass in {cfg.get('adapt_frame')} [mm]")
                continue
            ax_c.set_ylabel("|centre of mass| from the joint [mm]")
        ax_m.set_ylabel("mass estimate [kg]")
        ax_m.set_title("adaptive-pd: estimated inertial parameters", y=1.0)  # no place search
        ax_c.set_xlabel("time t [s]")
        for ax in (ax_m, ax_c):
            ax.grid(True, alpha=0.3)
            _outside(ax, fontsize=7)  # right of the axes: it covers no curve
        _fixed(fig, right=2.9)
        return fig

    return {"parameters.png": build}
