"""What a run is made of, and the seats its learners train in.

:class:`RunParts` reads a resolved config into the pack, its teams and their order, the
population and the sampler's parameters, and makes a :class:`Seat`: one learner of the run,
a (team, population) with its env copies, opponent pool and :class:`~spwrap.plugins.backend.Learner`
(new, or loaded from a checkpoint after checking every file's sha256). The driver
(:class:`spwrap.training.trainer.Trainer`) and every worker make their seats through it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.config.schema import PluginChoice, ResolvedConfig
from spwrap.env.batched.apply import wrapped_core
from spwrap.env.copies import make_pack_env
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import ConfigError, nearest
from spwrap.plugins.backend import BackendSpec, Learner
from spwrap.plugins.envpack import BatchedEnv
from spwrap.policies.pool import ArchivePool
from spwrap.storage.archive import Archive
from spwrap.storage.run_reader import run_teams

#: fallback notices printed in this process (each is printed once)


@dataclass
class Seat:
    """One learner of a run: a team's population member ``(team, population)`` with its
    env copies (``venv``), opponent pool and learner. (A *slot* is one learner agent of
    one env copy: an index of ``venv``.)"""

    team: str
    population: int
    algo: str
    venv: SelfPlayVecEnv | BatchedSelfPlayVecEnv
    pool: ArchivePool
    learner: Learner

    @property
    def name(self) -> str:
        """``<team>-p<population>``: the seat's key in phase states and file names."""
        return f"{self.team}-p{self.population}"

    def close(self) -> None:
        """Close the env copies and the learner's logs."""
        try:
            self.venv.close()
        finally:
            self.learner.close()


class RunParts:
    """What a run is made of, from its resolved config: the pack, its teams and their order,
    the population, the sampler's parameters, and how to make one learner (env copies,
    opponent pool, learner). The driver and every worker make learners through it.

    Args:
        cfg: the resolved config (``cfg.run_dir`` is the run directory).
    """

    def __init__(self, cfg: ResolvedConfig) -> None:
        self.cfg = cfg
        self.raw = cfg.raw
        self.run_dir = Path(cfg.run_dir)
        self.pack = cfg.env.item
        self.env_params = cfg.env.params
        self.wrappers = tuple(cfg.wrappers)
        self.teams = run_teams(cfg, self.env_params, self.wrappers)
        self.team_order = self._team_order()
        self.population_size = self._population_size()
        self.sampler_params = self._sampler_params()

    def make_env(self, render_mode: str | None = None) -> Any:
        """A new env of the run's pack in its ``env.wrappers``; a constructor that raises is an
        EnvError naming it."""
        return make_pack_env(self.pack, self.env_params, render_mode, self.wrappers)

    def _team_order(self) -> list[str]:
        order = self.raw.team_order or list(self.teams)
        bad = [t for t in order if t not in self.teams]
        if bad or sorted(set(order)) != sorted(self.teams) or len(order) != len(self.teams):
            raise ConfigError(
                f"team_order={order} must list each team once: " + ", ".join(self.teams)
            )
        return order

    def _population_size(self) -> int:
        """``population_size`` of the run, else the population sampler's default, else 1."""
        if self.raw.population_size is not None:
            return self.raw.population_size
        return int(getattr(self.cfg.sampler.params, "population_size", 1))

    def _sampler_params(self) -> Any:
        params = self.cfg.sampler.params
        if "population_size" in type(params).model_fields:
            params = params.model_copy(update={"population_size": self.population_size})
        return params

    def _bots(self, team: str, seed: int) -> dict[str, Any]:
        """The scripted bots ``sampler.scripted`` names, made for ``team``."""
        names = list(self.sampler_params.scripted)
        if not names:
            return {}
        factories = self.pack.scripted_opponents(self.env_params)
        probe = self.make_env()
        try:
            agent = self.teams[team][0]
            bots = {}
            for name in names:
                if name not in factories:
                    raise ConfigError(
                        f"sampler.scripted: env pack {self.pack.name!r} has no bot "
                        f"{name!r}; it has: " + (", ".join(nearest(name, factories)) or "none")
                    )
                bots[name] = factories[name](
                    team, probe.observation_space(agent), probe.action_space(agent), seed
                )
        finally:
            probe.close()
        return bots

    def make_venv(self, team: str, pool: ArchivePool) -> SelfPlayVecEnv | BatchedSelfPlayVecEnv:
        """The learner's VecEnv: over the pack's batched core if it has one (in the batched
        equivalents of ``env.wrappers``), else over ``n_envs`` env objects."""
        # the run's settings of either VecEnv
        opts: dict[str, Any] = {
            "switch": self.raw.switch,
            "deterministic_opponents": self.raw.deterministic_opponents,
            "check_finite": self.raw.check_finite,
        }
        core = self._batched_core() if self.raw.batched else None
        if core is not None:
            return BatchedSelfPlayVecEnv(core, self.teams, team, pool, **opts)
        make = [self.make_env] * self.raw.n_envs
        return SelfPlayVecEnv(make, self.teams, team, pool, outcome=self.pack.outcome, **opts)

    def _batched_core(self) -> BatchedEnv | None:
        """The pack's batched core of ``n_envs`` copies wrapped in ``env.wrappers``; ``None``
        when the pack has none, or when a wrapper has no batched equivalent (then a one-line
        notice says so, once per process, and the per-copy envs are used)."""
        return wrapped_core(self.pack, self.env_params, self.raw.n_envs, self.wrappers)

    def _algo(self, team: str) -> PluginChoice[BackendSpec]:
        return self.cfg.team_algos.get(team, self.cfg.algo)

    def set_threads(self) -> Callable[[], None]:
        """Set the threads of every backend the run's teams learn with to the run's
        ``threads`` (the trained weights depend on them, :attr:`BackendSpec.set_threads`);
        return what puts the previous settings back."""
        specs = {self._algo(t).name: self._algo(t).item for t in self.team_order}
        undo = [spec.set_threads(self.raw.threads) for spec in specs.values()]

        def restore() -> None:
            for fn in reversed(undo):
                fn()

        return restore

    def _chunks(self) -> Iterator[int]:
        """The learner steps between two saved versions of a phase (``save_every`` chunks)."""
        n, k = self.raw.steps_per_round, self.raw.save_every
        return (n // k + (1 if i < n % k else 0) for i in range(k))

    def _steps_hint(self) -> int:
        """The smallest chunk: a PPO rollout left unset shrinks to fit it."""
        return self.raw.steps_per_round // self.raw.save_every

    def make_seat(
        self,
        archive: Archive,
        team: str,
        pop: int,
        checkpoint: str | None = None,
        hashes: dict[str, str] | None = None,
    ) -> Seat:
        """The learner ``(team, pop)``: its opponent pool (samplers and generators seeded from
        ``seed``, the team and the population), env copies and model, new or loaded from
        ``checkpoint`` (relative to the run) after checking every file against ``hashes``."""
        seed = self.raw.seed
        ti = self.team_order.index(team)
        algo = self._algo(team)
        lseed = (seed + pop) % 2**32  # learner i is seeded seed + i
        opp_teams = [t for t in self.team_order if t != team]
        spec = self.cfg.sampler.item
        samplers = {t: spec.make(self.sampler_params) for t in opp_teams}
        rngs = {
            t: np.random.default_rng([seed, ti, pop, self.team_order.index(t)]) for t in opp_teams
        }
        pool = ArchivePool(
            archive,
            samplers,
            rngs,
            learner_team=team,
            population=pop,
            bots={t: self._bots(t, lseed) for t in opp_teams},
        )
        venv = self.make_venv(team, pool)
        try:
            algo.item.check_spaces(venv.action_space, team)
            if checkpoint is None:
                learner = algo.item.make_learner(
                    venv, algo.params, lseed, team=team, steps_hint=self._steps_hint()
                )
            else:
                learner = algo.item.load_learner(
                    self.run_dir / checkpoint,
                    venv,
                    algo.params,
                    lseed,
                    team=team,
                    steps_hint=self._steps_hint(),
                    hashes=hashes,
                )
        except Exception:
            venv.close()
            raise
        learner.set_tensorboard(self.run_dir / "tb" / f"{team}-p{pop}")
        return Seat(team, pop, algo.name, venv, pool, learner)

    def checkpoint(self, seat: Seat, seq: int) -> tuple[str, dict[str, str]]:
        """Save the seat's learner as ``learners/<team>-p<pop>-s<seq>.safetensors`` (+
        ``.json``, + ``.buffer.safetensors`` for SAC); return that path, relative to the
        run, and the sha256 of each file (for the phase state)."""
        name = f"{seat.team}-p{seat.population}"
        rel = Path("learners") / f"{name}-s{seq:05d}.safetensors"
        hashes = seat.learner.save(self.run_dir / rel, root=self.run_dir)  # atomic, no pickle
        return rel.as_posix(), hashes
