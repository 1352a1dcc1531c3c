"""The gauntlet during training (``eval_every=k``): every k-th round, each team's newest
version against the fixed references of ``spwrap gauntlet`` (a random policy and the pack's
scripted bots), so that forgetting and cycling show while a run trains.

It is measured by the run's one writer once the phase that made the version is committed
(the version must be in ``run.db`` to be played), with the options of ``spwrap gauntlet
RUN episodes=<eval_episodes>`` (its seed, deterministic policies, the evaluation defaults of
the env): its matches go into the run's match cache under the keys that command looks up, so
a later gauntlet plays none of them again. The win rates join the phase's metrics, stored
with the phase in ``run.db`` and written to ``metrics.csv`` (``gauntlet_<reference>``) and
TensorBoard (``selfplay/gauntlet/<reference>``). A run killed between the commit and the
gauntlet measures it when it is resumed (:meth:`~spwrap.training.trainer.Trainer` catches up), so
every due phase has its numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from spwrap.plugins.envpack import EnvPack
from spwrap.storage.store import RunStore

#: The prefix of a gauntlet win rate among a phase's metrics (and a column of metrics.csv).
PREFIX = "gauntlet_"


def due(round: int, eval_every: int | None) -> bool:
    """Whether a phase of ``round`` (from 0) plays the gauntlet: every ``eval_every``-th
    round, the last of each stretch (rounds k-1, 2k-1, ...), so ``eval_every=1`` is every
    round."""
    return eval_every is not None and (round + 1) % eval_every == 0


def references(pack: EnvPack, params: Any) -> list[str]:
    """The reference names of every team's gauntlet: ``random`` and the pack's bots."""
    from spwrap.evaluation.engine.references import RANDOM

    return [RANDOM, *pack.scripted_opponents(params)]


def columns(pack: EnvPack, params: Any) -> list[str]:
    """The metrics.csv columns of the gauntlet (a team's row leaves empty the references
    it does not play, such as its own team's bot)."""
    return [PREFIX + r for r in references(pack, params)]


def measured(metrics: dict[str, Any]) -> bool:
    """Whether a phase's metrics hold its gauntlet."""
    return any(k.startswith(PREFIX) for k in metrics)


def play(run_dir: Path, store: RunStore, version_id: str, episodes: int) -> dict[str, float]:
    """The gauntlet of one committed version: ``{"gauntlet_<reference>": win rate}``; its
    new matches are stored in the cache through ``store`` (the run's writer)."""
    from spwrap.evaluation.engine import EvalRun
    from spwrap.evaluation.engine.cache import save_results
    from spwrap.evaluation.gauntlet import version_gauntlet

    with EvalRun(run_dir, defaults=True) as run:
        rates, rows, fingerprint = version_gauntlet(run, version_id, episodes)
    if rows:
        save_results(store, fingerprint, rows)
    return {PREFIX + ref: rate for ref, rate in rates.items()}
