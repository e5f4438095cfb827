"""Plot helpers: the paper's redundant joint velocity, and one curve per distinct motion."""

from __future__ import annotations

import dataclasses

import numpy as np

import vishard7_qp as v7
from vishard7_qp.apps import plots


def _run(robot, kind, solver=None):
    scenario = dataclasses.replace(v7.scenarios.get("machine_machine_translation"), duration=0.3)
    return v7.simulate(robot, v7.make_resolver(robot, kind=kind, solver=solver), scenario)


def test_redundant_velocity_is_the_null_space_part_of_qdot(robot):
    res = _run(robot, "qp")
    red = plots.redundant_velocity(res, robot)
    for q, qd, r in zip(res.log["q"][::25], res.log["qdot"][::25], red[::25]):
        jac = robot.jacobian_at(q)
        np.testing.assert_allclose(jac @ r, 0.0, atol=1e-9)  # moves no handle
        np.testing.assert_allclose(jac @ (qd - r), jac @ qd, atol=1e-9)
        assert abs(r @ (qd - r)) < 1e-9  # orthogonal split of q̇
    assert np.abs(red).max() > 1e-3  # the scenario uses its redundancy


def test_identical_curves_are_drawn_once(robot, tmp_path):
    runs = [_run(robot, "gp"), _run(robot, "qp", "nullspace"), _run(robot, "qp", "daqp")]
    groups = plots._same_curves(runs, "machine")
    assert [[r.solver for r in g] for g in groups] == [["none"], ["nullspace", "daqp"]]
    plots.plot_distances(runs, "machine", tmp_path / "d.png", dist_max=0.15)
    assert (tmp_path / "d.png").stat().st_size > 10_000


def _extents(monkeypatch, draw):
    """Draw, keep the figure that would be closed, and return (figure, renderer)."""
    import matplotlib.pyplot as plt

    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    draw()
    fig = kept[-1]
    fig.canvas.draw()
    return fig, fig.canvas.get_renderer()


def test_top_view_title_and_legend_inside_the_figure_and_off_the_data(robot, tmp_path, monkeypatch):
    """One panel (a single run) and three: the title and the legend lie inside the saved
    figure, and the legend covers no panel."""
    res = _run(robot, "qp")
    for runs in ([res], [res, res, res]):
        fig, renderer = _extents(monkeypatch, lambda: plots.plot_top_view(runs, robot, tmp_path / "t.png"))
        page = fig.bbox
        title, legend = fig._suptitle.get_window_extent(renderer), fig.legends[0].get_window_extent(renderer)
        for box in (title, legend):
            assert page.x0 - 1 <= box.x0 and box.x1 <= page.x1 + 1 and page.y0 - 1 <= box.y0 and box.y1 <= page.y1 + 1
        for ax in fig.axes:
            assert not legend.overlaps(ax.get_window_extent(renderer))
            assert not title.overlaps(ax.get_window_extent(renderer))
