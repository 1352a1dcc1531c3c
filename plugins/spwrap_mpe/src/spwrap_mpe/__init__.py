"""spwrap env pack ``mpe_tag``: MPE simple_tag (``mpe2.simple_tag_v4``, or ``_v3``
before mpe2 1.2: :mod:`spwrap_mpe.simple_tag`) as predator-prey.

Example:
    >>> import spwrap_mpe
    >>> env = spwrap_mpe.parallel_env(max_cycles=100)
    >>> obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

from typing import Any

from spwrap_mpe.tag import MpeTagParams, TagEpisode, make_tag_env

__all__ = ["MpeTagParams", "TagEpisode", "make_tag_env", "parallel_env"]


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> TagEpisode:
    """A ParallelEnv with the pack's settings; keyword arguments are :class:`MpeTagParams`."""
    return make_tag_env(MpeTagParams(**kwargs), render_mode=render_mode)
