"""Registers the ``mpe_tag`` env pack through the ``spwrap`` entry point group."""

from __future__ import annotations

from typing import cast

from spwrap.plugins.envpack import BatchedEnv, EnvPack, ScriptedFactory
from spwrap.plugins.hookspecs import hookimpl
from spwrap.plugins.predator_prey import BotFactory, PredatorPreyPack, bot_knobs
from spwrap_mpe.batched import BatchedTag
from spwrap_mpe.bots import MpeBot
from spwrap_mpe.tag import MpeTagParams, TagEpisode, make_tag_env


class MpeTagPack(PredatorPreyPack):
    """MPE simple_tag, predators (``adversary_*``) against prey (``agent_*``)."""

    name = "mpe_tag"
    predators = "adversary_*"
    prey = "agent_*"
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

    def bot(self, params: MpeTagParams, mode: str) -> ScriptedFactory:
        """``pursuit`` (the predators' reference) or ``evasion`` (the prey's), with the
        ``bot_*`` knobs of ``params`` (:mod:`spwrap_mpe.bots`); either plays either team."""
        return BotFactory(
            MpeBot,
            mode,
            n_predators=params.n_predators,
            n_prey=params.n_prey,
            num_obstacles=params.num_obstacles,
            continuous=params.continuous_actions,
            **bot_knobs(params),
        )


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``mpe_tag`` env pack."""
    return [MpeTagPack()]
