"""Evaluation of self-play runs (thesis chapter 3.3): did the teams improve, and which
training method is better?

- :mod:`.matches`: the match, its cache in ``run.db`` and the batched runner;
- :mod:`.tournament`: the master tournament and its progress score;
- :mod:`.crosstest`: best versions of several runs against each other, gains, ranking;
- :mod:`.ratings`: Elo (and :class:`~.ratings.OnlineElo` for training), OpenSkill, Nash
  averaging, alpha-rank;
- :mod:`.plots`, :mod:`.play`, :mod:`.report`: figures, episodes as GIFs, the report;
- :mod:`.commands`: the functions behind ``spwrap tournament|crosstest|report|play``.
"""

from __future__ import annotations

from spwrap.evaluation.matches import EvalRun, MatchRunner, MatchSpec, Player
from spwrap.evaluation.ratings import OnlineElo

__all__ = ["EvalRun", "MatchRunner", "MatchSpec", "OnlineElo", "Player"]
