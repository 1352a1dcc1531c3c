"""The import graph of spwrap and of every pack under ``plugins/``: no circle, no private
name taken across modules (DEVELOPERS.md, "the rules of the house": a module uses the ones
before it in the data flow, never one after it; a name used across modules is public).

The graph is read from the source with ``ast``, not by importing: an edge ``a -> b`` for
every ``import b`` / ``from b import x`` in ``a``, wherever it stands: at module level,
inside a function (a later dependency is still a dependency) and under
``if TYPE_CHECKING:`` (a type names a module as surely as a call does).
``from pkg import mod`` is an edge to ``pkg.mod`` (and to ``pkg`` when it also takes a
name that is not a module). The registry's ``DEFAULT_PLUGINS`` count as imports of
``spwrap.plugins.registry``: it imports them by name when a registry is built.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

import spwrap
from spwrap.plugins.registry import DEFAULT_PLUGINS

SRC = Path(spwrap.__file__).resolve().parent
ROOT = SRC.parent.parent
#: every package whose modules are checked: spwrap and each pack under plugins/
PACKAGES = [SRC, *sorted(p for p in ROOT.glob("plugins/*/src/*") if (p / "__init__.py").is_file())]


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


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The module a ``from ... import`` names, relative imports resolved."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = node.module or ""
    if node.level:
        up = package[: len(package) - (node.level - 1)]
        base = ".".join([*up, base] if base else up)
    return base


def imported(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The checked modules that ``module`` imports, anywhere in its source."""
    found: set[str] = set()

    def add(name: str) -> None:
        if name in modules and name != module:
            found.add(name)

    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, path, node)
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            for sub in subs:
                add(sub)
            if len(subs) < len(node.names):  # a name defined in ``base`` itself
                add(base)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the checked modules it imports."""
    modules = all_modules()
    graph = {m: imported(m, p, modules) for m, p in modules.items()}
    graph["spwrap.plugins.registry"] |= set(DEFAULT_PLUGINS)
    return graph


def circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (``a -> b -> a``), or None."""
    try:
        list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        return list(reversed(exc.args[1]))
    return None


def test_the_graph_is_read_from_every_module():
    graph = import_graph()
    assert {"spwrap.plugins.sampler", "spwrap.plugins.registry", "spwrap.builtin.toy"} <= set(graph)
    assert "spwrap_arena.plugin" in graph  # the packs too
    assert "spwrap.errors" in graph["spwrap.plugins.registry"]  # a module-level import
    assert set(DEFAULT_PLUGINS) <= graph["spwrap.plugins.registry"]  # imported by name
    assert "spwrap.plugins.hookspecs" in graph["spwrap.builtin.toy"]
    # a TYPE_CHECKING import is an edge: hookspecs names the spec types for the checker
    assert "spwrap.plugins.sampler" in graph["spwrap.plugins.hookspecs"]
    # config.load_config builds the default registry: a function-level import is an edge
    assert "spwrap.plugins.registry" in graph["spwrap.config.schema"]
    # ``from spwrap import api`` is an edge to the module, not to the package's __init__
    assert "spwrap.api" in graph["spwrap.cli.root"]


def test_a_circle_is_found_and_named():
    assert circle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) in (
        ["a", "b", "c", "a"],
        ["b", "c", "a", "b"],
        ["c", "a", "b", "c"],
    )
    assert circle({"a": {"b"}, "b": set()}) is None


def test_no_import_circle_anywhere():
    found = circle(import_graph())
    assert found is None, "import circle: " + " -> ".join(found or [])


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_imports(
    module: str, path: Path, modules: dict[str, Path], root: Path = ROOT
) -> list[str]:
    """Each place ``module`` takes another module's ``_private`` name: ``from m import _x``,
    ``import m._x`` or ``m._x`` on a module it imported (``from pkg import m``, ``import m``,
    ``import m as y``), as ``file:line: name from module``. Only the checked packages count
    (a third-party library is not ours to cut)."""
    ours = {m.split(".")[0] for m in modules}
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[str] = []
    bound: dict[str, str] = {}  # local name -> a module of ours it names
    where = path.relative_to(root).as_posix()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] not in ours:
                    continue
                if any(_private(part) for part in alias.name.split(".")):
                    found.append(f"{where}:{node.lineno}: import {alias.name}")
                if alias.name in modules:
                    bound[alias.asname or alias.name] = alias.name
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, path, node)
            if base.split(".")[0] not in ours or base == module:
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
    that uses it belongs with it (a cut by concept, not by size)."""
    modules = all_modules()
    found = [
        line
        for m, path in sorted(modules.items())
        if m.split(".")[0] == package
        for line in private_imports(m, path, modules)
    ]
    assert found == [], "private names taken across modules:\n" + "\n".join(found)
