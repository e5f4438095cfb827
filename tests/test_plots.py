"""Plot helpers: the paper's redundant joint velocity, and one curve per distinct motion."""

from __future__ import annotations

import dataclasses

import numpy as np

import vishard7_qp as v7
from vishard7_qp import plots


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
