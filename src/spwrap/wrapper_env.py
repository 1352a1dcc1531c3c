"""The VecEnv of one team of a :class:`~spwrap.wrapper.SelfPlayWrapper`, and what its
opponent pool asks of the run: win statistics (``pfsp``) and an online tournament
(``competitive``)."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np

from spwrap.errors import RunStateError
from spwrap.pool import ENSEMBLE_SEP, Evaluator
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.storage.store import RunStore

if TYPE_CHECKING:
    from spwrap.wrapper import SelfPlayWrapper

WinStats = dict[str, dict[str, tuple[int, int]]]


class WrapperVecEnv(SelfPlayVecEnv):
    """The :class:`SelfPlayVecEnv` of one team of a :class:`~spwrap.wrapper.SelfPlayWrapper`: it also hands
    every finished episode to the wrapper, which stores it in the run's episode log."""

    def __init__(self, owner: SelfPlayWrapper, team: str, *args: Any, **kwargs: Any) -> None:
        """``owner`` and ``team``, then :class:`SelfPlayVecEnv`'s arguments."""
        super().__init__(*args, **kwargs)
        self.owner = owner
        self.team_name = team
        self.transitions = 0

    def reset(self) -> np.ndarray:
        self.owner._before_reset(self.team_name)
        return super().reset()

    def step_wait(self) -> Any:
        self.owner._turn(self.team_name)
        obs, rewards, dones, infos = super().step_wait()
        self.transitions += self.num_envs
        for i in np.flatnonzero(dones):
            if i % self.k == 0:  # one outcome per finished copy
                self.owner._record(self.team_name, infos[i]["outcome"], self.transitions)
        return obs, rewards, dones, infos


def count_outcome(stats: WinStats, opponents: Any, won: bool) -> None:
    """One episode more in a learner's wins and games against each opponent version."""
    for team, label in opponents.items():
        for vid in str(label).split(ENSEMBLE_SEP):
            wins, games = stats.setdefault(team, {}).get(vid, (0, 0))
            stats[team][vid] = (wins + int(won), games + 1)


def win_stats(store: RunStore, team: str) -> WinStats:
    """A learner team's wins and games against each opponent version, from the episode log."""
    stats: WinStats = {}
    for row in store.episodes(team):
        count_outcome(stats, json.loads(row["opponents"]), row["winner"] == team)
    return stats


def online_tournament(sp: SelfPlayWrapper, team: str) -> Evaluator:
    """The online tournament of samplers that run one (``competitive``) for ``team``'s
    opponents: the trainer's, its matches stored in the run's evaluation cache at once."""
    from spwrap.evaluation.matches import save_results
    from spwrap.training.phase import PhaseEvaluator

    seed = sp.cfg.raw.seed
    tournament = PhaseEvaluator(sp.run_dir, sp.archive, team, 0, sp.team_order, seed)

    def evaluate(opp_team: str, version_ids: list[str], episodes: int) -> dict[str, float]:
        if sp.archive.latest(team) is None:
            raise RunStateError(
                f"sampler {sp.cfg.sampler.name!r} plays {team!r}'s newest version "
                f"against {opp_team!r}'s: add one with sp.add_version({team!r}, model) "
                f"before training {team!r}"
            )
        sp.flush()  # the matches open the run as a reader: it sees what is stored
        scores = tournament(opp_team, version_ids, episodes)
        if tournament.rows:
            save_results(sp.store, tournament.env, [r[1:] for r in tournament.rows])
            tournament.rows = []
        return scores

    return evaluate
