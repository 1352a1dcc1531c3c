"""A tiny deterministic predator-prey env for tests and examples: tag on a line.

Predators start at the left end of a segment of length ``size``, prey at the right end; each
step every agent moves by its action (Discrete: left/stay/right by one unit; Box: a move in
[-1, 1]). A prey is caught when a predator is within 0.5 of it. With ``leave=True`` a caught
prey leaves the episode (the others go on) and the episode ends when every prey is caught;
otherwise the first catch ends it. At ``max_cycles`` the prey win.

Observations are asymmetric on purpose: a predator sees its position, every prey's position,
the time fraction and a bias (``n_prey + 3`` values); a prey sees its position, every
predator's position and the time fraction (``n_predators + 2`` values). Reward: the thesis
scheme (:func:`spwrap.env.rewards.thesis_rewards`).
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv
from pydantic import Field

from spwrap.env.copies import space_shape
from spwrap.env.rewards import thesis_rewards
from spwrap.env.teams import TeamSpec
from spwrap.params import PluginParams
from spwrap.plugins.envpack import EnvPack
from spwrap.plugins.hookspecs import hookimpl


class ToyTag(ParallelEnv):
    """Tag on a line; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "name": "toy_tag_v0", "is_parallelizable": True}

    def __init__(
        self,
        n_predators: int = 1,
        n_prey: int = 1,
        size: int = 6,
        max_cycles: int = 20,
        continuous: bool = False,
        leave: bool = False,
        randomize: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.n_predators, self.n_prey = n_predators, n_prey
        self.size, self.max_cycles = float(size), max_cycles
        self.continuous, self.leave, self.randomize = continuous, leave, randomize
        self.render_mode = render_mode
        self.predators = [f"predator_{i}" for i in range(n_predators)]
        self.prey = [f"prey_{i}" for i in range(n_prey)]
        self.possible_agents = self.predators + self.prey
        self.agents: list[str] = []
        self.pos: dict[str, float] = {}
        self.t = 0
        self.np_random = np.random.default_rng()

    @functools.cache  # noqa: B019 - PettingZoo's idiom; one env object per copy
    def observation_space(self, agent: str) -> gym.Space:
        n = self.n_prey + 3 if agent.startswith("predator") else self.n_predators + 2
        return gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> gym.Space:
        if self.continuous:
            return gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        return gym.spaces.Discrete(3)

    def _obs(self, agent: str) -> np.ndarray:
        frac = self.t / self.max_cycles
        scale = self.size
        if agent.startswith("predator"):
            vals = [self.pos[agent]] + [self.pos[p] for p in self.prey] + [frac * scale, scale]
        else:
            vals = [self.pos[agent]] + [self.pos[p] for p in self.predators] + [frac * scale]
        return np.clip(np.asarray(vals, dtype=np.float32) / scale, 0.0, 1.0)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.t = 0
        if self.randomize:
            self.pos = {a: float(self.np_random.uniform(0, self.size)) for a in self.agents}
        else:
            self.pos = {a: 0.0 for a in self.predators} | {a: self.size for a in self.prey}
        return {a: self._obs(a) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        self.t += 1
        for a in self.agents:
            act = actions.get(a)
            if act is None:
                move = 0.0
            elif self.continuous:
                move = float(np.clip(np.asarray(act, dtype=np.float64).reshape(-1)[0], -1, 1))
            else:
                move = float(int(act) - 1)
            self.pos[a] = float(np.clip(self.pos[a] + move, 0.0, self.size))
        live_pred = [a for a in self.agents if a in self.predators]
        live_prey = [a for a in self.agents if a in self.prey]
        caught = [
            p for p in live_prey if any(abs(self.pos[p] - self.pos[q]) <= 0.5 for q in live_pred)
        ]
        remaining = [p for p in live_prey if p not in caught]
        ends_by_catch = bool(caught) and (not self.leave or not remaining)
        time_up = self.t >= self.max_cycles and not ends_by_catch
        rewards = thesis_rewards(live_pred, live_prey, caught=bool(caught), time_up=time_up)
        if caught and not ends_by_catch:  # prey that are still free survived this step
            rewards.update({p: 1.0 for p in remaining})
        obs = {a: self._obs(a) for a in self.agents}
        terms = {a: ends_by_catch or (self.leave and a in caught) for a in self.agents}
        truncs = {a: time_up for a in self.agents}
        infos: dict[str, dict[str, Any]] = {a: {} for a in self.agents}
        if ends_by_catch or time_up:
            winner = "predator" if ends_by_catch else "prey"
            infos = {a: {"winner": winner} for a in self.agents}
            self.agents = []
        else:
            self.agents = [a for a in self.agents if not terms[a]]
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        width = int(self.size * 10) + 10
        img = np.full((10, width, 3), 255, dtype=np.uint8)
        for a, x in self.pos.items():
            color = (200, 0, 0) if a in self.predators else (0, 0, 200)
            img[:, int(x * 10) : int(x * 10) + 10] = color
        return img

    def close(self) -> None:
        pass


def parallel_env(**kwargs: Any) -> ToyTag:
    """PettingZoo-style constructor: ``spwrap.builtin.toy.parallel_env(n_prey=2)``."""
    return ToyTag(**kwargs)


class ToyParams(PluginParams):
    n_predators: int = Field(1, ge=1, description="number of predators")
    n_prey: int = Field(1, ge=1, description="number of prey")
    size: int = Field(6, ge=1, description="length of the line")
    max_cycles: int = Field(20, ge=1, description="steps before the prey win")
    continuous: bool = Field(False, description="Box actions instead of Discrete(3)")
    leave: bool = Field(False, description="a caught prey leaves; the episode ends when all are")
    randomize: bool = Field(False, description="random start positions (seeded by reset)")


class ToyPack(EnvPack):
    """Tag on a line: a tiny deterministic predator-prey env for tests."""

    name = "toy"
    Params = ToyParams
    doc = "tiny deterministic tag on a line, for tests and examples"

    def make_env(self, params: ToyParams, render_mode: str | None = None) -> ToyTag:
        return ToyTag(**params.model_dump(), render_mode=render_mode)

    def team_spec(self, params: ToyParams) -> TeamSpec:
        return TeamSpec({"predator": "predator_*", "prey": "prey_*"})

    def scripted_opponents(self, params: ToyParams) -> dict[str, Any]:
        return {"still": lambda team, obs_space, act_space, seed: StillBot(act_space)}


class StillBot:
    """A scripted bot that never moves."""

    def __init__(self, action_space: gym.Space) -> None:
        self.action_space = action_space

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        if isinstance(self.action_space, gym.spaces.Discrete):
            return np.ones(len(obs), dtype=np.int64)
        return np.zeros((len(obs), *space_shape(self.action_space)), dtype=np.float32)


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    return [ToyPack()]
