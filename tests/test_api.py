"""The public surface of SPEC.md section 6."""

from __future__ import annotations

import subprocess
import sys

import vishard7_qp as v7


def test_star_import_exports_exactly_all():
    namespace: dict = {}
    exec("from vishard7_qp import *", namespace)
    for name in v7.__all__:
        assert name in namespace, name
    assert set(v7.__all__) <= set(dir(v7))


def test_packaged_urdf_is_found():
    path = v7.vishard7.urdf_path()
    assert path.is_file() and path.name == "vishard7.urdf"


def test_spec_quick_start():
    robot = v7.Vishard7()
    config = v7.Config()
    resolver = v7.make_resolver(robot, config)
    q = robot.posture_from_handle((0.3, 0.0), -1.5)
    out = resolver.step(q, [0.01, 0, 0, 0, 0, 0.1])
    assert out.qdot.shape == (7,)
    assert out.task_residual < 1e-9


def test_python_dash_m_runs():
    proc = subprocess.run([sys.executable, "-m", "vishard7_qp", "scenarios"], capture_output=True, text=True,
                          check=True)
    assert "man_machine_yaw" in proc.stdout and "machine_machine_translation" in proc.stdout
