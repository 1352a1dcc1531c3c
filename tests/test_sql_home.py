"""Every SQL statement lives in ``storage/store.py`` (the house rule of one home for ``run.db``):
no other module of spwrap or of a pack holds a string with an SQL statement in it."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import spwrap

SRC = Path(spwrap.__file__).resolve().parent
ROOT = SRC.parent.parent
STORE = SRC / "storage" / "store.py"
SQL = re.compile(r"\b(SELECT|INSERT|UPDATE|DELETE|CREATE\s+TABLE|ALTER\s+TABLE|DROP\s+TABLE)\b")


def sql_strings(path: Path) -> list[str]:
    """``file:line: text`` of each string constant of ``path`` that holds an SQL keyword
    (in capitals, as every statement of store.py is written)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [
        f"{path.name}:{node.lineno}: {node.value[:60]!r}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and SQL.search(node.value)
    ]


def modules() -> list[Path]:
    return sorted([*SRC.rglob("*.py"), *ROOT.glob("plugins/*/src/**/*.py")])


def test_the_grep_finds_sql(tmp_path):
    f = tmp_path / "m.py"
    f.write_text(
        'Q = "SELECT count(*) FROM versions"\n'
        'def f(c):\n    c.execute(f"DELETE FROM {t} WHERE id = ?")\n'
        'NOTE = "select a sampler"\n'
    )
    assert [line.split(":")[1] for line in sql_strings(f)] == ["1", "3"]
    assert sql_strings(STORE), "store.py holds the statements"


def test_sql_only_in_the_store():
    found = [hit for p in modules() if p != STORE for hit in sql_strings(p)]
    assert found == [], "SQL outside storage/store.py:\n" + "\n".join(found)
