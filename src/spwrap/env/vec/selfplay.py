"""SelfPlayVecEnv: a PettingZoo ParallelEnv as a Stable-Baselines3 VecEnv for one team.

Each learner-team agent in each of the E env copies is one slot of the VecEnv (parameter
sharing: ``num_envs = E * len(learner agents)``). Every other team is played by an opponent
from an :class:`~spwrap.env.copies.OpponentSource`; all agents that one opponent plays, across all
copies, are acted for in ONE batched call per step.

Example:
    >>> from spwrap import SelfPlayVecEnv, TeamSpec, RandomOpponent  # doctest: +SKIP
    >>> from spwrap.env.copies import FixedOpponents
    >>> venv = SelfPlayVecEnv([make_env] * 8, TeamSpec({"pred": "adversary_*", "prey": "agent_*"}),
    ...                       learner="pred", opponents=FixedOpponents({"prey": bot}))
    >>> PPO("MlpPolicy", venv).learn(10_000)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from spwrap.env.copies import (
    EnvCopy,
    OpponentSource,
    all_finite,
    describe_exception,
    first_nonfinite_row,
    nonfinite_kind,
    resolve_teams,
    team_space,
    zeros_like_space,
)
from spwrap.env.opponents import OpponentBatch
from spwrap.env.teams import OutcomeRule, TeamSpec, higher_return
from spwrap.env.vec.base import Switch, TeamVecEnv, check_switch
from spwrap.errors import ConfigError, EnvError, SpwrapError


class SelfPlayVecEnv(TeamVecEnv):
    """An SB3 VecEnv over E copies of a ParallelEnv, training one team against opponents.

    Args:
        env_fns: one factory per env copy, each returning a new ParallelEnv.
        teams: a TeamSpec, or team -> agent ids.
        learner: the team that learns.
        opponents: where the opponents of the other teams come from.
        outcome: decides the winner of a finished episode.
        switch: ``"episode"``: each copy picks new opponents at each of its resets;
            ``"rollout"``: all copies pick new ones when :meth:`resample_opponents` is called
            (the trainer calls it at each rollout start).
        deterministic_opponents: opponents act deterministically (final testing) instead of
            stochastically (training, the thesis default).
        check_finite: stop with an :class:`~spwrap.errors.EnvError` naming the agent, step and
            copy when an observation or reward is NaN or infinite (one ``np.isfinite`` per
            step over the batched observations; rewards in :meth:`EnvCopy.step`).
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], ParallelEnv]],
        teams: TeamSpec | dict[str, list[str]],
        learner: str,
        opponents: OpponentSource,
        outcome: OutcomeRule = higher_return,
        switch: Switch = "episode",
        deterministic_opponents: bool = False,
        check_finite: bool = True,
    ) -> None:
        if not env_fns:
            raise ConfigError("SelfPlayVecEnv needs at least one env factory")
        check_switch(switch)
        envs = []
        for c, fn in enumerate(env_fns):
            try:
                envs.append(fn())
            except SpwrapError:
                raise
            except Exception as exc:
                raise EnvError(
                    f"the env factory of copy {c} raised {describe_exception(exc)}"
                ) from exc
        resolved = resolve_teams(envs[0], teams)
        self._learn(resolved, learner, opponents, switch, deterministic_opponents, check_finite)
        self.matches = [
            EnvCopy(env, self.teams, learner, outcome, where=f"copy {c}", check_finite=check_finite)
            for c, env in enumerate(envs)
        ]
        self.k = len(self.learner_agents)
        obs_space = team_space(envs[0], self.learner_agents, "observation")
        act_space = team_space(envs[0], self.learner_agents, "action")
        for agents in self.teams.values():
            team_space(envs[0], agents, "observation")
            team_space(envs[0], agents, "action")
        self.render_mode = getattr(envs[0], "render_mode", None)
        super().__init__(len(envs) * self.k, obs_space, act_space)
        self._zero_obs = zeros_like_space(obs_space)
        self._t0 = time.time()

    # --- opponents ----------------------------------------------------------------------
    def resample_opponents(self, indices: Iterable[int] | None = None) -> None:
        """Pick new opponents for the given copies (all by default), effective immediately."""
        for c in range(len(self.matches)) if indices is None else indices:
            self.matches[c].set_opponents(self.pool)

    def _opponent_actions(self) -> list[dict[str, Any]]:
        """Actions of every living opponent agent, per copy: ONE act() call per distinct
        opponent across all copies (:class:`~spwrap.env.opponents.OpponentBatch`)."""
        batch = OpponentBatch[tuple[int, str]]()
        for c, m in enumerate(self.matches):
            for _, agent, opp in m.opponent_agents():
                batch.add((c, agent), opp, m.obs[agent], self.deterministic_opponents)
        per_copy: list[dict[str, Any]] = [{} for _ in self.matches]
        for (c, agent), act in batch.act(self._nonfinite if self.check_finite else None).items():
            per_copy[c][agent] = act
        return per_copy

    # --- VecEnv API ---------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        for c, m in enumerate(self.matches):
            m.set_opponents(self.pool)
            m.reset(seed=self._seeds[c], options=self._options[c])  # copy c: seed + c
        self._reset_seeds()
        self._reset_options()
        return self._observations()

    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        per_copy = self._opponent_actions()
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for c, m in enumerate(self.matches):
            act = per_copy[c]
            base = c * self.k
            for j, agent in enumerate(self.learner_agents):
                act[agent] = actions[base + j]
            out = m.step(act)
            for j, agent in enumerate(self.learner_agents):
                rewards[base + j] = out.rewards.get(agent, 0.0)
                infos[base + j] = m.infos.get(agent, {}).copy()
            if out.done:
                for j, agent in enumerate(self.learner_agents):
                    slot = base + j
                    dones[slot] = True
                    info = infos[slot]
                    final = info["terminal_observation"] = out.final_obs.get(agent, self._zero_obs)
                    if self.check_finite and not all_finite(np.asarray(final)):
                        self._nonfinite(np.asarray(final)[None], [(c, agent)])
                    info["TimeLimit.truncated"] = out.truncated.get(agent, False)
                    info["outcome"] = m.outcome_info(agent, out.winner)
                    info["is_success"] = out.winner == self.learner
                    info["episode"] = {
                        "r": m.returns.get(agent, 0.0),
                        "l": m.length,
                        "t": round(time.time() - self._t0, 6),
                    }
                if self.switch == "episode":
                    m.set_opponents(self.pool)
                m.reset()
        return self._observations(), rewards, dones, infos

    def _observations(self) -> np.ndarray:
        rows = []
        for m in self.matches:
            for agent in self.learner_agents:
                rows.append(m.obs[agent] if agent in m.alive else self._zero_obs)
        obs = np.stack(rows).astype(self.observation_space.dtype, copy=False)
        if self.check_finite and not all_finite(obs):
            k = self.k
            self._nonfinite(obs, [(i // k, self.learner_agents[i % k]) for i in range(len(obs))])
        return obs

    def _nonfinite(self, rows: np.ndarray, members: Sequence[tuple[int, str]]) -> None:
        """Raise the EnvError naming the first (copy, agent) of ``members`` whose row of
        ``rows`` is not finite (called only once a check over all of them failed)."""
        i = first_nonfinite_row(rows)
        if i is None:
            return
        c, agent = members[i]
        raise EnvError(
            f"observation of {agent} is {nonfinite_kind(rows[i])} {self.matches[c].at()}"
        )

    def close(self) -> None:
        for m in self.matches:
            m.env.close()

    def _copies(self, indices: VecEnvIndices) -> list[int]:
        return [i // self.k for i in self._get_indices(indices)]

    def _on_envs(self, fn: Callable[[Any], Any], indices: VecEnvIndices) -> list[Any]:
        return [fn(self.matches[c].env) for c in self._copies(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for c in sorted(set(self._copies(indices))):
            setattr(self.matches[c].env, attr_name, value)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [m.env.render() for m in self.matches]
