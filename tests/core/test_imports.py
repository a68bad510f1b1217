# SPDX-License-Identifier: GPL-3.0-or-later
"""The house the imports draw: no loop inside the package, and the core imports nothing above it.

Read from the source (every import statement, a function's own included), so that an import made only
when a function runs counts as much as one at the top of a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "blender_viewsel"


def module_files(package: Path) -> dict[str, Path]:
    """Dotted name -> file of every module of ``package`` (a package is its ``__init__``)."""
    files = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(package.parent).with_suffix("").parts
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


def imported(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package's modules that ``name`` imports: ``from . import x`` names module ``x`` where there is one."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                here = here[: len(here) - node.level + 1]
                base = ".".join(here + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target not in modules and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in modules and target != name:
                out.add(target)
    return out


def import_graph(package: Path) -> dict[str, set[str]]:
    modules = module_files(package)
    return {name: imported(name, path, modules) for name, path in modules.items()}


def loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each loop as a path of modules that comes back to its first (one per strongly connected group)."""
    order, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(start: str) -> None:  # Tarjan's algorithm, iterative: no recursion limit to meet
        work = [(start, iter(sorted(graph[start])))]
        order[start] = low[start] = len(order)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, targets = work[-1]
            for target in targets:
                if target not in order:
                    order[target] = low[target] = len(order)
                    stack.append(target)
                    on_stack.add(target)
                    work.append((target, iter(sorted(graph[target]))))
                    break
                if target in on_stack:
                    low[node] = min(low[node], order[target])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == order[node]:
                    group = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        group.add(member)
                        if member == node:
                            break
                    if len(group) > 1:
                        found.append(_loop_through(graph, group))

    for node in sorted(graph):
        if node not in order:
            visit(node)
    return found


def _loop_through(graph: dict[str, set[str]], group: set[str]) -> list[str]:
    """A shortest path from the group's first module back to itself, inside the group."""
    first = min(group)
    paths = {first: [first]}
    frontier = [first]
    while frontier:
        following = []
        for node in frontier:
            for target in sorted(graph[node] & group):
                if target == first:
                    return paths[node] + [first]
                if target not in paths:
                    paths[target] = paths[node] + [target]
                    following.append(target)
        frontier = following
    raise AssertionError(f"no loop in {sorted(group)}")


def room(module: str) -> str:
    """The package's room a module is in: ``core``, ``gpu``, ``runs``, ``scene``, ``ops``, ``ui`` or the module."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_the_package_has_no_import_loop():
    found = loops(import_graph(PACKAGE))
    assert found == [], "import loops: " + "; ".join(" -> ".join(loop) for loop in found)


def test_the_core_imports_no_backend_and_nothing_above_it():
    """The core owns its contracts (``core.backend``): it never reaches up to the backends, the runs or the scene."""
    graph = import_graph(PACKAGE)
    upward = [f"{a} -> {b}" for a in sorted(graph) if room(a) == "core" for b in sorted(graph[a]) if room(b) != "core"]
    assert upward == []
    assert "blender_viewsel.core.backend" in graph["blender_viewsel.gpu.numpy_backend"]  # the graph sees imports


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


def test_a_loop_made_by_an_import_inside_a_function_is_found(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "core/__init__.py": "",
        "core/a.py": "from . import b\n",
        "core/b.py": "def later():\n    from .c import thing\n",
        "core/c.py": "from ..core.a import x\nfrom .. import gpu\n",
        "gpu/__init__.py": "import pkg.core.b\n",
    })  # fmt: skip
    graph = import_graph(root)
    assert graph["pkg.core.c"] == {"pkg.core.a", "pkg.gpu"} and graph["pkg.gpu"] == {"pkg.core.b"}
    assert loops(graph) == [["pkg.core.a", "pkg.core.b", "pkg.core.c", "pkg.core.a"]]


@pytest.mark.parametrize("text", ["from ..gpu import select_backend\n", "import pkg.gpu.numpy_backend as n\n"])
def test_an_upward_import_of_the_core_is_seen(tmp_path, text):
    root = _package(tmp_path, {"__init__.py": "", "core/__init__.py": "", "core/a.py": text,
                               "gpu/__init__.py": "", "gpu/numpy_backend.py": ""})  # fmt: skip
    assert {room(m) for m in import_graph(root)["pkg.core.a"]} == {"gpu"}
