"""The SB3 callback of a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`: versions and self-play
outcomes during ``model.learn``.

``sp.callback(team, save_every=N)`` adds a version of the team every N timesteps of each
``learn`` call (the first at N, so ``learn(k * N)`` adds k), switches the opponents at each
rollout start with ``switch="rollout"``, stores episodes and picks at each rollout end, and
records to the model's logger (TensorBoard with ``tensorboard_log=``) under the trainer's
names for the same things (:data:`~spwrap.storage.run_writer.TB_KEYS`):

- ``selfplay/win_rate``, ``selfplay/draw_rate``, ``selfplay/mean_reward``,
  ``selfplay/mean_ep_length``, ``selfplay/episodes``: the episodes finished in the rollout;
- ``selfplay/elo``: the learner's online Elo after them; ``selfplay/round``: the team's turn;
- and what only the wrapper logs: ``selfplay/opponent_round/<team>``, the mean round of the
  opponent versions they played, ``selfplay/opponent_latest/<team>``, the share of them
  played by the newest version, and ``selfplay/versions``, the team's versions in the archive.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from spwrap.errors import ConfigError
from spwrap.policies.outcomes import summarize
from spwrap.policies.pool import ENSEMBLE_SEP, SCRIPTED_PREFIX
from spwrap.storage.archive import Archive
from spwrap.storage.run_writer import TB_KEYS
from spwrap.threads import one_blas_thread
from spwrap.wrapper.vec_env import WrapperVecEnv


class WrapperRun(Protocol):
    """What :class:`SelfPlayCallback` uses of the run it adds versions to: the public face of
    a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`."""

    @property
    def archive(self) -> Archive: ...

    @property
    def team_order(self) -> list[str]: ...

    def vec_env(self, team: str) -> WrapperVecEnv: ...

    def add_version(self, team: str, model: Any, round: int | None = None) -> str: ...

    def flush(self, team: str | None = None) -> None: ...

    def versions(self, team: str) -> list[str]: ...

    def elo(self, team: str) -> float: ...

    def current_round(self, team: str) -> int: ...


class SelfPlayCallback(BaseCallback):
    """Adds versions during ``learn`` and logs self-play outcomes (see the module).

    Args:
        wrapper: the wrapper whose ``vec_env(team)`` the model trains on.
        team: the team the model plays.
        save_every: timesteps between two added versions (``None``: add none).
        verbose: SB3's verbosity (1 prints each added version).
    """

    def __init__(
        self, wrapper: WrapperRun, team: str, save_every: int | None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.wrapper = wrapper
        self.team = team
        self.save_every = save_every
        self.added: list[str] = []
        self._outcomes: list[dict[str, Any]] = []
        self._start = 0
        self._saved = 0
        self._blas: Any = None

    def _on_training_start(self) -> None:
        env = self.model.get_env()
        while isinstance(env, VecEnvWrapper):
            env = env.venv
        if env is not self.wrapper.vec_env(self.team):
            raise ConfigError(
                f"sp.callback({self.team!r}) was given to a model that does not train on "
                f"sp.vec_env({self.team!r}); make the model with that VecEnv"
            )
        self._start = self.num_timesteps
        self._saved = 0
        self._blas = one_blas_thread()  # the opponents' numpy beside torch (spwrap.threads)

    def _on_training_end(self) -> None:
        if self._blas is not None:
            self._blas.restore_original_limits()
            self._blas = None

    def _on_rollout_start(self) -> None:
        venv = self.wrapper.vec_env(self.team)
        if venv.switch == "rollout":
            venv.resample_opponents()

    def _on_step(self) -> bool:
        venv = self.wrapper.vec_env(self.team)
        for i, done in enumerate(self.locals["dones"]):
            if done and i % venv.k == 0:
                self._outcomes.append(self.locals["infos"][i]["outcome"])
        if self.save_every is not None:
            due = (self.num_timesteps - self._start) // self.save_every
            while self._saved < due:
                vid = self.wrapper.add_version(self.team, self.model)
                self.added.append(vid)
                self._saved += 1
                if self.verbose:
                    print(f"selfplay: added {vid} at {self.num_timesteps} timesteps")
        return True

    def _on_rollout_end(self) -> None:
        self.wrapper.flush(self.team)
        self._log()

    def _log(self) -> None:
        outcomes, self._outcomes = self._outcomes, []
        self.logger.record("selfplay/versions", len(self.wrapper.versions(self.team)))
        self.logger.record("selfplay/round", self.wrapper.current_round(self.team))
        if not outcomes:
            return
        m = dict(summarize(outcomes, self.team)) | {"elo": self.wrapper.elo(self.team)}
        for key in TB_KEYS:  # the trainer's names (storage.run_writer), in its order
            self.logger.record(f"selfplay/{key}", m[key])
        archive = self.wrapper.archive
        for opp in self.wrapper.team_order:
            if opp == self.team:
                continue
            latest = archive.latest(opp)
            played = [
                vid
                for o in outcomes
                for vid in str(o["opponents"].get(opp, "")).split(ENSEMBLE_SEP)
                if vid and not vid.startswith(SCRIPTED_PREFIX)
            ]
            if not played:
                continue
            rounds = [archive.get(v).round for v in played]
            self.logger.record(f"selfplay/opponent_round/{opp}", float(np.mean(rounds)))
            share = float(np.mean([latest is not None and v == latest.id for v in played]))
            self.logger.record(f"selfplay/opponent_latest/{opp}", share)
