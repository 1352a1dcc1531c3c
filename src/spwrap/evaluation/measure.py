"""What the measures of one run (the tournament, the gauntlet) share: playing their matches
through the cached match engine, the fields of their result and its file
``RUN/evaluation/<measure>.json``.

Example:
    >>> played = play_matches(run, specs, opts, on_episode)  # doctest: +SKIP
    >>> played.results[0].win_rate("prey"), played.played, played.cached  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spwrap.config.files import read_json_file
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchResult, MatchSpec
from spwrap.evaluation.engine.runner import MatchRunner
from spwrap.evaluation.scoring import warn_identical
from spwrap.storage.archive import atomic_write


@dataclass
class PlayedMatches:
    """The matches of one measure: their results (in the order asked), the episodes played
    now and read from the cache, and the env steps played."""

    results: list[MatchResult]
    played: int
    cached: int
    env_steps: int


def play_matches(
    run: EvalRun,
    specs: Sequence[MatchSpec],
    opts: Any,
    on_episode: Callable[[int, int], None] | None = None,
) -> PlayedMatches:
    """Play (or read from the cache) ``specs`` of ``run`` with the measure's options
    (``n_envs``, ``batched``, ``deterministic``); ``on_episode(done, total)`` as episodes
    finish. Warns once when every episode of a match was the same episode."""
    total = sum(s.episodes for s in specs)
    runner = MatchRunner(run.env, opts.n_envs, batched=opts.batched)
    results = runner.play(
        specs, [run], None if on_episode is None else (lambda n: on_episode(n, total))
    )
    warn_identical(results, run.env, opts.deterministic)
    played = sum(r.played for r in results)
    return PlayedMatches(results, played, total - played, runner.env_steps)


@dataclass
class MeasureResult:
    """The fields every measure of one run has: the run, the episodes played now and read
    from the cache, the env steps, the options it was asked with and the figures drawn.
    A measure adds its own (:meth:`measured`, the rest of :meth:`as_dict`)."""

    run_dir: Path
    played: int
    cached: int
    env_steps: int
    options: dict[str, Any] = field(default_factory=dict, kw_only=True)
    figures: list[Path] = field(default_factory=list, kw_only=True)

    #: the measure's name: its file is ``RUN/evaluation/<name>.json``
    name = ""

    def measured(self) -> dict[str, Any]:
        """The measure's own part of :meth:`as_dict`."""
        raise NotImplementedError

    def as_dict(self) -> dict[str, Any]:
        return {
            "run_dir": str(self.run_dir),
            "options": self.options,
            "played": self.played,
            "cached": self.cached,
            **self.measured(),
        }

    def save(self) -> Path:
        """Write :meth:`as_dict` to ``RUN/evaluation/<name>.json`` (atomically); return its
        path."""
        path = result_path(self.run_dir, self.name)
        atomic_write(path, json.dumps(self.as_dict(), indent=1).encode())
        return path


def result_path(run_dir: str | Path, name: str) -> Path:
    """The file of the measure ``name`` of a run: ``RUN/evaluation/<name>.json``."""
    return Path(run_dir) / "evaluation" / f"{name}.json"


def load_result(run_dir: str | Path, name: str) -> dict[str, Any] | None:
    """The saved ``RUN/evaluation/<name>.json`` of the measure ``name``, or ``None`` when
    there is none."""
    path = result_path(run_dir, name)
    return read_json_file(path, f"{name} results") if path.exists() else None
