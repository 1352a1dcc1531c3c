"""The one exception family of spwrap.

Every error caused by user input (a config key, a plugin name, a team pattern, a corrupt
file) is a :class:`SpwrapError`. The CLI catches it at the command's edge and prints its
message as one line with exit code 1; library users can catch it the same way.
"""

from __future__ import annotations

import difflib
import re
import signal
import sqlite3
import threading
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: Longest value an error message shows (:func:`cut`), and longest message.
MAX_SHOWN = 200
MAX_MESSAGE = 2000


def cut(value: object, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` (a string as itself) cut to ``limit`` characters with an ellipsis
    and the length left out: what an error line shows of a value a user gave.

    Example:
        >>> cut("x" * 500, 20)
        "'xxxxxxxxxxxxxxxxxx... (483 more characters)"
    """
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[: limit - 1]}... ({len(text) - limit + 1} more characters)"


class SpwrapError(Exception):
    """Base class of every error spwrap raises for bad input or a bad run directory.

    Its message is one line of at most :data:`MAX_MESSAGE` characters: a longer one (a
    value echoed whole) keeps its start and its end, what was wrong and what is accepted."""

    def __str__(self) -> str:
        msg = super().__str__()
        if len(msg) <= MAX_MESSAGE:
            return msg
        half = MAX_MESSAGE // 2
        return f"{msg[:half]} ... ({len(msg) - 2 * half} characters left out) ... {msg[-half:]}"


class ConfigError(SpwrapError):
    """A config key, value or file is invalid."""


class PluginError(SpwrapError):
    """A plugin is unknown, broken, or registered twice."""


class TeamSpecError(SpwrapError):
    """Team patterns do not partition the env's agents."""


class ArchiveError(SpwrapError):
    """A stored version is missing, corrupt, or does not match its hash."""


class RunStateError(SpwrapError):
    """A run directory cannot be created, resumed or read."""


class RunLockedError(RunStateError):
    """Another process is writing to the run directory (``run`` or ``resume``)."""


class EnvError(SpwrapError):
    """The environment raised, or returned values spwrap cannot train on (NaN, inf, a
    wrong shape, the old gym API). The message names where: copy, step, agent."""


def closest(name: str, choices: Iterable[str], n: int = 3, cutoff: float = 0.5) -> list[str]:
    """The at most ``n`` of ``choices`` most like ``name`` (difflib's ratio, case ignored,
    at least ``cutoff``), nearest first: the one home of "did you mean".

    Example:
        >>> closest("lerning_rate", ["gamma", "learning_rate", "n_steps"], n=2, cutoff=0.0)
        ['learning_rate', 'n_steps']
    """
    by_lower: dict[str, str] = {}
    for c in sorted(set(choices)):
        by_lower.setdefault(c.lower(), c)
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=n, cutoff=cutoff)
    return [by_lower[c] for c in close]


def nearest(name: str, choices: Iterable[str], n: int = 3) -> list[str]:
    """Return the valid names closest to ``name`` (:func:`closest`), then the rest sorted.

    Example:
        >>> nearest("unifrom", ["latest", "uniform"])
        ['uniform', 'latest']
    """
    choices = sorted(set(choices))
    close = closest(name, choices, n)
    return close + [c for c in choices if c not in close]


def unknown_name_message(kind: str, name: str, choices: Iterable[str]) -> str:
    """One-line message for an unknown name, listing the valid ones nearest first."""
    ordered = nearest(name[:MAX_SHOWN], choices)
    if not ordered:
        return f"unknown {kind} {cut(name)}: none are registered"
    close = closest(name[:MAX_SHOWN], ordered, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown {kind} {cut(name)}{hint}; available: {', '.join(ordered)}"


@contextmanager
def reading_runs(run_dirs: Sequence[str | Path]) -> Iterator[None]:
    """The edge of a command that reads runs (``run_dirs``): what the file system or SQLite
    refuses (a full disk, a read-only folder, run.db locked past its timeout) becomes one
    :class:`RunStateError` line, not a traceback."""
    try:
        yield
    except OSError as exc:
        what = exc.filename if exc.filename is not None else "a file"
        if isinstance(what, str):  # name the file asked for, not the temp file beside it
            what = re.sub(r"/\.([^/]+)\.tmp(-\d+)?$", r"/\1", what)
        raise RunStateError(
            f"cannot write or read {what}: {exc.strerror or exc}; check the "
            f"path, its permissions and the free disk space"
        ) from None
    except sqlite3.Error as exc:
        runs = ", ".join(str(Path(d) / "run.db") for d in run_dirs)
        raise RunStateError(
            f"{runs}: {exc} (another process may hold it for longer than the "
            f"30 s timeout; try again)"
        ) from None


class Terminated(KeyboardInterrupt):
    """SIGTERM, taken as an interrupt (Ctrl-C): the same clean stop, exit code 143."""


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``) in the main
    thread, so ``kill PID`` stops as cleanly as Ctrl-C does; the old handler comes back on
    exit. Elsewhere than the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise Terminated()

    old = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
