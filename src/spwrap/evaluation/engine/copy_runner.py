"""Matches played in one env object per copy: the path of :class:`~.runner.MatchRunner` for
a pack without a batched core (or with ``batched=false``).

Every copy is a :class:`~spwrap.env.copies.EnvCopy` over its own ParallelEnv; all copies are
stepped together, with ONE ``act()`` per distinct policy per step across the copies
(:class:`~spwrap.env.opponents.OpponentBatch`), as :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv`
does in training. :func:`~.batched_runner.play_batched_episodes` is the same contract on a
pack's batched core.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.env.copies import EnvCopy, FixedOpponents, all_finite, nonfinite_kind
from spwrap.env.opponents import OpponentBatch
from spwrap.errors import EnvError
from spwrap.evaluation.engine.evalrun import EnvContext
from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchSpec, Player
from spwrap.plugins.envpack import Opponent

#: ``policy(player, episode seed, deterministic)``: the policy that plays ``player`` in an
#: episode reset with that seed (a reference's randomness is seeded by it, so an episode's
#: outcome never depends on which copy played it or what else was played; a version
#: ignores it).
PolicyFor = Callable[[Player, int, bool], Opponent]


def match_error(
    specs: Sequence[MatchSpec], slot: tuple[int, int] | None, exc: EnvError
) -> EnvError:
    """``exc`` with the match of ``slot`` ``(spec index, episode index)``: its versions and
    episode (``exc`` itself when the copy was playing none)."""
    if slot is None:
        return exc
    s = specs[slot[0]]
    several = len({p.run for p in s.players}) > 1
    names = " vs ".join(
        f"{p.team} {Path(p.run).name + '/' if several else ''}{p.version}" for p in s.players
    )
    return EnvError(f"{exc}, in the match {names}, episode {slot[1]} (seed {s.seed + slot[1]})")


@dataclass(frozen=True)
class EpisodesToPlay:
    """What a runner plays here, the one argument of :func:`play_episodes` and
    :func:`~.batched_runner.play_batched_episodes`: ``episodes`` (``(spec index, episode
    index)``, episode ``k`` reset with ``seed + k``) of ``specs`` on ``env``, each player
    acted for by ``policy``, in at most ``n_envs`` env copies; ``on_episode(done)`` as each
    episode ends."""

    env: EnvContext
    specs: Sequence[MatchSpec]
    episodes: Sequence[tuple[int, int]]
    policy: PolicyFor
    n_envs: int
    on_episode: Callable[[int], None] | None = None


def play_episodes(work: EpisodesToPlay) -> tuple[dict[int, dict[int, EpisodeOutcome]], int]:
    """Play ``work`` in one env object per copy, all copies stepped together; return spec
    index -> episode index -> outcome, and the env steps taken. Nothing is stored."""
    env, specs, policy, on_episode = work.env, work.specs, work.policy, work.on_episode
    queue = deque(work.episodes)
    new: dict[int, dict[int, EpisodeOutcome]] = {}
    check = env.check_finite
    copies: list[EnvCopy] = []
    try:
        for c in range(min(work.n_envs, len(queue))):
            copies.append(
                EnvCopy(
                    env.make_env(),
                    env.teams,
                    learner="",
                    outcome=env.outcome,
                    where=f"copy {c}",
                    check_finite=check,
                )
            )
    except BaseException:
        for m in copies:
            m.env.close()
        raise
    slots: list[tuple[int, int] | None] = [None] * len(copies)

    def in_match(c: int, exc: EnvError) -> EnvError:
        """``exc`` with the match copy ``c`` was playing: its versions and episode."""
        return match_error(specs, slots[c], exc)

    def start(c: int) -> None:
        if not queue:
            slots[c] = None
            return
        i, k = queue.popleft()
        s = specs[i]
        m = copies[c]
        m.set_opponents(
            FixedOpponents(
                {p.team: policy(p, s.seed + k, s.deterministic) for p in s.players},
                {p.team: p.version for p in s.players},
            )
        )
        slots[c] = (i, k)
        try:
            m.reset(seed=s.seed + k)
        except EnvError as exc:
            raise in_match(c, exc) from exc

    def nonfinite(obs: np.ndarray, keys: Sequence[tuple[int, str]]) -> None:
        """Raise the one-line error of the first row of ``obs`` with a NaN or inf."""
        for (c, a), row in zip(keys, obs):
            if not all_finite(row):
                raise in_match(
                    c, EnvError(f"observation of {a} is {nonfinite_kind(row)} {copies[c].at()}")
                )

    done = steps = 0
    try:
        for c in range(len(copies)):
            start(c)
        while any(sl is not None for sl in slots):
            batch = OpponentBatch[tuple[int, str]]()
            for c, m in enumerate(copies):
                sl = slots[c]
                if sl is None:
                    continue
                det = specs[sl[0]].deterministic
                for _, agent, opp in m.opponent_agents():
                    batch.add((c, agent), opp, m.obs[agent], det)
            actions: list[dict[str, Any]] = [{} for _ in copies]
            for (c, a), act in batch.act(nonfinite if check else None).items():
                actions[c][a] = act
            for c, m in enumerate(copies):
                sl = slots[c]
                if sl is None:
                    continue
                try:
                    out = m.step(actions[c])
                except EnvError as exc:
                    raise in_match(c, exc) from exc
                steps += 1
                if out.done:
                    assert out.result is not None
                    new.setdefault(sl[0], {})[sl[1]] = EpisodeOutcome(
                        out.winner, out.result.length, out.result.team_returns()
                    )
                    done += 1
                    if on_episode is not None:
                        on_episode(done)
                    start(c)
    finally:
        for m in copies:
            m.env.close()
    return new, steps
