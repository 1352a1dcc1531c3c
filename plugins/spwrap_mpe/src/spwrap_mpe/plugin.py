"""Registers the ``mpe_tag`` env pack through the ``spwrap`` entry point group."""

from __future__ import annotations

from typing import cast

import gymnasium as gym

from spwrap.env.teams import TeamSpec
from spwrap.plugins.envpack import BatchedEnv, EnvPack, Opponent, ScriptedFactory
from spwrap.plugins.hookspecs import hookimpl
from spwrap_mpe.batched import BatchedTag
from spwrap_mpe.bots import MpeBot
from spwrap_mpe.tag import MpeTagParams, TagEpisode, make_tag_env


class MpeTagPack(EnvPack):
    """MPE simple_tag, predators (``adversary_*``) against prey (``agent_*``)."""

    name = "mpe_tag"
    Params = MpeTagParams
    doc = (
        "mpe2 simple_tag (v3 or v4) with the thesis' episode rules (1 vs 1, continuous, 1000 steps)"
    )

    def make_env(self, params: MpeTagParams, render_mode: str | None = None) -> TagEpisode:
        """A new :class:`~spwrap_mpe.tag.TagEpisode` for ``params``."""
        return make_tag_env(params, render_mode=render_mode)

    def make_batched_env(self, params: MpeTagParams, n: int) -> BatchedEnv:
        """A :class:`~spwrap_mpe.batched.BatchedTag` of ``n`` copies for ``params``: the same
        episodes as :meth:`make_env`'s, step for step, with numpy array operations."""
        # the protocol declares plain mutable attributes: a cast, not a conversion
        return cast(BatchedEnv, BatchedTag(n, params))

    def team_spec(self, params: MpeTagParams) -> TeamSpec:
        """Predators ``adversary_*`` against prey ``agent_*``."""
        return TeamSpec({"predator": "adversary_*", "prey": "agent_*"})

    def scripted_opponents(self, params: MpeTagParams) -> dict[str, ScriptedFactory]:
        """``pursuit`` (the predators' reference) and ``evasion`` (the prey's), with the
        ``bot_*`` knobs of ``params`` (:mod:`spwrap_mpe.bots`); either plays either team."""

        def factory(mode: str) -> ScriptedFactory:
            def make(
                team: str, observation_space: gym.Space, action_space: gym.Space, seed: int
            ) -> Opponent:
                return MpeBot(
                    mode,
                    team,
                    n_predators=params.n_predators,
                    n_prey=params.n_prey,
                    num_obstacles=params.num_obstacles,
                    continuous=params.continuous_actions,
                    reaction=params.bot_reaction,
                    speed=params.bot_speed,
                    bound=params.bot_bound,
                    lead=params.bot_lead,
                    noise=params.bot_noise,
                    seed=seed,
                )

            return make

        return {"pursuit": factory("pursuit"), "evasion": factory("evasion")}

    def scripted_roles(self, params: MpeTagParams) -> dict[str, str]:
        """The team each scripted bot is the reference for: ``pursuit`` plays the predators,
        ``evasion`` the prey (so a gauntlet plays a prey version against ``pursuit`` and a
        predator version against ``evasion``, not against a bot playing the wrong role)."""
        return {"pursuit": "predator", "evasion": "prey"}


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``mpe_tag`` env pack."""
    return [MpeTagPack()]
