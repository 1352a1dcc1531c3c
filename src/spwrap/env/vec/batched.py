"""BatchedSelfPlayVecEnv: self-play over a pack's batched core (no Python loop over copies).

The same contract as :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv` (slots, batched opponents,
masking, SB3 auto-reset, ``outcome`` infos), but the env is one
:class:`~spwrap.plugins.envpack.BatchedEnv` that steps all B copies with array operations. spwrap uses
it automatically when an env pack offers ``make_batched_env``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from spwrap.env.copies import (
    OpponentSource,
    all_finite,
    call_env,
    describe_exception,
    nonfinite_kind,
    outcome_record,
    space_shape,
)
from spwrap.env.teams import TeamSpec
from spwrap.env.vec.base import Switch, TeamVecEnv, check_switch
from spwrap.errors import EnvError, TeamSpecError
from spwrap.plugins.envpack import BatchedEnv, Opponent, agent_observation_spaces

_NO_COPIES = np.zeros(0, dtype=np.intp)


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` as the slice it spans when it is a run of consecutive indices (basic indexing
    picks the same elements without fancy indexing's cost), else ``idx`` itself."""
    if len(idx) and (np.diff(idx) == 1).all():
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def _index(copies: np.ndarray, agents: np.ndarray) -> Any:
    """The index of ``agents`` in ``copies`` of a ``(B, N, ...)`` array: two slices where both
    are runs of consecutive indices, else ``np.ix_(copies, agents)``."""
    rows, cols = _as_slice(copies), _as_slice(agents)
    if isinstance(rows, slice) and isinstance(cols, slice):
        return rows, cols
    return np.ix_(copies, agents)


class BatchedSelfPlayVecEnv(TeamVecEnv):
    """An SB3 VecEnv over a batched env, training one team against opponents.

    Args:
        env: the batched env of B copies.
        teams: a TeamSpec, or team -> agent ids.
        learner: the team that learns.
        opponents: where the opponents of the other teams come from.
        switch: ``"episode"`` or ``"rollout"`` (see :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv`).
        deterministic_opponents: opponents act deterministically.
        check_finite: stop with an :class:`~spwrap.errors.EnvError` naming the agent, step and
            copy when an observation or reward is NaN or infinite (one ``np.isfinite`` per
            step over the whole ``(B, N, ...)`` arrays).
    """

    def __init__(
        self,
        env: BatchedEnv,
        teams: TeamSpec | dict[str, list[str]],
        learner: str,
        opponents: OpponentSource,
        switch: Switch = "episode",
        deterministic_opponents: bool = False,
        check_finite: bool = True,
    ) -> None:
        check_switch(switch)
        spec = teams if isinstance(teams, TeamSpec) else TeamSpec(teams)
        resolved = spec.resolve(env.agents)
        self._learn(resolved, learner, opponents, switch, deterministic_opponents, check_finite)
        self.env = env
        index = {a: i for i, a in enumerate(env.agents)}
        self.idx = {t: np.array([index[a] for a in ags]) for t, ags in self.teams.items()}
        self.learner_idx = self.idx[learner]
        self._learner_at = _as_slice(self.learner_idx)
        self.k = len(self.learner_agents)
        self.B = env.n_copies
        self.render_mode = None
        # a team's own row length where the core pads rows (None: the whole row)
        own = agent_observation_spaces(env)
        self._width: dict[str, int | None] = {}
        for t, ix in self.idx.items():
            space = own[ix[0]]
            if any(own[i] != space for i in ix):
                raise TeamSpecError(
                    f"team {t!r} mixes observation spaces in the batched core "
                    f"({', '.join(str(own[i]) for i in ix)}); a team's agents must observe alike"
                )
            self._width[t] = None if space == env.observation_space else space_shape(space)[0]
        super().__init__(self.B * self.k, own[self.learner_idx[0]], env.action_space)
        self.opponents: list[dict[str, tuple[str, Opponent]]] = [{} for _ in range(self.B)]
        self._groups: dict[str, list[tuple[Opponent, Any]]] | None = None
        self._action_shape = space_shape(self.action_space)
        n = len(env.agents)
        self.obs = np.zeros((self.B, n, *space_shape(env.observation_space)), np.float32)
        self.final_obs = np.zeros_like(self.obs)
        self.alive = np.ones((self.B, n), dtype=bool)
        self.terminated = np.zeros((self.B, n), dtype=bool)
        self.returns = np.zeros((self.B, n))
        self.lengths = np.zeros(self.B, dtype=np.int64)
        self._t0 = time.time()

    # --- opponents ----------------------------------------------------------------------
    def _pick(self, copies: Iterable[int]) -> None:
        for c in copies:
            self.opponents[c] = {t: self.pool.pick(t) for t in self.teams if t != self.learner}
        self._groups = None

    def resample_opponents(self, indices: Iterable[int] | None = None) -> None:
        """Pick new opponents for the given copies (all by default), effective immediately."""
        self._pick(range(self.B) if indices is None else indices)

    def _opponent_groups(self) -> dict[str, list[tuple[Opponent, Any]]]:
        """Per opponent team: (opponent, the index of the copies it plays and the team's
        agents: an ``np.ix_``, or slices where both are runs), rebuilt only after a pick.

        The rule of :class:`~spwrap.env.opponents.OpponentBatch` (ONE ``act()`` per distinct
        opponent), in the form a batched core needs: the observations are already one
        ``(B, N, *obs)`` array, so a group is an index of copies that slices its rows out
        (``np.ix_``) and writes its actions back in one assignment, and the groups change
        only when opponents are picked, not every step. Collecting rows agent by agent as
        OpponentBatch does would put back the Python loop over copies this env removes.
        """
        if self._groups is None:
            groups: dict[str, list[tuple[Opponent, Any]]] = {}
            for team in self.teams:
                if team == self.learner:
                    continue
                by_id: dict[int, tuple[Opponent, list[int]]] = {}
                for c in range(self.B):
                    opp = self.opponents[c][team][1]
                    by_id.setdefault(id(opp), (opp, []))[1].append(c)
                idx = self.idx[team]
                groups[team] = [(opp, _index(np.array(cs), idx)) for opp, cs in by_id.values()]
            self._groups = groups
        return self._groups

    # --- VecEnv API ---------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        self._pick(range(self.B))
        self.lengths[:] = 0
        self.obs = self._checked_obs(
            self._call("reset()", self.env.reset, seed=self._seeds[0]), "reset()"
        )
        self.alive[:] = True
        self.terminated[:] = False
        self.returns[:] = 0.0
        self._reset_seeds()
        self._reset_options()
        return self._learner_obs()

    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        shape = self._action_shape
        acts = np.zeros((self.B, len(self.env.agents), *shape), dtype=self.action_space.dtype)
        acts[:, self._learner_at] = np.asarray(actions).reshape(self.B, self.k, *shape)
        for team, groups in self._opponent_groups().items():
            width = self._width[team]
            for opp, at in groups:
                rows = self.obs[at] if width is None else self.obs[at][..., :width]
                rows = np.ascontiguousarray(rows)  # (a slice's rows as np.ix_'s)
                out = opp.act(
                    rows.reshape(-1, *rows.shape[2:]),
                    deterministic=self.deterministic_opponents,
                )
                acts[at] = np.asarray(out).reshape(rows.shape[:2] + shape)
        out = self._call("step()", self.env.step, acts)
        if not isinstance(out, (tuple, list)) or len(out) != 5:
            got = f"{len(out)} values" if isinstance(out, (tuple, list)) else type(out).__name__
            raise EnvError(
                f"the batched core's step() returned {got}, not the 5 of (observations,"
                f" rewards, terminated, truncated, winner codes)"
            )
        obs, rew, term, trunc, winner = out
        all_alive = np.count_nonzero(self.alive) == self.alive.size
        self.lengths += 1 if all_alive else self.alive.any(axis=1)
        obs = self._checked_obs(obs, "step()")
        rew = np.asarray(rew)
        if rew.shape != self.alive.shape:
            raise EnvError(
                f"the batched core's step() returned rewards of shape {rew.shape}, "
                f"not {self.alive.shape} (copies, agents)"
            )
        # np.where(alive, rew, 0.0), which is a copy of rew in that dtype where all are alive
        rew = rew.astype(np.result_type(rew, 0.0)) if all_alive else np.where(self.alive, rew, 0.0)
        if self.check_finite and not all_finite(rew):
            self._nonfinite("reward", rew)
        self.returns += rew
        ended = self.alive & (term | trunc)
        if np.count_nonzero(ended):
            self.final_obs[ended] = obs[ended]
            self.terminated[ended] = term[ended]
            self.alive &= ~ended
            done_copies = np.flatnonzero(~self.alive.any(axis=1))
        else:  # every copy kept an agent alive (copies without one were reset last step)
            done_copies = _NO_COPIES
        self.obs = obs
        rewards = rew[:, self._learner_at].reshape(-1).astype(np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for c in done_copies:
            self._finish(int(c), winner, dones, infos)
        if len(done_copies):
            mask = np.zeros(self.B, dtype=bool)
            mask[done_copies] = True
            if self.switch == "episode":
                self._pick(done_copies)
            self.lengths[done_copies] = 0
            self.obs = self._checked_obs(
                self._call("reset_copies()", self.env.reset_copies, mask), "reset_copies()"
            )
            self.alive[done_copies] = True
            self.terminated[done_copies] = False
            self.returns[done_copies] = 0.0
        return self._learner_obs(), rewards, dones, infos

    # --- env faults -----------------------------------------------------------------------
    def _call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        return call_env(f"{what} of its batched core of {self.B} copies", fn, *args, **kwargs)

    def _checked_obs(self, obs: Any, what: str) -> np.ndarray:
        """``obs`` as float32 ``(B, N, *obs)``, its shape checked, and (with ``check_finite``)
        its values: one ``np.isfinite`` over the whole array."""
        try:
            arr = np.asarray(obs, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise EnvError(
                f"the batched core's {what} returned observations that are not an "
                f"array of numbers: {describe_exception(exc)}"
            ) from None
        if arr.shape != self.obs.shape:
            raise EnvError(
                f"the batched core's {what} returned observations of shape "
                f"{arr.shape}, not {self.obs.shape} (copies, agents, "
                f"*observation_space.shape)"
            )
        if self.check_finite and not all_finite(arr):
            self._nonfinite("observation", arr)
        return arr

    def _nonfinite(self, what: str, arr: np.ndarray) -> None:
        """Raise the EnvError naming the first (copy, agent) of ``arr`` (B, N, ...) that holds
        a NaN or inf."""
        flat = arr.reshape(arr.shape[0], arr.shape[1], -1)
        c, n = (int(i) for i in np.argwhere(~np.isfinite(flat).all(axis=2))[0])
        step = int(self.lengths[c])
        at = f"at step {step}" if step else "after reset()"
        raise EnvError(
            f"{what} of {self.env.agents[n]} is {nonfinite_kind(flat[c, n])} {at} of copy {c}"
        )

    def _finish(
        self, c: int, winner: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]
    ) -> None:
        name = self.env.winner_names[int(winner[c])]
        team_returns = {t: float(self.returns[c, idx].mean()) for t, idx in self.idx.items()}
        labels = {t: label for t, (label, _) in self.opponents[c].items()}
        for j, a in enumerate(self.learner_idx):
            slot = c * self.k + j
            dones[slot] = True
            infos[slot] = {
                "terminal_observation": self.final_obs[c, a, : self._width[self.learner]].copy(),
                "TimeLimit.truncated": not bool(self.terminated[c, a]),
                "outcome": outcome_record(
                    self.learner,
                    name,
                    int(self.lengths[c]),
                    labels,
                    team_returns,
                    float(self.returns[c, a]),
                ),
                "is_success": name == self.learner,
                "episode": {
                    "r": float(self.returns[c, a]),
                    "l": int(self.lengths[c]),
                    "t": round(time.time() - self._t0, 6),
                },
            }

    def _learner_obs(self) -> np.ndarray:
        at = self._learner_at
        width = self._width[self.learner]
        rows = self.obs[:, at] if width is None else self.obs[:, at][..., :width]
        obs = rows * self.alive[:, at, None]
        return obs.reshape(self.num_envs, *rows.shape[2:]).astype(np.float32, copy=False)

    def close(self) -> None:
        close = getattr(self.env, "close", None)
        if callable(close):
            close()

    def _on_envs(self, fn: Callable[[Any], Any], indices: VecEnvIndices) -> list[Any]:
        result = fn(self.env)  # one env object behind every slot
        return [result for _ in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":  # batched cores do not render
            return [getattr(self.env, attr_name, None) for _ in self._get_indices(indices)]
        return super().get_attr(attr_name, indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.B)]
