"""One ``act()`` per distinct opponent: the batching every stepping loop shares.

In one step many opponent agents may be played by the same opponent (the same frozen
version picked in several env copies, or a team of several agents sharing one policy).
:class:`OpponentBatch` collects who is to act this step, with their observations, and calls
each distinct opponent once on the stacked rows. :class:`~spwrap.selfplay.SelfPlayVecEnv`,
:class:`~spwrap.gym_view.SelfPlayEnv` and the evaluation engine's matches use it; the
batched core (:class:`~spwrap.batched.BatchedSelfPlayVecEnv`) keeps a vectorised form of the
same rule (see its ``_opponent_groups``).

Example:
    >>> batch = OpponentBatch[tuple[int, str]]()  # doctest: +SKIP
    >>> for c, copy in enumerate(copies):
    ...     for _, agent, opp in copy.opponent_agents():
    ...         batch.add((c, agent), opp, copy.obs[agent])
    >>> actions = batch.act()  # {(copy, agent): action}
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from spwrap.envcopy import all_finite
from spwrap.envpack import Opponent

K = TypeVar("K", bound=Hashable)

#: Called with the stacked observations of one act() call and the keys of its rows when
#: they hold a NaN or inf; it raises the error that names the first bad row.
NonFinite = Callable[[np.ndarray, Sequence[K]], None]


@dataclass
class ActGroup(Generic[K]):
    """The agents one opponent acts for in one call: their keys and observations."""

    opponent: Opponent
    deterministic: bool
    keys: list[K] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)


class OpponentBatch(Generic[K]):
    """The opponent agents of one step, grouped by the opponent that acts for them.

    Keys are whatever the caller needs to route the actions back (``(copy, agent)``, or an
    agent id); an opponent is one group per ``deterministic`` flag (evaluation mixes
    deterministic and stochastic matches in one step). Groups and their rows keep the order
    in which they were added, so the actions, and the noise each opponent draws, are the
    same for the same sequence of :meth:`add` calls.
    """

    def __init__(self) -> None:
        self.groups: dict[tuple[int, bool], ActGroup[K]] = {}

    def add(self, key: K, opponent: Opponent, obs: np.ndarray, deterministic: bool) -> None:
        """``opponent`` is to act for ``key``, which observes ``obs``."""
        group = self.groups.get((id(opponent), deterministic))
        if group is None:
            group = self.groups[id(opponent), deterministic] = ActGroup(opponent, deterministic)
        group.keys.append(key)
        group.rows.append(obs)

    def act(self, nonfinite: NonFinite[K] | None = None) -> dict[K, np.ndarray]:
        """Key -> action: ONE ``act()`` call per group, on its stacked observations.

        Args:
            nonfinite: with it, each group's stacked observations are checked (one
                ``np.isfinite`` per group) and, when one holds a NaN or inf, it is called
                with them and the group's keys, before the opponent acts.
        """
        actions: dict[K, np.ndarray] = {}
        for group in self.groups.values():
            obs = np.stack(group.rows)
            if nonfinite is not None and not all_finite(obs):
                nonfinite(obs, group.keys)
            acts = group.opponent.act(obs, deterministic=group.deterministic)
            actions.update(zip(group.keys, acts))
        return actions
