"""Helpers for the bad-input and fault tests: run a command as a user would, check that it
failed with one ``error:`` line and exit code 1, and that an existing run was not changed."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

# Lines a command may print on stderr besides the error (pybullet's build banner).
NOISE = ("pybullet build",)


@dataclass
class Result:
    code: int
    stdout: str
    stderr: str


def spwrap(
    *args: str,
    timeout: float = 300,
    cwd: str | Path | None = None,
    env: dict[str, str] | None = None,
) -> Result:
    """The real ``spwrap`` command in a subprocess."""
    res = subprocess.run(
        [sys.executable, "-m", "spwrap.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env={**os.environ, "COLUMNS": "200", **(env or {})},
    )
    return Result(res.returncode, res.stdout, res.stderr)


def error_line(res: Result) -> str:
    """The single ``error:`` line of a failed command; fails the test otherwise."""
    assert "Traceback" not in res.stderr + res.stdout, res.stderr[-3000:]
    assert res.code == 1, f"exit {res.code}: {res.stderr[-2000:]}"
    lines = [
        ln
        for ln in res.stderr.splitlines()
        if ln.strip() and not any(n in ln for n in NOISE) and not ln.startswith("warning:")
    ]
    assert len(lines) == 1, res.stderr[-2000:]
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


# SQLite's transient companions of run.db and the run lock: not data.
TRANSIENT = ("run.db-wal", "run.db-shm", "run.lock")


def tree_hashes(root: str | Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> digest), transient files aside."""
    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name not in TRANSIENT:
            out[p.relative_to(root).as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def spwrap_inproc(*args: str, cwd: str | Path | None = None) -> Result:
    """``spwrap ARGS`` through the console script's own entry point, in this process (no
    interpreter start-up): the same exit code and output as the real command. An exception
    that escapes it is reported as the traceback the user would see."""
    import contextlib
    import io
    import traceback

    from spwrap.cli import root as cli

    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    old_cwd = os.getcwd()
    code: int = 0
    try:
        sys.argv = ["spwrap", *map(str, args)]
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                cli.main()
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException:
                err.write(traceback.format_exc())
                code = -1
    finally:
        sys.argv = argv
        os.chdir(old_cwd)
    return Result(code, out.getvalue(), err.getvalue())
