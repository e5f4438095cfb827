"""The package's structure: no import circle (module-level or inside functions), layers
that import only downwards, and a small top level (docs/design.md draws them)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "vishard7_qp"

#: Each layer and the layers it may import (besides itself and the foundation).
FOUNDATION = {"errors", "config", "robot", "kernels"}
ALLOWED = {
    "kernels": set(),
    "distances": set(),
    "qp": {"distances"},
    "resolvers": {"distances", "qp"},
    "vishard7": {"distances"},
    "scenarios": {"vishard7"},
    "arms": {"distances", "vishard7", "scenarios"},
    "simulation": {"resolvers", "scenarios"},
    "bridge": {"resolvers"},
    "apps": {"distances", "qp", "resolvers", "vishard7", "scenarios", "arms", "simulation", "bridge"},
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Every package module ``name`` imports, at any depth of its code."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:  # "from pkg import submodule" imports the submodule
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in known else target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in known and m != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    return {name: _imports(name, path, known) for name, path in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "vishard7_qp"


def test_no_import_circle_even_through_imports_inside_functions():
    graph = _graph()
    # the package's __init__ gathers the public face: it may import anything, nothing
    # below may import it
    assert not [m for m, deps in graph.items() if "vishard7_qp" in deps], "a module imports the package root"
    cycle = _cycle({m: d - {"vishard7_qp"} for m, d in graph.items()})
    assert cycle is None, " -> ".join(cycle or [])


def test_a_cycle_is_found_when_there_is_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_layers_import_only_downwards():
    wrong = []
    for module, deps in _graph().items():
        layer = _layer(module)
        if layer in ("vishard7_qp", "__main__"):
            continue
        allowed = ALLOWED.get(layer, set()) | FOUNDATION | {layer}
        if layer == "kernels":
            allowed = {"kernels"}
        wrong += [f"{module} -> {d}" for d in deps if _layer(d) not in allowed]
    assert not wrong, wrong


def test_at_most_eight_modules_at_the_top():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 8, top


def test_the_distribution_ships_every_subpackage():
    """pyproject's package list names every folder of the package (an editable install
    would not notice one left out; a wheel would lack it)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    listed = set(tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {_module_name(p) for p in PACKAGE.rglob("__init__.py")}
    assert folders <= listed, sorted(folders - listed)
