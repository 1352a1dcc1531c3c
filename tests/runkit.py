"""Helpers shared by the tests that train tiny runs."""

from __future__ import annotations

import sqlite3
from pathlib import Path


class Crash(Exception):
    """Stands for the process being killed."""


class CrashAfter:
    """A reporter that kills the run after ``n`` committed phases."""

    def __init__(self, n: int, exc: type[BaseException] = Crash) -> None:
        self.n = n
        self.exc = exc

    def start(self, total, done):
        pass

    def advance(self, steps, description):
        pass

    def stop(self):
        pass

    def phase_done(self, metrics):
        self.n -= 1
        if self.n == 0:
            raise self.exc()


def rows(run_dir: Path, sql: str) -> list[tuple]:
    """The rows of ``sql`` on the run's ``run.db``."""
    conn = sqlite3.connect(Path(run_dir) / "run.db")
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()
