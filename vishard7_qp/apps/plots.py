"""Plots a reader can hold against the paper's figures (matplotlib, Agg backend).

* :func:`plot_yaw_split` — heading θ of link 4, joint 6 and θ + q6 (paper Fig. 12).
* :func:`plot_criteria` — criteria contributions, C weights, distances (Figs. 15-18).
* :func:`plot_top_view` — column, arm links and operator arm from above (Figs. 13, 14, 19).
* :func:`plot_distances` — every resolver's distance over time in one scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from ..simulation import SimulationResult  # noqa: E402

__all__ = ["plot_yaw_split", "plot_criteria", "plot_top_view", "plot_distances", "label", "redundant_velocity"]


def label(result: SimulationResult) -> str:
    """"gp", "gp-sa" or "qp (solver)"."""
    return result.resolver if result.solver == "none" else f"{result.resolver} ({result.solver})"


def plot_yaw_split(results: Sequence[SimulationResult], path: str | Path) -> None:
    """θ = q2 + q3 + q4, q6 − π/2 and their sum over time, one panel per result (Fig. 12)."""
    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.4), sharey=True, squeeze=False)
    for ax, res in zip(axes[0], results):
        q = res.log["q"]
        t = res.log["t"]
        theta = np.degrees(q[:, 1] + q[:, 2] + q[:, 3] - (q[0, 1] + q[0, 2] + q[0, 3]))
        q6 = np.degrees(q[:, 5] - q[0, 5])
        ax.plot(t, theta, label="θ (link 4)")
        ax.plot(t, q6, label="q6")
        ax.plot(t, theta + q6, "k--", label="θ + q6")
        ax.set_title(label(res))
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("change of yaw elements [deg]")
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.suptitle(f"{results[0].scenario}: who carries the yaw")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_criteria(result: SimulationResult, path: str | Path, dist_min: float = 0.05,
                  dist_max: float = 0.15, robot=None) -> None:
    """Criteria contributions to q̇₀ [deg/s], C weights, distances and the redundant
    joint velocity over time (``robot``: the run's, for J; default VISHARD7)."""
    lg = result.log
    t = lg["t"]
    fig, axes = plt.subplots(4, 1, figsize=(8.6, 9.6), sharex=True, layout="constrained")
    ax = axes[0]
    ax.plot(t, np.degrees(lg["sa_term"][:, 5]), label="k_SA C_SA ∇H_SA (q6)")
    for j in (1, 2, 3):
        ax.plot(t, np.degrees(lg["ca_term"][:, j]), label=f"k_CA Σ C_CA H_CA (q{j + 1})")
    ax.set_ylabel("side criteria [deg/s]")
    ax = axes[1]
    for i, name in enumerate(result.pair_names):
        ax.plot(t, lg["c_ca"][:, i], label=f"C_CA {name}")
    ax.plot(t, lg["c_sa"], "k", label="C_SA")
    ax.set_ylabel("weights")
    ax.set_ylim(-0.05, 1.05)
    ax = axes[2]
    for i, name in enumerate(result.pair_names):
        ax.plot(t, lg["distance"][:, i], label=f"d {name}")
    ax.axhline(dist_min, color="r", ls=":", label="d_m")
    ax.axhline(dist_max, color="g", ls=":", label="d_M")
    ax.set_ylabel("distance [m]")
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(lg["distance"])) - 0.01))  # penetration shows below 0
    ax = axes[3]  # the paper's Figs. 17-18: the null-space share of q̇
    redundant = redundant_velocity(result, robot)
    for j in (1, 2, 3, 5):
        ax.plot(t, np.degrees(redundant[:, j]), label=f"q{j + 1}")
    ax.set_ylabel("redundant joint vel.\n(I − J⁺J) q̇ [deg/s]")
    ax.set_xlabel("t [s]")
    for a in axes:  # legends beside the panels, never over the curves
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(f"{result.scenario}: {label(result)}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def redundant_velocity(result: SimulationResult, robot=None) -> np.ndarray:
    """(I − J⁺J) q̇ per tick [rad/s or m/s] (T, nv): the part of q̇ that does not move
    the handle, the paper's "redundant joint velocity" (Figs. 17-18); J of ``robot``
    (default VISHARD7) at each logged q."""
    if robot is None:
        from ..vishard7.model import Vishard7

        robot = Vishard7()
    out = np.empty_like(result.log["qdot"])
    for k, (q, qd) in enumerate(zip(result.log["q"], result.log["qdot"])):
        jac = robot.jacobian_at(q)
        out[k] = qd - np.linalg.pinv(jac) @ (jac @ qd)
    return out


def _arm_points(robot, q: np.ndarray) -> np.ndarray:
    """Planar points: column axis, joints 2..4, link-4 end (handle)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    names = ("q2", "q3", "q4", "link4_end")
    return np.array([data.oMf[robot.model.getFrameId(n)].translation[:2] for n in names])


def plot_top_view(results: Sequence[SimulationResult], robot, path: str | Path, instants: int = 6) -> None:
    """Top view at several instants: column, links 2-4, operator arm and P_h."""
    # width: the panels and, beside them, the legend (2 in), so neither the title nor the
    # legend is clipped or drawn over the data with a single panel
    fig, axes = plt.subplots(1, len(results), figsize=(4.4 * len(results) + 2.0, 5.1), squeeze=False,
                             layout="constrained")
    geom = robot.geometry
    for ax, res in zip(axes[0], results):
        q_log = res.log["q"]
        idx = np.linspace(0, len(q_log) - 1, instants).astype(int)
        colors = plt.cm.viridis(np.linspace(0, 1, instants))
        ax.add_patch(plt.Rectangle((-0.04, -0.04), 0.08, 0.08, color="0.4", label="column (q1 axis)"))
        shoulders = res.log.get("shoulder")
        if shoulders is None or not np.isfinite(shoulders).all():
            shoulders = np.tile(np.asarray(geom.shoulder, dtype=float), (len(q_log), 1))
        for k, c in zip(idx, colors):
            pts = _arm_points(robot, q_log[k])
            ax.plot(pts[:3, 0], pts[:3, 1], "-", color=c, lw=1, alpha=0.5)  # links 2-3
            ax.plot(pts[2:, 0], pts[2:, 1], "-", color=c, lw=3, label=f"t={res.log['t'][k]:.1f}s")
            hand, sh = pts[3], shoulders[k]
            ax.plot([hand[0], sh[0]], [hand[1], sh[1]], ":", color=c, lw=1)
        if np.ptp(shoulders, axis=0).max() > 0.0:  # the operator moved: the shoulder's path
            ax.plot(shoulders[:, 0], shoulders[:, 1], "k-", lw=1)
            ax.plot(*shoulders[-1], "ks", ms=8, mfc="none", label="shoulder (end)")
        ax.plot(*shoulders[0], "ks", ms=8, label="operator's shoulder")
        ax.set_aspect("equal")
        ax.set_xlim(-0.5, 0.8)
        ax.set_ylim(-0.65, 0.65)
        ax.set_title(label(res), fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m] (towards operator)")
    axes[0][0].set_ylabel("y [m]")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=7)  # beside the panels, never over the data
    fig.suptitle(f"{results[0].scenario}: top view\nthick: link 4, thin: links 2-3,\n"
                 "dotted: operator arm (hand to shoulder)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _same_curves(results: Sequence[SimulationResult], pair: str, tol: float = 1e-6) -> list[list[SimulationResult]]:
    """Results grouped by identical distance curves (within ``tol`` m): the QP's
    backends give one motion, drawn once with every backend named."""
    groups: list[list[SimulationResult]] = []
    for res in results:
        d = res.log["distance"][:, res.pair_names.index(pair)]
        for g in groups:
            ref = g[0].log["distance"][:, g[0].pair_names.index(pair)]
            if g[0].resolver == res.resolver and ref.shape == d.shape and np.nanmax(np.abs(ref - d)) <= tol:
                g.append(res)
                break
        else:
            groups.append([res])
    return groups


def plot_distances(results: Sequence[SimulationResult], pair: str, path: str | Path,
                   dist_min: float = 0.05, safety: float = 0.05, dist_max: float | None = None) -> None:
    """The distance of ``pair`` over time for every result of one scenario (runs with
    the same curve drawn once, with every backend in its label)."""
    fig, ax = plt.subplots(figsize=(8.6, 3.6), layout="constrained")
    for group in _same_curves(results, pair):
        res = group[0]
        i = res.pair_names.index(pair)
        name = label(res) if len(group) == 1 else f"{res.resolver} ({', '.join(r.solver for r in group)})"
        ax.plot(res.log["t"], res.log["distance"][:, i], label=name)
    ax.axhline(dist_min, color="r", ls=":", label="d_m")
    if dist_max is not None:
        ax.axhline(dist_max, color="g", ls=":", label="d_M")
    if safety != dist_min:
        ax.axhline(safety, color="m", ls=":", label="d_s")
    lowest = min(float(np.nanmin(r.log["distance"][:, r.pair_names.index(pair)])) for r in results)
    ax.set_ylim(bottom=min(0.0, lowest - 0.01))  # a penetration (clearance model) shows below 0
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"distance {pair} [m]")
    ax.set_title(results[0].scenario)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the data
    fig.savefig(path, dpi=110)
    plt.close(fig)
