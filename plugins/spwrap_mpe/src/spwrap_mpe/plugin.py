"""Registers the ``mpe_tag`` env pack through the ``spwrap`` entry point group."""

from __future__ import annotations

from spwrap.envpack import EnvPack
from spwrap.hookspecs import hookimpl
from spwrap.teams import TeamSpec
from spwrap_mpe.tag import MpeTagParams, TagEpisode, make_tag_env


class MpeTagPack(EnvPack):
    """MPE simple_tag, predators (``adversary_*``) against prey (``agent_*``)."""

    name = "mpe_tag"
    Params = MpeTagParams
    doc = "mpe2 simple_tag_v3 with the thesis' episode rules (1 vs 1, continuous, 1000 steps)"

    def make_env(self, params: MpeTagParams, render_mode: str | None = None) -> TagEpisode:
        return make_tag_env(params, render_mode=render_mode)

    def team_spec(self, params: MpeTagParams) -> TeamSpec:
        return TeamSpec({"predator": "adversary_*", "prey": "agent_*"})


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    return [MpeTagPack()]
