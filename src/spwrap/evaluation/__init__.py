"""Evaluation of self-play runs (thesis chapter 3.3): did the teams improve, and which
training method is better?

- :mod:`.engine`: the match engine in one import: a run opened for evaluation
  (:mod:`.engine.evalrun`), the match's value types, its cache in ``run.db``, the runners
  (one env object per copy, or a pack's batched core), the workers, the gauntlet's
  references;
- the measures: :mod:`.tournament` (the master tournament and its progress score),
  :mod:`.gauntlet` (every version against fixed references), :mod:`.crosstest` (best
  versions of several runs against each other) and :mod:`.grouped` (a sweep's crosstest),
  scored by :mod:`.scoring` (the performance P), averaged by :mod:`.stats`;
- :mod:`.ratings`: Elo (and :class:`~.ratings.elo.OnlineElo` for training), OpenSkill, a
  run's ratings, Nash averaging, alpha-rank;
- :mod:`.plots`, :mod:`.play`, :mod:`.report`: figures, episodes as GIFs, the report;
  :mod:`.results`: a sweep's results page;
- :mod:`.commands` and :mod:`.options`: the functions behind
  ``spwrap tournament|crosstest|gauntlet|report|play`` and their options.
"""

from __future__ import annotations

from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchSpec, Player
from spwrap.evaluation.engine.runner import MatchRunner
from spwrap.evaluation.ratings.elo import OnlineElo

__all__ = ["EvalRun", "MatchRunner", "MatchSpec", "OnlineElo", "Player"]
