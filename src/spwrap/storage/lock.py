"""One writer per run directory (an OS file lock on ``RUN/run.lock``), one driver per sweep
(``SWEEP/sweep.lock``): :class:`FolderLock`, the one lock of spwrap.

``spwrap run`` and ``spwrap resume`` hold it while they train; readers (``tournament``,
``report``, ``play``, ``crosstest``) never take it and work while a run trains. The kernel
releases the lock when its process dies, however it dies, so a crash leaves no stale lock:
the file stays, but only its contents (who held it last) are left.
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import Any, Self

from spwrap.errors import RunLockedError, RunStateError
from spwrap.storage.archive import utc_now

LOCK_NAME = "run.lock"
RUN_BUSY = "{folder} is in use by {who} (spwrap run or resume trains it)"


class FolderLock:
    """An OS file lock on ``folder/name``: one holder at a time, across processes.

    Args:
        folder: the folder the lock guards (a run directory, a sweep's folder).
        name: the lock file's name in it.
        busy: the message when another process holds it, with ``{folder}`` and ``{who}``
            (the holder's pid and since when); ``; wait for it to finish, or stop it``
            follows.
    """

    def __init__(self, folder: str | Path, name: str, busy: str) -> None:
        self.folder = Path(folder)
        self.path = self.folder / name
        self.busy = busy
        self._fd: int | None = None

    def acquire(self) -> Self:
        """Take the lock, or raise :class:`RunLockedError` naming the holder."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise RunStateError(f"cannot open the lock file {self.path}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = self._holder(fd)
            os.close(fd)
            who = (
                f"pid {holder.get('pid', '?')} since {holder.get('since', '?')}"
                if holder
                else "another process"
            )
            raise RunLockedError(
                self.busy.format(folder=self.folder, who=who)
                + "; wait for it to finish, or stop it"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "since": utc_now()}).encode(), 0)
        self._fd = fd
        return self

    @staticmethod
    def _holder(fd: int) -> dict[str, Any]:
        try:
            data = json.loads(os.pread(fd, 4096, 0) or b"{}")
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> Self:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


class RunLock(FolderLock):
    """The write lock of one run directory (``RUN/run.lock``).

    Example:
        >>> with RunLock("runs/toy"):  # doctest: +SKIP
        ...     train()
    """

    def __init__(self, run_dir: str | Path) -> None:
        super().__init__(run_dir, LOCK_NAME, RUN_BUSY)
        self.run_dir = self.folder
