"""The public surface of SPEC.md section 6."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import vishard7_qp as v7


def test_the_public_face_is_classes_and_functions_only():
    """__all__ names what a user builds, resolves and runs with: no module, no compiled
    dispatcher, nothing private; each name resolves."""
    import inspect
    import types

    for name in v7.__all__:
        obj = getattr(v7, name)
        assert not isinstance(obj, types.ModuleType), name
        assert inspect.isclass(obj) or inspect.isfunction(obj), (name, type(obj))
        assert not name.startswith("_"), name
    assert {"StepResult", "Status", "make_resolver", "build_arm", "CoalDistancePair"} <= set(v7.__all__)


def test_a_step_result_is_frozen_typed_and_comparable():
    import dataclasses

    robot = v7.Vishard7()
    resolver = v7.make_resolver(robot, v7.Config())
    q = robot.posture_from_handle((0.30, 0.0), -1.5)
    twist = np.array([0.0, 0.05, 0.0, 0.0, 0.0, -0.3])
    first = resolver.step(q, twist)
    assert not hasattr(first, "__dict__")  # slotted
    for name in ("qdot", "status", "task_residual", "_lazy", "anything"):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(first, name, np.zeros(7))
    with pytest.raises(dataclasses.FrozenInstanceError):
        del first.qdot
    assert first.status is v7.Status.SOLVED and first.detail.startswith("solved")
    assert first.qdot_change is None and first.gave_way == ()  # a first step: no previous q̇
    resolver.reset()
    again = resolver.step(q, twist)
    assert again == first and again is not first
    later = resolver.step(q, twist)
    assert later.qdot_change is not None and later != first
    gp = v7.make_resolver(robot, v7.Config(), kind="gp").step(q, twist)
    assert gp.solve_time_s is None and gp.constraint_violation is None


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


def test_readme_snippet_runs_as_written():
    """The README's first Python block, executed as a user would paste it."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["result"].summary["ticks"] == 4000
    assert namespace["out"].qdot.shape == (7,)


def test_arms_page_snippet_runs_as_written():
    """docs/arms.md's Panda example, executed as a user would paste it: the compiled
    closed-form pairs, a moving sphere through ``obstacles=``, a run that keeps d_s."""
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parent.parent / "docs" / "arms.md").read_text()
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "arms.md", "exec"), namespace)
    assert namespace["resolver"]._features.primitive is not None
    assert namespace["result"].summary["ticks"] == 4000
    assert namespace["result"].log["distance"].min() >= v7.Config().damper.safety - 1e-3


def test_docs_refer_only_to_files_in_the_repository():
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    for doc in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        text = doc.read_text()
        assert "../shared" not in text and "SPEC.md" not in text, doc
        for target in re.findall(r"\]\(([^)#]+)\)", text):
            if not target.startswith("http"):
                assert (doc.parent / target).exists(), f"{doc.name} links to missing {target}"


def test_readme_links_every_page_of_the_documentation():
    """The README is the front door: every page of docs/ is linked from it."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    text = (root / "README.md").read_text()
    site_only = {"index", "api"}  # the site's home page and its API reference from the docstrings
    for page in sorted(p.stem for p in (root / "docs").glob("*.md") if p.stem not in site_only):
        assert f"](docs/{page}.md)" in text, page


@pytest.mark.slow
def test_the_built_site_shows_every_image_and_link(tmp_path):
    """mkdocs builds the site (strict: a link to nothing fails) and every relative image
    and link of its pages resolves to a file of the site (the plots of
    benchmarks/results/ are copied in by docs/hooks.py)."""
    import re
    from pathlib import Path
    from urllib.parse import urlparse

    pytest.importorskip("mkdocs")
    root = Path(__file__).resolve().parent.parent
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(site)],
                   cwd=root, check=True, capture_output=True, timeout=300)
    pages = list(site.rglob("index.html"))
    checked = 0
    for page in pages:
        html = page.read_text(encoding="utf-8")
        for ref in re.findall(r'(?:src|href)="([^"#?]+)', html):
            if urlparse(ref).scheme or ref.startswith(("//", "mailto:")):
                continue
            target = (page.parent / ref).resolve()
            assert target.exists() and (target.is_file() or (target / "index.html").is_file()), (page, ref)
            checked += 1
    assert checked > 50 and (site / "repo" / "benchmarks" / "results" / "gains.png").is_file()


@pytest.mark.parametrize("kind", ["qp", "gp"])
def test_step_into_gives_steps_qdot_bit_for_bit(kind):
    """The zero-copy tick: the same q̇ and status as step on a closed loop that relaxes and
    damps (stored sweep case: the stretched arm against a damper), and a bad buffer refused."""
    import cases

    scenario, q0 = cases.load("random_1420_free")
    robot = v7.Vishard7()
    config = v7.Config()
    result = v7.simulate(robot, v7.make_resolver(robot, config, kind=kind), scenario, config=config, q0=q0)
    plain, into = v7.make_resolver(robot, config, kind=kind), v7.make_resolver(robot, config, kind=kind)
    qdot = np.empty(7)
    statuses = set()
    for q, twist in zip(result.log["q"], result.log["twist"]):
        out = plain.step(q, twist)
        status = into.step_into(q, twist, qdot)
        assert status is out.status
        np.testing.assert_array_equal(qdot, out.qdot)
        statuses.add(status)
    assert kind == "gp" or len(statuses) > 1, statuses  # the qp run left the hot path too
    for bad in (np.empty(6), np.empty(7, dtype=np.float32), [0.0] * 7):
        with pytest.raises(v7.InputError, match="qdot"):
            into.step_into(q, twist, bad)
