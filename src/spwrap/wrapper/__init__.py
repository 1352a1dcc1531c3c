"""The library face: :class:`SelfPlayWrapper` for a training loop of your own
(:mod:`.selfplay_wrapper`), the VecEnv of each of its teams (:mod:`.vec_env`) and its SB3
callback (:mod:`.callback`)."""

from __future__ import annotations

from spwrap.wrapper.selfplay_wrapper import (
    SelfPlayWrapper,
)

__all__ = [
    "SelfPlayWrapper",
]
