"""A single-copy gymnasium ``Env`` view of self-play, for users who want plain gymnasium.

The learner team must have exactly one agent; every other team is played by the opponent
pool, picked anew at each ``reset``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.env.copies import (
    EnvCopy,
    OpponentSource,
    all_finite,
    nonfinite_kind,
    resolve_teams,
    team_space,
    zeros_like_space,
)
from spwrap.env.opponents import OpponentBatch
from spwrap.env.teams import OutcomeRule, TeamSpec, higher_return
from spwrap.errors import EnvError, TeamSpecError


class SelfPlayEnv(gym.Env):
    """One copy of a ParallelEnv as a gymnasium Env for a one-agent learner team.

    Args:
        env: the ParallelEnv (the wrapper takes it, it never builds its own).
        teams: a TeamSpec, or team -> agent ids.
        learner: the learner team (exactly one agent).
        opponents: where the opponents come from.
        outcome: decides the winner of a finished episode.
        deterministic_opponents: opponents act deterministically.
        check_finite: stop with an :class:`~spwrap.errors.EnvError` naming the agent and step
            when an observation or reward is NaN or infinite.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        env: ParallelEnv,
        teams: TeamSpec | dict[str, list[str]],
        learner: str,
        opponents: OpponentSource,
        outcome: OutcomeRule = higher_return,
        deterministic_opponents: bool = False,
        check_finite: bool = True,
    ) -> None:
        self.teams = resolve_teams(env, teams)
        agents = self.teams.get(learner)
        if agents is None or len(agents) != 1:
            raise TeamSpecError(
                f"the gymnasium view needs a learner team of one agent; team "
                f"{learner!r} has {agents}"
            )
        self.agent = agents[0]
        self.learner = learner
        self.pool = opponents
        self.deterministic_opponents = deterministic_opponents
        self.check_finite = check_finite
        self.copy = EnvCopy(env, self.teams, learner, outcome, check_finite=check_finite)
        self.observation_space = team_space(env, agents, "observation")
        self.action_space = team_space(env, agents, "action")
        self.render_mode = getattr(env, "render_mode", None)
        self._zero = zeros_like_space(self.observation_space)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.copy.set_opponents(self.pool)
        if seed is not None:  # seeded resets make the opponents' noise reproducible too
            for i, (_, opp) in enumerate(self.copy.opponents.values()):
                reseed = getattr(opp, "seed", None)
                if callable(reseed):
                    reseed(seed + 1 + i)
        self.copy.reset(seed=seed, options=options)
        return self._obs(), dict(self.copy.infos.get(self.agent, {}))

    def _opponent_actions(self) -> dict[str, Any]:
        """Agent -> action of every living opponent agent, ONE act() call per opponent."""
        m = self.copy
        batch = OpponentBatch[str]()
        for _, agent, opp in m.opponent_agents():
            batch.add(agent, opp, m.obs[agent], self.deterministic_opponents)
        return dict(batch.act(self._check_rows if self.check_finite else None))

    def _check_rows(self, rows: np.ndarray, agents: Sequence[str]) -> None:
        for agent, row in zip(agents, rows):
            self._check(agent, row)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        m = self.copy
        out = m.step({**self._opponent_actions(), self.agent: action})
        reward = float(out.rewards.get(self.agent, 0.0))
        final_obs = m.obs.get(self.agent, self._zero)
        # The learner left before the others: play the episode out to know who won.
        while not out.done and self.agent not in m.alive:
            out = m.step(self._opponent_actions())
        info = dict(m.infos.get(self.agent, {}))
        if not out.done:
            return self._obs(), reward, False, False, info
        info["outcome"] = m.outcome_info(self.agent, out.winner)
        truncated = out.truncated.get(self.agent, False)
        obs = np.asarray(final_obs).astype(self._zero.dtype, copy=False)
        self._check(self.agent, obs)
        return obs, reward, not truncated, truncated, info

    def _obs(self) -> np.ndarray:
        m = self.copy
        obs = m.obs[self.agent] if self.agent in m.alive else self._zero
        obs = np.asarray(obs, dtype=self._zero.dtype)
        self._check(self.agent, obs)
        return obs

    def _check(self, agent: str, obs: np.ndarray) -> None:
        if self.check_finite and not all_finite(obs):
            raise EnvError(f"observation of {agent} is {nonfinite_kind(obs)} {self.copy.at()}")

    def render(self) -> Any:
        return self.copy.env.render()

    def close(self) -> None:
        self.copy.env.close()
