"""One ``act()`` per distinct opponent: the batching every stepping loop shares.

In one step many opponent agents may be played by the same opponent (the same frozen
version picked in several env copies, or a team of several agents sharing one policy).
:class:`OpponentBatch` collects who is to act this step, with their observations, and calls
each distinct opponent once on the stacked rows. :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv`,
:class:`~spwrap.env.vec.gym_view.SelfPlayEnv` and the evaluation engine's matches use it; the
batched core (:class:`~spwrap.env.vec.batched.BatchedSelfPlayVecEnv`) keeps a vectorised form of the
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

from spwrap.env.copies import all_finite
from spwrap.plugins.envpack import Opponent

K = TypeVar("K", bound=Hashable)

#: Called with the stacked observations of one act() call and the keys of its rows when
#: they hold a NaN or inf; it raises the error that names the first bad row.
NonFinite = Callable[[np.ndarray, Sequence[K]], None]


class EpisodeNoise:
    """A shared policy that samples with one episode's own generator.

    Evaluation gives each (episode, player) of a stochastic match one of these, so that an
    episode's sampled actions depend only on its match and index, not on which other
    episodes share the batch (nor on the worker that plays it). :class:`OpponentBatch`
    still makes one ``act()`` per shared policy: it passes the rows' generators along, for
    a policy whose ``act`` takes ``rngs`` (:class:`~spwrap.policies.frozen.FrozenPolicy`).

    Args:
        policy: the shared policy, with ``act(obs, deterministic, rngs=...)``.
        rng: this episode's generator.
    """

    def __init__(self, policy: Opponent, rng: np.random.Generator) -> None:
        self.policy = policy
        self.rng = rng

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        rngs = None if deterministic else [self.rng] * len(obs)
        return self.policy.act(obs, deterministic, rngs=rngs)  # type: ignore[call-arg]


@dataclass
class ActGroup(Generic[K]):
    """The agents one opponent acts for in one call: their keys and observations (and,
    for a shared policy sampling per episode, each row's generator)."""

    opponent: Opponent
    deterministic: bool
    keys: list[K] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)
    rngs: list[np.random.Generator] | None = None


class OpponentBatch(Generic[K]):
    """The opponent agents of one step, grouped by the opponent that acts for them.

    Keys are whatever the caller needs to route the actions back (``(copy, agent)``, or an
    agent id); an opponent is one group per ``deterministic`` flag (evaluation mixes
    deterministic and stochastic matches in one step). Groups and their rows keep the order
    in which they were added, so the actions, and the noise each opponent draws, are the
    same for the same sequence of :meth:`add` calls.
    """

    def __init__(self) -> None:
        self.groups: dict[tuple[int, bool, bool], ActGroup[K]] = {}

    def add(self, key: K, opponent: Opponent, obs: np.ndarray, deterministic: bool) -> None:
        """``opponent`` is to act for ``key``, which observes ``obs``."""
        rng = None
        if isinstance(opponent, EpisodeNoise):  # grouped by its shared policy
            rng = opponent.rng
            opponent = opponent.policy
        sampled = rng is not None and not deterministic
        gk = (id(opponent), deterministic, sampled)
        group = self.groups.get(gk)
        if group is None:
            group = self.groups[gk] = ActGroup(opponent, deterministic)
            if sampled:
                group.rngs = []
        group.keys.append(key)
        group.rows.append(obs)
        if group.rngs is not None:
            assert rng is not None
            group.rngs.append(rng)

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
            if group.rngs is None:
                acts = group.opponent.act(obs, deterministic=group.deterministic)
            else:
                acts = group.opponent.act(  # type: ignore[call-arg]
                    obs, deterministic=group.deterministic, rngs=group.rngs
                )
            actions.update(zip(group.keys, acts))
        return actions
