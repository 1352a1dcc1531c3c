"""Sweeps: a grid of runs trained as tasks on an executor. :mod:`.spec` (``sweep.yaml``, the
grid syntax), :mod:`.plan` (a command line expanded into validated runs), :mod:`.runs`
(each run as the driver sees it), :mod:`.dir` (the sweep's folder as the driver writes it)
and :mod:`.driver` (the driver, re-exported here)."""

from __future__ import annotations

from spwrap.sweep.driver import (
    RunTask,
    SilentDisplay,
    SweepDisplay,
    SweepResult,
    run_sweep,
    sweep,
    train_run,
)

__all__ = [
    "RunTask",
    "SilentDisplay",
    "SweepDisplay",
    "SweepResult",
    "run_sweep",
    "sweep",
    "train_run",
]
