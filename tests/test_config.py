"""Configuration: defaults, TOML, and refusals that name the key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import vishard7_qp as v7
from vishard7_qp.config import reference_toml, write_reference


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_defaults_are_valid_and_documented():
    c = v7.Config()
    assert c.resolver.kind == "qp" and c.resolver.solver == "nullspace"  # the QP by default (SPEC)
    assert c.criteria.dist_min == 0.05 and c.criteria.dist_max == 0.15
    reference = reference_toml()
    for section in dataclasses.fields(v7.Config):
        assert f"[{section.name}]" in reference
        for f in dataclasses.fields(section.default_factory):
            assert f.metadata.get("doc"), f"{section.name}.{f.name} has no meaning in its setting()"
            assert f"\n{f.name} = " in reference, f"{section.name}.{f.name} is not in the reference"


def test_the_configuration_page_is_generated_from_the_fields(tmp_path):
    """docs/configuration.md carries the block reference_toml() writes; after a change to a
    field, regenerate it with write_reference (the page says how)."""
    page = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
    copy = tmp_path / "configuration.md"
    copy.write_text(page.read_text())
    assert not write_reference(copy), "docs/configuration.md is stale: run write_reference on it"
    stale = page.read_text().replace("[damper]", "[damper]\nold_key = 1  # gone", 1)
    copy.write_text(stale)
    assert write_reference(copy) and copy.read_text() == page.read_text()


def test_round_trip_through_dict():
    c = v7.Config().with_overrides(criteria={"k_ca": 5.0}, resolver={"joint_weights": [1, 2, 3, 4, 5, 6, 7]})
    assert v7.Config.from_dict(c.to_dict()) == c


def test_load_spec_example(tmp_path):
    path = write(tmp_path, """
[resolver]
kind = "qp"
solver = "osqp"
joint_weights = [1, 1, 1, 1, 1, 1, 1]
[criteria]
k_sa = -2.0
k_ca = 20
dist_min = 0.05
dist_max = 0.15
escape_radius = 0.15
[damper]
influence = 0.15
safety = 0.05
xi = 0.5
singularity = false
[simulation]
dt = 0.001
pose_gain = 20.0
""")
    c = v7.load_config(path)
    assert c.resolver.kind == "qp" and c.resolver.solver == "osqp"
    assert c.criteria.k_ca == 20.0 and isinstance(c.criteria.k_ca, float)
    assert c.resolver.joint_weights == (1.0,) * 7


@pytest.mark.parametrize("text, key, fragment", [
    ("[criteria]\nk_cb = 1.0\n", "criteria.k_cb", "unknown key"),
    ("[critters]\nk_ca = 1.0\n", "critters", "unknown section"),
    ("[criteria]\nk_ca = 'high'\n", "criteria.k_ca", "expected a number"),
    ("[criteria]\ndist_min = 0.2\n", "criteria.dist_min", "below dist_max"),
    ("[criteria]\nk_ca = -1.0\n", "criteria.k_ca", ">= 0"),
    ("[criteria]\nk_sa = 2.0\n", "criteria.k_sa", "<= 0"),
    ("[damper]\nsafety = 0.2\n", "damper.safety", "below influence"),
    ("[damper]\nxi = 0.0\n", "damper.xi", "> 0"),
    ("[damper]\nsingularity = 1\n", "damper.singularity", "true or false"),
    ("[simulation]\ndt = -0.001\n", "simulation.dt", "> 0"),
    ("[resolver]\nkind = 'rrt'\n", "resolver.kind", "unknown resolver kind"),
    ("[resolver]\njoint_weights = [1, 0, 1, 1, 1, 1, 1]\n", "resolver.joint_weights[1]", "> 0"),
    ("[qp]\nmax_iter = 1.5\n", "qp.max_iter", "integer"),
    ("[damper]\nxi = 200.0\n", "damper.xi", "xi * dt"),
    ("[qp]\nshortcut = true\n", "qp.shortcut", 'resolver.solver = "nullspace"'),
    ("[qp]\nrelaxed_solver = 'simplex'\n", "qp.relaxed_solver", "builtin"),
    ("[qp]\nmax_qdot_jump = 0.01\n", "qp.max_qdot_jump", ">= qp.max_qdot_change"),
    ("[qp]\nmax_qdot_jump = -0.5\n", "qp.max_qdot_jump", "(0: no bound)"),
    ("[qp]\nmax_qdot_jump = inf\n", "qp.max_qdot_jump", "finite"),
])
def test_bad_values_are_refused_with_the_key(tmp_path, text, key, fragment):
    with pytest.raises(v7.ConfigError) as info:
        v7.load_config(write(tmp_path, text))
    assert info.value.key == key
    assert key in str(info.value) and fragment in str(info.value)


def test_unknown_solver_lists_the_available_ones(tmp_path):
    with pytest.raises(v7.UnknownSolverError) as info:
        v7.load_config(write(tmp_path, "[resolver]\nsolver = 'gurobi9000'\n"))
    assert "gurobi9000" in str(info.value)
    assert "proxsuite" in info.value.available and "osqp" in info.value.available
    assert "'osqp'" in str(info.value)


def test_invalid_toml_is_a_config_error(tmp_path):
    with pytest.raises(v7.ConfigError, match="not valid TOML"):
        v7.load_config(write(tmp_path, "[resolver\nkind = 'gp'"))


def test_joint_weights_must_fit_the_robot(robot):
    config = v7.Config().with_overrides(resolver={"joint_weights": [1.0, 2.0]})
    with pytest.raises(v7.ConfigError, match="resolver.joint_weights.*2 entries.*7 joints"):
        v7.make_resolver(robot, config)


def test_unknown_kind_in_make_resolver(robot):
    with pytest.raises(v7.ConfigError, match="resolver.kind"):
        v7.make_resolver(robot, kind="pseudo")
