"""What a run directory may make spwrap do: read and write files inside it, nothing else.

A run directory is data (a colleague's run, a downloaded archive, a cluster disk). Every path
spwrap reads from ``run.db`` goes through :func:`inside` before it is opened or deleted, and
:func:`no_imports_from` keeps Python from importing a module that sits inside the run (a
``config.yaml`` may name an env module, which must be an installed package, never a file
shipped with the run).
"""

from __future__ import annotations

import errno
import os
import stat
import sys
from collections.abc import Iterable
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


# --- the files of a run: regular files and folders, never links -------------------------------
#: What spwrap itself keeps in a run directory (the report files and the user's own files aside).
RUN_ENTRIES = (
    "run.db",
    "run.db-wal",
    "run.db-shm",
    "run.db-journal",
    "run.lock",
    "config.yaml",
    "metrics.csv",
    "archive",
    "learners",
    "evaluation",
    "figures",
    "tb",
    "export",
    "report.html",
    "report.md",
)
#: The folders that hold a run's data: no report (``out=``) may be written into them.
DATA_FOLDERS = ("archive", "learners", "evaluation", "tb", "export")

LINKS = "spwrap reads and writes a run's files only inside it, never through a link"


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def check_entry(path: str | Path, what: str = "") -> None:
    """Refuse ``path`` if it exists and is not a plain folder or a regular file (a symbolic
    link, a FIFO, a device, a socket)."""
    p = Path(path)
    try:
        mode = os.lstat(p).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise RunStateError(f"cannot read {what or p}: {exc.strerror}") from None
    if stat.S_ISDIR(mode) or stat.S_ISREG(mode):
        return
    why = LINKS if stat.S_ISLNK(mode) else "spwrap opens only folders and regular files of a run"
    raise RunStateError(f"{what or p} is {_kind(mode)}; {why} (put back what spwrap wrote there)")


def check_file(path: str | Path, what: str = "") -> None:
    """Refuse ``path`` if it exists and is not a regular file (a folder, a link, a FIFO)."""
    check_entry(path, what)
    p = Path(path)
    if p.is_dir():
        raise RunStateError(
            f"{what or p} is a folder, not a file; remove it (spwrap writes a file there)"
        )


def check_run_files(run_dir: str | Path) -> None:
    """Refuse a run directory whose own entries (:data:`RUN_ENTRIES`, everything under its
    folders) hold a symbolic link or anything else that is not a folder or a regular file.

    Every command that opens a run calls this before it reads or writes anything, so no
    write goes through a link to elsewhere and no read blocks on a FIFO.

    Raises:
        RunStateError: one line naming the entry.
    """
    base = Path(run_dir)
    for name in RUN_ENTRIES:
        top = base / name
        check_entry(top, f"{base}/{name}")
        if not top.is_dir() or top.is_symlink():
            continue
        for folder, dirs, files in os.walk(top, followlinks=False):
            for n in (*dirs, *files):
                check_entry(Path(folder) / n)


def leftovers(path: str | Path) -> tuple[str, ...]:
    """What a new run killed before its ``run.db`` appeared leaves (its lock and
    ``config.yaml``): its folder is still a new run's, to start again."""
    p = Path(path)
    return ("run.lock", "config.yaml") if (p / "run.lock").is_file() else ()


def check_new_folder(path: str | Path, option: str, ours: Iterable[str] = ()) -> None:
    """A new run or sweep starts only in a new or an empty folder (names in ``ours`` and
    hidden files aside: the sweep's own files, its adopted runs).

    Raises:
        RunStateError: ``path`` is a file, a link to elsewhere below it, or a folder that
            holds something else.
    """
    p = Path(path)
    if not p.exists():
        return
    if not p.is_dir():
        raise RunStateError(f"{option}{p} is a file; choose a new or an empty folder")
    keep = set(ours)
    try:
        other = sorted(n for n in os.listdir(p) if n not in keep and not n.startswith("."))
    except OSError as exc:
        raise RunStateError(f"cannot read {option}{p}: {exc.strerror}") from None
    if other:
        shown = ", ".join(other[:3]) + (", ..." if len(other) > 3 else "")
        raise RunStateError(
            f"{option}{p} is not empty ({shown}) and holds no spwrap run; a run starts "
            f"only in a new or an empty folder: choose another {option}"
        )


def make_folder(path: Path, shown: str) -> None:
    """Make the folder ``path`` and its parents (nothing where it exists).

    Raises:
        RunStateError: it cannot be made (``cannot create <shown>: <the OS's reason>``).
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunStateError(f"cannot create {shown}: {exc.strerror}") from None


def new_run_folder(path: Path, hint: str) -> tuple[bool, set[str]]:
    """Make the folder of a new run: refused where it already holds a run (``hint``: how to
    go on with that one, or to choose another folder) or anything but what a new run killed
    early leaves (:func:`leftovers`, :func:`check_new_folder`).

    Returns:
        Whether the folder was created, and the names it held before.
    """
    if (path / "run.db").exists():
        raise RunStateError(f"run directory {path} already holds a run; {hint}")
    check_new_folder(path, "run_dir=", leftovers(path))  # only a new or an empty folder
    created = not path.exists()
    existing = set(os.listdir(path)) if path.is_dir() else set()
    make_folder(path, f"run directory {path}")
    return created, existing


def check_out_folder(
    out: str | Path,
    run_dirs: Iterable[str | Path],
    option: str = "out=",
    folders: Iterable[str] = DATA_FOLDERS,
) -> None:
    """Refuse an output folder inside a run's data folders (:data:`DATA_FOLDERS`, or
    ``folders``)."""
    target = Path(out).resolve()
    for d in run_dirs:
        base = Path(d).resolve()
        for f in folders:
            if target == base / f or target.is_relative_to(base / f):
                raise RunStateError(
                    f"{option}{out} lies inside the run's {f}/ folder ({base / f}), "
                    f"which holds the run's data; choose a folder outside it (or the run "
                    f"itself)"
                )


def read_regular(path: str | Path) -> bytes:
    """The bytes of ``path``, which must be a regular file (not a link, a FIFO, a device):
    checked before it is opened, so a FIFO never blocks the read.

    Raises:
        OSError: the file cannot be read, or is not a regular file (``strerror`` says
            what it is).
    """
    p = Path(path)
    mode = os.lstat(p).st_mode
    if not stat.S_ISREG(mode):
        raise OSError(errno.EINVAL, f"{_kind(mode)}, not a regular file", str(p))
    fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):  # swapped since the lstat
            raise OSError(errno.EINVAL, "not a regular file", str(p))
        return f.read()
