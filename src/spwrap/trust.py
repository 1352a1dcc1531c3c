"""What a run directory may make spwrap do: read and write files inside it, nothing else.

A run directory is data (a colleague's run, a downloaded archive, a cluster disk). Every path
spwrap reads from ``run.db`` goes through :func:`inside` before it is opened or deleted, and
:func:`no_imports_from` keeps Python from importing a module that sits inside the run (a
``config.yaml`` may name an env module, which must be an installed package, never a file
shipped with the run).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from spwrap.errors import RunStateError


def inside(root: str | Path, rel: str, folders: tuple[str, ...], what: str) -> Path:
    """``root / rel`` if it resolves (symlinks followed) inside one of ``root/<folder>``.

    Args:
        root: the run directory.
        rel: a path read from the run's database (relative to ``root``).
        folders: the sub-folders it may lie in (``("archive",)``).
        what: names the row in the error (``"version predator-p0-v0003"``).

    Raises:
        RunStateError: the path is absolute, climbs out, or points outside ``folders``.
    """
    base = Path(root).resolve()
    p = Path(rel)
    target = (base / p).resolve()
    allowed = [base / f for f in folders]
    if p.is_absolute() or not any(target.is_relative_to(a) and target != a for a in allowed):
        where = " or ".join(f"{f}/" for f in folders)
        link = _link_on_the_way(base, p)
        if link is not None and not p.is_absolute():
            raise RunStateError(
                f"{what}: {link} is a symbolic link (to {os.readlink(link)!r}), which leads "
                f"outside the run's {where}; spwrap reads only files inside the run: put the "
                f"file itself in place of the link"
            )
        where = " or ".join(f"{f}/" for f in folders)
        raise RunStateError(
            f"{what} points to {rel!r}, outside the run's {where}: the run "
            f"database was edited or crafted; spwrap reads and deletes files "
            f"only inside the run"
        )
    return base / p


def _link_on_the_way(base: Path, rel: Path) -> Path | None:
    """The first symbolic link among ``base / rel`` and the folders above it (up to
    ``base``), when ``rel`` itself stays inside ``base`` written out; else ``None``."""
    lexical = Path(os.path.normpath(base / rel))
    if not lexical.is_relative_to(base):
        return None
    p = base
    for part in lexical.relative_to(base).parts:
        p = p / part
        if p.is_symlink():
            return p
    return None


def no_imports_from(run_dir: str | Path) -> None:
    """Drop every entry of ``sys.path`` that lies inside ``run_dir`` (the current directory
    ``''`` included when it does): a module shipped inside a run is never imported."""
    base = Path(run_dir).resolve()
    keep = []
    for entry in sys.path:
        where = Path(entry or os.getcwd()).resolve()
        if where == base or where.is_relative_to(base):
            continue
        keep.append(entry)
    sys.path[:] = keep
