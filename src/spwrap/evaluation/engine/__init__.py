"""The match engine, in one import: frozen versions (or references) of every team play
``n`` episodes, cached in ``run.db``.

The engine is split by concern; this module gathers its public names for callers outside
:mod:`spwrap.evaluation` (the trainer's online tournament, export, the tests):

- :mod:`.evalrun`: a run opened for evaluation (:class:`EvalRun`) and its env
  (:class:`EnvContext`, evaluation overrides of its parameters);
- :mod:`.match_types`: the match (:class:`Player`, :class:`MatchSpec`) and what it came to
  (:class:`EpisodeOutcome`, :class:`MatchResult`);
- :mod:`.cache`: its rows in the cache;
- :mod:`.runner`: the batched runner (:class:`MatchRunner`) and a worker's share of it;
- :mod:`.workers`: ``executor=local|ray`` (:class:`Workers`, :func:`playing_on`);
- :mod:`~spwrap.evaluation.scoring`: the performance P (:class:`Scorer`);
- :mod:`.references`: the gauntlet's fixed references.

Example:
    >>> run = EvalRun("runs/toy")  # doctest: +SKIP
    >>> pred, prey = run.latest("predator"), run.latest("prey")
    >>> [res] = MatchRunner(run.env).play([MatchSpec((pred, prey), episodes=3)], [run])
    >>> res.score("predator")
"""

from __future__ import annotations

from spwrap.evaluation.engine.cache import StoredMatch, all_matches, save_results, stored_results
from spwrap.evaluation.engine.copy_runner import play_episodes
from spwrap.evaluation.engine.evalrun import EnvContext, EvalRun, check_same_env, env_context
from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchResult, MatchSpec, Player
from spwrap.evaluation.engine.runner import MatchRunner, MatchShare, play_share
from spwrap.evaluation.engine.workers import Workers, playing_on
from spwrap.evaluation.scoring import Scorer, make_scorer

__all__ = [
    "EnvContext",
    "EpisodeOutcome",
    "EvalRun",
    "MatchResult",
    "MatchRunner",
    "MatchShare",
    "MatchSpec",
    "Player",
    "Scorer",
    "StoredMatch",
    "Workers",
    "all_matches",
    "check_same_env",
    "env_context",
    "make_scorer",
    "play_episodes",
    "play_share",
    "playing_on",
    "save_results",
    "stored_results",
]
