"""The ``capture`` env pack, the ``recent_weighted`` sampler and their spwrap hooks.

spwrap imports this module through the entry point in ``pyproject.toml``::

    [project.entry-points.spwrap]
    capture = "spwrap_capture.plugin"

and calls the two ``@hookimpl`` functions below when it builds its registry; after that
``env=capture`` and ``sampler=recent_weighted`` work in every spwrap command.

Example:
    >>> pack = CapturePack()
    >>> params = pack.params({"n_red": 2, "n_blue": 3})
    >>> pack.team_spec(params).resolve(pack.make_env(params).possible_agents)
    {'red': ['red_0', 'red_1'], 'blue': ['blue_0', 'blue_1', 'blue_2']}
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from spwrap import EnvPack, EpisodeResult, SamplerSpec, ScriptedFactory, TeamSpec, hookimpl
from spwrap_capture.core import BatchedCapture
from spwrap_capture.env import CaptureEnv
from spwrap_capture.params import CaptureParams
from spwrap_capture.sampler import SPEC


class CapturePack(EnvPack):
    """Two-team grid capture the flag, ``n_red`` against ``n_blue``."""

    name: ClassVar[str] = "capture"
    Params: ClassVar[type[CaptureParams]] = CaptureParams
    doc: ClassVar[str] = (
        "grid capture the flag, red_* against blue_*: take the enemy flag "
        "home, avoid tags in the enemy half; a draw at max_cycles"
    )

    def make_env(self, params: CaptureParams, render_mode: str | None = None) -> CaptureEnv:
        """A new :class:`~spwrap_capture.env.CaptureEnv` for ``params``."""
        return CaptureEnv(render_mode=render_mode, **params.model_dump())

    def make_batched_env(self, params: CaptureParams, n: int) -> BatchedCapture:
        """``n`` copies as one :class:`~spwrap_capture.core.BatchedCapture` (spwrap's fast path)."""
        return BatchedCapture(n, **params.model_dump())

    def team_spec(self, params: CaptureParams) -> TeamSpec:
        """``red_*`` against ``blue_*``."""
        return TeamSpec({"red": "red_*", "blue": "blue_*"})

    def outcome(self, result: EpisodeResult) -> str | None:
        """The ``winner`` of the final infos, ``None`` being a draw.

        spwrap's default would settle a ``None`` by the higher return (the pickup rewards);
        the batched core says draw (``winner_names``), and both paths must agree.
        """
        for info in result.final_infos.values():
            if isinstance(info, dict) and "winner" in info:
                return info["winner"]
        return None

    def scripted_opponents(self, params: CaptureParams) -> dict[str, ScriptedFactory]:
        """``raider``: straight for the enemy flag, then straight home."""
        return {"raider": lambda team, obs_space, act_space, seed: Raider()}


class Raider:
    """Scripted bot: rows first, then forward to the enemy flag; back home once it carries it.

    Works for either team, since every agent sees the game in its own frame.
    """

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        obs = np.asarray(obs)
        dy = obs[:, 7] - obs[:, 1]  # enemy flag's y minus own y
        act = np.where(dy > 1e-6, 3, np.where(dy < -1e-6, 4, 1))
        return np.where(obs[:, 2] > 0.5, 2, act).astype(np.int64)


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``capture`` env pack."""
    return [CapturePack()]


@hookimpl
def spwrap_register_samplers() -> list[SamplerSpec]:
    """Register the ``recent_weighted`` sampler."""
    return [SPEC]
