"""spwrap's import graph has no circle (DEVELOPERS.md "Layout and data flow": a module uses
the ones before it, never one after it).

The graph is read from the source with ``ast``, not by importing: an edge ``a -> b`` for
every ``import b`` / ``from b import x`` in ``a``, never under ``if TYPE_CHECKING:``
(type-only, never run). The registry's ``DEFAULT_PLUGINS`` count as imports of
``spwrap.registry``: it imports them by name when a registry is built.

Two graphs are checked:

- module-level imports only: no circle at all;
- module-level and function-level imports together (a function-level import is still a
  dependency, only a later one): no circle through ``spwrap.registry``. That is the circle
  of a plugin that reaches back for the process-wide registry (the samplers' old global
  lookup of a base sampler). Two function-level circles remain outside it, both facades
  calling down and being called back: ``api.sweep -> sweep -> api.run`` and
  ``evaluation.commands <-> evaluation.grouped``.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

import spwrap
from spwrap.registry import DEFAULT_PLUGINS

SRC = Path(spwrap.__file__).resolve().parent
ROOT = SRC.parent.parent
#: every package whose modules are checked: spwrap and each pack under plugins/
PACKAGES = [SRC, *sorted(p for p in ROOT.glob("plugins/*/src/*") if (p / "__init__.py").is_file())]


def module_names() -> dict[str, Path]:
    """Dotted module name -> its file, for every module of the package."""
    out = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imported(
    module: str, path: Path, modules: dict[str, Path], function_level: bool = True
) -> set[str]:
    """The package's modules that ``module`` imports (see the module docstring), with or
    without the imports inside functions."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: set[str] = set()

    def add(name: str) -> None:
        if name in modules and name != module:
            found.add(name)

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for other in child.orelse:
                    visit_one(other)
                continue
            if not function_level and isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            visit_one(child)

    def visit_one(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            add(base)
            for alias in node.names:  # ``from spwrap import api`` imports a module
                add(f"{base}.{alias.name}")
        visit(node)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return found


def import_graph(function_level: bool = True) -> dict[str, set[str]]:
    """Module -> the package's modules it imports."""
    modules = module_names()
    graph = {m: imported(m, p, modules, function_level) for m, p in modules.items()}
    graph["spwrap.registry"] |= set(DEFAULT_PLUGINS)
    return graph


def circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (``a -> b -> a``), or None."""
    try:
        list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        return list(reversed(exc.args[1]))
    return None


def reaches(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for b in graph[todo.pop()] - seen:
            seen.add(b)
            todo.append(b)
    return seen


def test_the_graph_is_read_from_every_module():
    graph = import_graph()
    assert {"spwrap.samplers", "spwrap.registry", "spwrap.builtin.toy"} <= set(graph)
    assert "spwrap.errors" in graph["spwrap.registry"]  # a module-level import
    assert set(DEFAULT_PLUGINS) <= graph["spwrap.registry"]  # imported by name
    # ``from spwrap.hookspecs import hookimpl`` is an edge to the module; a TYPE_CHECKING
    # import is none (hookspecs names the spec types only for the type checker).
    assert "spwrap.hookspecs" in graph["spwrap.builtin.toy"]
    assert "spwrap.samplers" not in graph["spwrap.hookspecs"]
    # config.load_config builds the default registry: a function-level import only
    assert "spwrap.registry" in graph["spwrap.config"]
    assert "spwrap.registry" not in import_graph(function_level=False)["spwrap.config"]


def test_no_import_circle_at_module_level():
    graph = import_graph(function_level=False)
    found = circle(graph)
    assert found is None, "import circle: " + " -> ".join(found or [])


def test_nothing_the_registry_loads_imports_the_registry_back():
    graph = import_graph(function_level=True)
    back = sorted(m for m in reaches(graph, "spwrap.registry") if "spwrap.registry" in graph[m])
    assert back == [], f"{back} import spwrap.registry, which imports them (DEFAULT_PLUGINS)"


def all_modules() -> dict[str, Path]:
    """Dotted module name -> its file, for every module of spwrap and of every pack."""
    out = {}
    for package in PACKAGES:
        for path in package.rglob("*.py"):
            parts = list(path.relative_to(package.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_imports(
    module: str, path: Path, modules: dict[str, Path], root: Path = ROOT
) -> list[str]:
    """Each place ``module`` takes another module's ``_private`` name: ``from m import _x``,
    ``import m._x`` or ``m._x`` on a module it imported (``from pkg import m``, ``import m``,
    ``import m as y``), as ``file:line: name from module``. Only the packages of
    :data:`PACKAGES` count (a third-party library is not ours to cut)."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[str] = []
    bound: dict[str, str] = {}  # local name -> a module of ours it names
    where = path.relative_to(root).as_posix()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] not in roots(modules):
                    continue
                if any(_private(part) for part in alias.name.split(".")):
                    found.append(f"{where}:{node.lineno}: import {alias.name}")
                if alias.name in modules:
                    bound[alias.asname or alias.name] = alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            if base.split(".")[0] not in roots(modules) or base == module:
                continue
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"{where}:{node.lineno}: {alias.name} from {base}")
                elif f"{base}.{alias.name}" in modules:
                    bound[alias.asname or alias.name] = f"{base}.{alias.name}"
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in bound
            and bound[node.value.id] != module
            and _private(node.attr)
        ):
            found.append(f"{where}:{node.lineno}: {node.attr} from {bound[node.value.id]}")
    return found


def roots(modules: dict[str, Path]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_private_imports_are_found(tmp_path):
    modules = {"spwrap.a": tmp_path / "a.py", "spwrap.b": tmp_path / "b.py", "spwrap": tmp_path}
    src = tmp_path / "b.py"
    src.write_text(
        "from spwrap.a import _x, y\n"
        "from spwrap import a\n"
        "from numpy import _private_of_numpy\n"
        "from __future__ import annotations\n"
        "def f():\n"
        "    return a._z + _own()\n"
    )
    found = private_imports("spwrap.b", src, modules, root=tmp_path)
    assert found == ["b.py:1: _x from spwrap.a", "b.py:6: _z from spwrap.a"]


@pytest.mark.parametrize("package", [p.name for p in PACKAGES])
def test_no_module_imports_another_modules_private_name(package):
    """A name used across modules is an interface: public (and documented), or the code
    that uses it belongs with it (DEVELOPERS.md, "a cut by concept")."""
    modules = all_modules()
    found = [
        line
        for m, path in sorted(modules.items())
        if m.split(".")[0] == package
        for line in private_imports(m, path, modules)
    ]
    assert found == [], "private names taken across modules:\n" + "\n".join(found)
