"""Evaluation of self-play runs (thesis chapter 3.3): did the teams improve, and which
training method is better?

- :mod:`.matches`: the match engine in one import: :mod:`.evalrun` (a run opened for
  evaluation), :mod:`.cache` (the match and its cache in ``run.db``), :mod:`.runner` (the
  batched runner), :mod:`.workers`, :mod:`.scoring`, :mod:`.references` (the gauntlet's);
- :mod:`.tournament`: the master tournament and its progress score;
- :mod:`.crosstest`: best versions of several runs against each other, gains, ranking;
- :mod:`.ratings`: Elo (and :class:`~.ratings.OnlineElo` for training), OpenSkill, a run's
  ratings; :mod:`.matrix_ratings`: Nash averaging, alpha-rank;
- :mod:`.plots`, :mod:`.play`, :mod:`.report`: figures, episodes as GIFs, the report;
- :mod:`.gauntlet`: every version against fixed references (a random policy, the bots);
- :mod:`.commands`: the functions behind ``spwrap tournament|crosstest|gauntlet|report|play``.
"""

from __future__ import annotations

from spwrap.evaluation.evalrun import EvalRun
from spwrap.evaluation.match_types import MatchSpec, Player
from spwrap.evaluation.ratings import OnlineElo
from spwrap.evaluation.runner import MatchRunner

__all__ = ["EvalRun", "MatchRunner", "MatchSpec", "OnlineElo", "Player"]
