"""Matches on a pack's batched core: the fast path of :class:`~.runner.MatchRunner`.

:func:`play_batched_episodes` has the contract of :func:`~.copy_runner.play_episodes` (the
episodes ``(spec index, episode index)`` of ``specs`` in ``n_envs`` env copies -> their
outcomes and the env steps), but the copies are the rows of ONE
:class:`~spwrap.plugins.envpack.BatchedEnv` (``EnvPack.make_batched_env``, wrapped in the run's
``env.wrappers`` when each has a batched equivalent) instead of one env object each.

What it keeps from the per-copy path, so that the two record the same outcome for the same
trajectory:

- episode ``k`` of a match resets its copy with ``seed + k``: copy ``i`` alone is reset with
  ``reset_copies(mask of i, seed + k - i)``, as the protocol seeds copy ``i`` of a reset with
  ``seed + i`` (what :class:`~spwrap_arena.batched.BatchedArena` does, and what makes its
  copy ``i`` the env ``ArenaEnv.reset(seed=seed + k)``);
- a finished copy takes the next queued episode in copy order, so the same episodes share
  a step as on the per-copy path;
- per step and team, ONE ``act()`` per distinct policy on the stacked rows of the living
  agents of the copies it plays (copy by copy, agents in team order), as
  :class:`~spwrap.env.opponents.OpponentBatch` does; an :class:`~spwrap.env.opponents.EpisodeNoise`
  (a stochastic match) is grouped by its shared policy and passes each row its episode's
  generator, so a stochastic episode draws the same noise whatever shares its batch;
- the outcome: the winner from the core's winner codes (``winner_names``), the length (the
  steps with a living agent), each team's mean return over its agents;
- with ``check_finite``, a NaN or inf observation of an agent about to act, or reward, is
  one :class:`~spwrap.errors.EnvError` line naming the agent, step, copy, the match's
  versions and the episode.

The two paths agree only within float tolerance (array operations over B copies against
one), so their matches are cached under different keys
(:meth:`~.evalrun.EnvContext.match_fingerprint`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from spwrap.env.batched.apply import wrapped_core
from spwrap.env.copies import all_finite, call_env, nonfinite_kind, space_shape
from spwrap.env.opponents import EpisodeNoise
from spwrap.errors import EnvError, RunStateError
from spwrap.evaluation.engine.copy_runner import EpisodesToPlay, PolicyFor, match_error
from spwrap.evaluation.engine.match_types import EpisodeOutcome
from spwrap.plugins.envpack import BatchedEnv, Opponent, agent_observation_spaces

if TYPE_CHECKING:
    from spwrap.evaluation.engine.evalrun import EnvContext
    from spwrap.evaluation.engine.match_types import MatchSpec


def _close(core: Any) -> None:
    close = getattr(core, "close", None)
    if callable(close):
        close()


def batched_core(env: EnvContext, n: int, notice: bool = True) -> BatchedEnv | None:
    """The pack's batched core of ``n`` copies in ``env.wrappers``; ``None`` when the pack
    has none or a wrapper has no batched equivalent (then, with ``notice``, the one-line
    notice training gives, once per process)."""
    return wrapped_core(env.pack, env.params, n, env.wrappers, notice)


def has_batched_core(env: EnvContext) -> bool:
    """Whether ``env``'s matches can be played on its pack's batched core."""
    core = batched_core(env, 1)
    if core is None:
        return False
    _close(core)
    return True


#: one act() call: (policy, deterministic, copy of each row, agent index of each row,
#: each row's generator or None)
_Group = tuple[Opponent, bool, np.ndarray, np.ndarray, list[np.random.Generator] | None]


def play_batched_episodes(
    work: EpisodesToPlay,
) -> tuple[dict[int, dict[int, EpisodeOutcome]], int]:
    """:func:`~.copy_runner.play_episodes` on the pack's batched core of ``min(n_envs, pending)``
    copies: spec index -> episode index -> outcome, and the env steps (one per copy and
    step of an episode). Nothing is stored."""
    env, n_envs = work.env, work.n_envs
    queue = deque(work.episodes)
    new: dict[int, dict[int, EpisodeOutcome]] = {}
    if not queue:
        return new, 0
    core = batched_core(env, min(n_envs, len(queue)), notice=False)
    if core is None:
        raise RunStateError(
            f"env pack {env.pack.name!r} has no batched core for these matches; "
            f"play them with batched=false"
        )
    try:
        return _play(env, core, work.specs, queue, work.policy, new, work.on_episode)
    finally:
        _close(core)


def _play(
    env: EnvContext,
    core: BatchedEnv,
    specs: Sequence[MatchSpec],
    queue: deque[tuple[int, int]],
    policy: PolicyFor,
    new: dict[int, dict[int, EpisodeOutcome]],
    on_episode: Callable[[int], None] | None,
) -> tuple[dict[int, dict[int, EpisodeOutcome]], int]:
    B, agents, check = int(core.n_copies), list(core.agents), env.check_finite
    index = {a: i for i, a in enumerate(agents)}
    idx = {t: np.array([index[a] for a in ags], dtype=np.int64) for t, ags in env.teams.items()}
    where = f"of the batched core of {B} copies"
    obs_shape = (B, len(agents), *space_shape(core.observation_space))
    own = agent_observation_spaces(core)
    widths = None
    if any(sp != core.observation_space for sp in own):
        widths = [space_shape(sp)[0] for sp in own]
    space = core.action_space
    act_shape = space_shape(space)
    # float64 holds a policy's float32 or float64 actions exactly, as the per-copy env gets them
    act_dtype = np.float64 if np.dtype(space.dtype).kind == "f" else space.dtype
    slots: list[tuple[int, int] | None] = [None] * B
    pols: list[dict[str, Opponent]] = [{} for _ in range(B)]
    alive = np.zeros((B, len(agents)), dtype=bool)
    returns = np.zeros((B, len(agents)))
    lengths = np.zeros(B, dtype=np.int64)
    obs = np.zeros(obs_shape, dtype=np.float32)
    groups: list[_Group] | None = None

    def at(c: int) -> str:
        n = int(lengths[c])
        return f"after reset() of copy {c}" if n == 0 else f"at step {n} of copy {c}"

    def checked(out: Any, what: str) -> np.ndarray:
        arr = np.asarray(out)
        if arr.shape != obs_shape:
            raise EnvError(
                f"the batched core's {what} returned observations of shape {arr.shape}, "
                f"not {obs_shape} (copies, agents, *observation_space.shape)"
            )
        return arr

    def start(c: int) -> None:
        nonlocal obs, groups
        groups = None
        if not queue:
            slots[c], pols[c] = None, {}
            alive[c] = False
            return
        i, k = queue.popleft()
        s = specs[i]
        pols[c] = {p.team: policy(p, s.seed + k, s.deterministic) for p in s.players}
        slots[c] = (i, k)
        mask = np.zeros(B, dtype=bool)
        mask[c] = True
        try:  # copy c of reset_copies(mask, seed) is seeded with seed + c
            out = call_env(f"reset_copies() of copy {c}", core.reset_copies, mask, s.seed + k - c)
        except EnvError as exc:
            raise match_error(specs, slots[c], exc) from exc
        obs = checked(out, "reset_copies()")
        alive[c] = True
        returns[c] = 0.0
        lengths[c] = 0

    def build() -> list[_Group]:
        """Per team, the copies' living agents grouped by the policy that acts for them."""
        out: list[_Group] = []
        for team, tidx in idx.items():
            by: dict[tuple[int, bool, bool], list[Any]] = {}
            for c in range(B):
                sl = slots[c]
                if sl is None:
                    continue
                det = specs[sl[0]].deterministic
                opp, rng = pols[c][team], None
                if isinstance(opp, EpisodeNoise):  # grouped by its shared policy
                    rng = None if det else opp.rng
                    opp = opp.policy
                g = by.setdefault((id(opp), det, rng is not None), [opp, det, [], [], []])
                for a in tidx:
                    if alive[c, a]:
                        g[2].append(c)
                        g[3].append(int(a))
                        g[4].append(rng)
            for opp, det, cs, ags, rngs in by.values():
                if cs:
                    sampled = rngs[0] is not None
                    out.append((opp, det, np.array(cs), np.array(ags), rngs if sampled else None))
        return out

    def nonfinite(what: str, arr: np.ndarray, cs: np.ndarray, ags: np.ndarray) -> None:
        flat = arr.reshape(len(arr), -1)
        r = int(np.flatnonzero(~np.isfinite(flat).all(axis=1))[0])
        c = int(cs[r])
        exc = EnvError(f"{what} of {agents[int(ags[r])]} is {nonfinite_kind(flat[r])} {at(c)}")
        raise match_error(specs, slots[c], exc)

    for c in range(B):
        start(c)
    done = steps = 0
    while any(sl is not None for sl in slots):
        if groups is None:
            groups = build()
        acts = np.zeros((B, len(agents), *act_shape), dtype=act_dtype)
        for opp, det, cs, ags, rngs in groups:
            rows = obs[cs, ags]
            if widths is not None:  # a team's own part of the core's padded rows
                rows = rows[:, : widths[ags[0]]]
            if check and not all_finite(rows):
                nonfinite("observation", rows, cs, ags)
            if rngs is None:
                out = opp.act(rows, deterministic=det)
            else:
                out = opp.act(rows, deterministic=det, rngs=rngs)  # type: ignore[call-arg]
            acts[cs, ags] = np.asarray(out).reshape(len(cs), *act_shape)
        res = call_env(f"step() {where}", core.step, acts)
        if not isinstance(res, (tuple, list)) or len(res) != 5:
            raise EnvError(
                f"the batched core's step() returned {type(res).__name__}, not the 5 of "
                f"(observations, rewards, terminated, truncated, winner codes)"
            )
        obs = checked(res[0], "step()")
        rew, term, trunc, winner = (np.asarray(x) for x in res[1:])
        if rew.shape != alive.shape:
            raise EnvError(
                f"the batched core's step() returned rewards of shape {rew.shape}, "
                f"not {alive.shape} (copies, agents)"
            )
        playing = alive.any(axis=1)
        lengths += playing
        steps += int(playing.sum())
        rew = np.where(alive, rew, 0.0)
        if check and not all_finite(rew):
            cs, ags = np.nonzero(~np.isfinite(rew))
            nonfinite("reward", rew[cs, ags], cs, ags)
        returns += rew
        ended = alive & (term | trunc)
        if ended.any():
            groups = None
            alive &= ~ended
        for c in map(int, np.flatnonzero(playing & ~alive.any(axis=1))):
            sl = slots[c]
            assert sl is not None
            team_returns = {
                t: sum(float(returns[c, a]) for a in tidx) / max(1, len(tidx))
                for t, tidx in idx.items()
            }
            name = core.winner_names[int(winner[c])]
            new.setdefault(sl[0], {})[sl[1]] = EpisodeOutcome(name, int(lengths[c]), team_returns)
            done += 1
            if on_episode is not None:
                on_episode(done)
            start(c)
    return new, steps
