"""simple_tag with the thesis' episode rules: a catch ends the episode, zero-sum reward.

``TagEpisode`` wraps an mpe2 simple_tag ParallelEnv. Each step it checks whether any
predator (``adversary_*``) touches any prey (``agent_*``), using the scenario's own collision
test. A catch terminates every agent (the predators win); reaching ``max_cycles`` truncates
every agent (the prey win). The final infos carry ``winner``. With ``reward="thesis"`` the
rewards are the thesis scheme (:func:`spwrap.env.rewards.thesis_rewards`); with ``"native"``
they are simple_tag's own shaped rewards.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv
from pydantic import Field

from spwrap.env.rewards import thesis_rewards
from spwrap.params import PluginParams
from spwrap_mpe import bots


class MpeTagParams(PluginParams):
    """Parameters of the ``mpe_tag`` pack (thesis settings by default)."""

    n_predators: int = Field(1, ge=1, description="number of adversaries (predators)")
    n_prey: int = Field(1, ge=1, description="number of good agents (prey)")
    num_obstacles: int = Field(0, ge=0, description="landmarks; the thesis used none")
    max_cycles: int = Field(1000, ge=1, description="steps before the prey win")
    continuous_actions: bool = Field(True, description="Box actions (Discrete(5) if false)")
    reward: Literal["thesis", "native"] = Field("thesis", description="reward scheme")
    end_on_catch: bool = Field(True, description="a catch ends the episode")
    bot_reaction: float = Field(
        bots.REACTION,
        gt=0,
        description="distance to the nearest predator below which the 'evasion' bot runs "
        "(it keeps still farther away)",
    )
    bot_speed: float = Field(
        bots.SPEED,
        gt=0,
        le=1,
        description="fraction of full thrust at which the 'evasion' bot runs",
    )
    bot_bound: float = Field(
        bots.BOUND,
        gt=0,
        description="half side of the square the 'evasion' bot keeps to (MPE has no walls)",
    )
    bot_lead: float = Field(
        bots.LEAD,
        ge=0,
        description="seconds ahead along the prey's velocity at which the 'pursuit' bot aims",
    )
    bot_noise: float = Field(
        bots.NOISE, ge=0, description="std of the scripted bots' direction noise when stochastic"
    )


class TagEpisode(ParallelEnv):
    """Predator-prey episode rules on top of an mpe2 simple_tag ParallelEnv.

    Args:
        env: the simple_tag ParallelEnv to wrap.
        reward: ``"thesis"`` or ``"native"``.
        end_on_catch: whether a catch ends the episode.
    """

    def __init__(self, env: ParallelEnv, reward: str = "thesis", end_on_catch: bool = True):
        self.env = env
        self.reward = reward
        self.end_on_catch = end_on_catch
        self.possible_agents = list(env.possible_agents)
        self.predators = [a for a in self.possible_agents if a.startswith("adversary")]
        self.prey = [a for a in self.possible_agents if not a.startswith("adversary")]
        self.metadata = dict(getattr(env, "metadata", {}))
        self.render_mode = getattr(env, "render_mode", None)
        self.agents: list[str] = []
        self._path: dict[str, list[np.ndarray]] = {}
        raw = env.unwrapped
        self._scenario = raw.scenario
        self._world = raw.world
        self._by_name = {a.name: a for a in self._world.agents}

    def observation_space(self, agent: str) -> gym.Space:
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> gym.Space:
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._path = {a: [] for a in self.possible_agents}
        self._record()
        return obs, infos

    def _record(self) -> None:
        for a in self.possible_agents:
            self._path[a].append(self._by_name[a].state.p_pos.copy())

    @property
    def trajectory(self) -> dict[str, np.ndarray]:
        """Agent -> ``(T + 1, 2)`` positions of the episode so far (row 0: the start)."""
        return {a: np.array(p).reshape(-1, 2) for a, p in self._path.items()}

    def caught(self) -> bool:
        """Whether any predator touches any prey now."""
        for p in self.predators:
            for q in self.prey:
                if self._scenario.is_collision(self._by_name[p], self._by_name[q]):
                    return True
        return False

    def step(self, actions: dict[str, Any]):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        self._record()
        caught = self.caught()
        time_up = any(truncs.values()) and not (caught and self.end_on_catch)
        ends = (caught and self.end_on_catch) or time_up or not self.env.agents
        if self.reward == "thesis":
            rewards = thesis_rewards(
                self.predators, self.prey, caught=caught and self.end_on_catch, time_up=time_up
            )
        rewards = {a: float(r) for a, r in rewards.items()}
        infos = {a: dict(infos.get(a, {})) for a in self.agents}
        if ends:
            won_by_catch = caught and self.end_on_catch
            terms = {a: won_by_catch for a in self.agents}
            truncs = {a: not won_by_catch for a in self.agents}
            if won_by_catch or time_up:
                winner = "predator" if won_by_catch else "prey"
                for a in self.agents:
                    infos[a]["winner"] = winner
            self.agents = []
        else:
            self.agents = list(self.env.agents)
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def state(self) -> np.ndarray:
        return self.env.state()

    @property
    def unwrapped(self) -> ParallelEnv:
        return self.env.unwrapped


def make_tag_env(params: MpeTagParams, render_mode: str | None = None) -> TagEpisode:
    """The ``mpe_tag`` ParallelEnv for ``params``."""
    from spwrap_mpe.simple_tag import simple_tag

    env = simple_tag().parallel_env(
        num_good=params.n_prey,
        num_adversaries=params.n_predators,
        num_obstacles=params.num_obstacles,
        max_cycles=params.max_cycles,
        continuous_actions=params.continuous_actions,
        render_mode=render_mode,
    )
    return TagEpisode(env, reward=params.reward, end_on_catch=params.end_on_catch)
