"""The ``spwrap`` command: the Typer app and its entry point (:mod:`.root`: ``run``,
``resume``, ``plugins``), the evaluation commands and ``export`` (:mod:`.evaluate`),
``sweep`` and its live table (:mod:`.sweep`), the consoles and the ``error:`` line
(:mod:`.console`)."""

from __future__ import annotations

from spwrap.cli.root import (
    app,
    main,
)

__all__ = [
    "app",
    "main",
]
