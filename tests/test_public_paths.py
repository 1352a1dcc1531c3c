"""Every ``spwrap.*`` path the README, the docs and the examples name resolves: a module, or
a name in one (``spwrap.evaluation.ratings.OnlineElo``, ``spwrap.sweep.train_run``), so a
move inside the package cannot silently break what a user was told to import."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATH = re.compile(r"(?<![\w./-])spwrap(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
SOURCES = [
    ROOT / "README.md",
    ROOT / "mkdocs.yml",
    *sorted((ROOT / "docs").rglob("*.md")),
    *sorted((ROOT / "examples").rglob("*.md")),
    *sorted((ROOT / "examples").rglob("*.py")),
    *sorted((ROOT / "plugins").glob("*/README.md")),
]


def named_paths() -> dict[str, str]:
    """Each dotted path -> the first file that names it."""
    found: dict[str, str] = {}
    for f in SOURCES:
        for m in PATH.finditer(f.read_text(encoding="utf-8")):
            path = m.group(0).rstrip(".")
            found.setdefault(path, str(f.relative_to(ROOT)))
    return found


def resolves(path: str) -> bool:
    """``path`` is a module, or an attribute chain on the longest module prefix of it."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for name in parts[i:]:
                obj = getattr(obj, name)
        except AttributeError:
            return False
        return True
    return False


def test_the_paths_are_found():
    paths = named_paths()
    assert "spwrap.evaluation.ratings.OnlineElo" in paths
    assert "spwrap.api.run" in paths
    assert resolves("spwrap.evaluation.ratings.OnlineElo")
    assert not resolves("spwrap.evaluation.ratings.NoSuchName")
    assert not resolves("spwrap.no_such_module")


@pytest.mark.parametrize("path", sorted(named_paths()))
def test_every_named_path_resolves(path):
    assert resolves(path), f"{path} (named in {named_paths()[path]}) does not import"
