"""A run opened for evaluation (:class:`EvalRun`) and the env its matches are played on
(:class:`EnvContext`).

An :class:`EvalRun` reads the run's config and teams (:mod:`spwrap.storage.run_reader`), opens its store
read-only (it may write only the ``matches`` cache) and its archive, and hands out
:class:`~spwrap.evaluation.engine.cache.Player` objects and their policies. Evaluation may play on an
env that differs from training's in its parameters (``env.randomize=true``): the overrides
are validated against the pack's parameter model and become part of the env's fingerprint,
so matches on different envs never share a cache row.

Example:
    >>> with EvalRun("runs/arena", env={"randomize": True}) as run:  # doctest: +SKIP
    ...     run.env.params.randomize
    True
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pettingzoo import ParallelEnv

from spwrap.config.schema import ResolvedConfig
from spwrap.config.validation import validate_model
from spwrap.env.copies import make_pack_env
from spwrap.env.wrappers import WrapperSpec, canonical_json, format_wrappers_cli
from spwrap.errors import ArchiveError, ConfigError, RunStateError, TeamSpecError, nearest
from spwrap.evaluation.engine.cache import note_version
from spwrap.evaluation.engine.match_types import Player
from spwrap.evaluation.engine.references import PREFIX, RANDOM, make_reference, reference_sha256
from spwrap.plugins.envpack import EnvPack, Opponent
from spwrap.policies.frozen import FrozenPolicy
from spwrap.storage.archive import Archive
from spwrap.storage.run_reader import open_run_config, run_teams
from spwrap.storage.store import RunStore, VersionInfo

if TYPE_CHECKING:
    from spwrap.plugins.registry import Registry


@dataclass
class EnvContext:
    """The env a run's matches are played on: how to make it, its teams, who wins, its
    fingerprint.

    Args:
        pack: the env pack.
        params: the pack's parameters (the run's, with evaluation overrides applied).
        teams: team -> agent ids, in team order.
        check_finite: NaN/inf observations and rewards are errors (the run's
            ``check_finite``); not part of the fingerprint: it decides whether a match is
            played, never its outcome.
        overrides: the evaluation overrides applied to the run's parameters (shown in
            messages and outputs; the fingerprint holds the resolved parameters).
        wrappers: the run's ``env.wrappers``, applied to every env made (in the fingerprint
            when there are any: stacked observations are another env).
    """

    pack: EnvPack
    params: Any
    teams: dict[str, list[str]]
    check_finite: bool = True
    overrides: dict[str, Any] | None = None
    wrappers: tuple[WrapperSpec, ...] = ()

    def make_env(self, render_mode: str | None = None) -> ParallelEnv:
        return make_pack_env(self.pack, self.params, render_mode, self.wrappers)

    @property
    def fingerprint(self) -> str:
        data: dict[str, Any] = {
            "env": self.pack.name,
            "params": self.params.model_dump(mode="json"),
            "teams": self.teams,
        }
        if self.wrappers:  # only then: the cached matches of runs without wrappers stay valid
            data["wrappers"] = json.loads(canonical_json(self.wrappers))
        return json.dumps(data, sort_keys=True)

    def match_fingerprint(self, batched: bool = False) -> str:
        """The env's part of a match's cache key: :attr:`fingerprint` for a match played on
        per-copy envs, the same with ``"path": "batched"`` for one played on the pack's
        batched core (:mod:`.batched_runner`). The two paths agree only within float
        tolerance, so they are cached apart; only the batched path adds the key, so every
        per-copy key (and cached row) stays what it was."""
        if not batched:
            return self.fingerprint
        data = json.loads(self.fingerprint)
        data["path"] = "batched"
        return json.dumps(data, sort_keys=True)

    def outcome(self, result: Any) -> str | None:
        return self.pack.outcome(result)

    def max_length(self) -> int | None:
        """The episode step limit, if the env's parameters name one."""
        for key in ("max_cycles", "max_steps", "max_episode_steps", "episode_steps"):
            value = getattr(self.params, key, None)
            if isinstance(value, int) and value > 0:
                return value
        return None


#: What evaluation changes, by default, in the parameters of every pack that has the key as
#: a boolean, unless ``env.KEY=`` says otherwise: randomised starts, so that the episodes of
#: a deterministic match differ (docs/evaluation.md says why).
EVAL_DEFAULTS: dict[str, Any] = {"randomize": True}


def eval_overrides(params: Any, requested: Mapping[str, Any] | None) -> dict[str, Any]:
    """The overrides an evaluation command plays with: :data:`EVAL_DEFAULTS` for the keys
    the pack's parameters have, then ``requested`` (``env.KEY=VALUE``) over them."""
    fields = type(params).model_fields
    out = {k: v for k, v in EVAL_DEFAULTS.items() if k in fields and fields[k].annotation is bool}
    out.update(requested or {})
    return out


def env_params(
    cfg: ResolvedConfig, overrides: Mapping[str, Any] | None
) -> tuple[Any, dict[str, Any]]:
    """The run's env parameters with evaluation ``overrides`` (``{"randomize": True}``)
    applied and validated against the pack's model, and the overrides as validated.

    Raises:
        ConfigError: one line: an unknown key (with the nearest names) or a bad value.
    """
    params = cfg.env.params
    if not overrides:
        return params, {}
    fields = list(type(params).model_fields)
    for key in overrides:
        if key == "name":
            raise ConfigError(
                f"env={overrides[key]}: evaluation plays the run's own env pack "
                f"{cfg.env.name!r}; change its parameters with env.KEY=VALUE "
                f"(e.g. env.{'randomize' if 'randomize' in fields else fields[0]}=...)"
            )
        if key not in fields:
            raise ConfigError(
                f"env.{key}: env pack {cfg.env.name!r} of this run has no parameter {key!r}"
                f" (evaluation may change its parameters, not the pack); did you mean "
                + " or ".join(f"env.{k}" for k in nearest(str(key), fields)[:3])
                + "?"
            )
    values = {**params.model_dump(), **dict(overrides)}
    new = validate_model(type(params), values, "env", plugin=cfg.env.name)
    dumped = new.model_dump(mode="json")
    return new, {k: dumped[k] for k in overrides if k in dumped}


def env_context(cfg: ResolvedConfig, overrides: Mapping[str, Any] | None = None) -> EnvContext:
    """The :class:`EnvContext` of a run's config, with evaluation env ``overrides``."""
    params, changed = env_params(cfg, overrides)
    check = bool(getattr(cfg.raw, "check_finite", True))
    teams = run_teams(cfg, params)
    order = cfg.raw.team_order or list(teams)
    return EnvContext(
        cfg.env.item,
        params,
        {t: teams[t] for t in order},
        check,
        changed or None,
        tuple(cfg.wrappers),
    )


class EvalRun:
    """A run opened for evaluation: its config, env, store and archive.

    Args:
        run_dir: the run directory.
        registry: plugins (the process-wide registry by default).
        env: evaluation overrides of the env's parameters (``{"randomize": True}``),
            validated against the pack's parameters.
        defaults: apply :data:`EVAL_DEFAULTS` under ``env`` (the evaluation commands do;
            the trainer's online tournament plays on the training env).
    """

    def __init__(
        self,
        run_dir: str | Path,
        registry: Registry | None = None,
        env: Mapping[str, Any] | None = None,
        defaults: bool = False,
    ) -> None:
        self.dir = Path(run_dir).resolve()
        self.cfg = open_run_config(self.dir, registry)
        wanted = eval_overrides(self.cfg.env.params, env) if defaults else env
        self.env = env_context(self.cfg, wanted)
        # Reader mode: never takes the trainer's run lock, never creates tables beyond the
        # matches cache, writes only that table (and files under evaluation/ and figures/).
        self.store = RunStore.reader(self.dir / "run.db")
        try:
            self.archive = Archive(self.dir, self.store, cache_size=self.cfg.raw.opponent_cache)
        except BaseException:
            self.store.close()
            raise
        self._spaces: dict[str, tuple[Any, Any]] | None = None
        self._bots: dict[tuple[str, str], Opponent] = {}

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> EvalRun:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def teams(self) -> list[str]:
        return list(self.env.teams)

    @property
    def name(self) -> str:
        return self.dir.name

    def check_team(self, team: str) -> str:
        if team not in self.env.teams:
            raise TeamSpecError(
                f"unknown team {team!r} in {self.dir}; teams: "
                + ", ".join(nearest(team, self.env.teams))
            )
        return team

    def versions(self, team: str) -> list[VersionInfo]:
        """Versions of ``team`` in training order (round, then population, then index)."""
        self.check_team(team)
        return sorted(self.archive.versions(team), key=lambda v: (v.round, v.idx, v.population))

    def player(self, v: VersionInfo) -> Player:
        return Player(v.team, v.id, v.sha256, str(self.dir), v.round, v.idx, v.population)

    def _no_versions(self, team: str) -> RunStateError:
        return RunStateError(
            f"{self.dir} has no version of team {team!r} yet: its archive is "
            f"empty (train it with spwrap resume {self.dir})"
        )

    def require_versions(self) -> EvalRun:
        """Raise a one-line :class:`RunStateError` if a team has no version to evaluate."""
        for t in self.teams:
            if not self.versions(t):
                raise self._no_versions(t)
        return self

    def latest(self, team: str) -> Player:
        vs = self.versions(team)
        if not vs:
            raise self._no_versions(team)
        return self.player(vs[-1])

    def resolve_version(self, team: str, ref: str | int) -> Player:
        """A version of ``team`` by id, by index in training order (``-1`` = latest) or
        ``"latest"``."""
        vs = self.versions(team)
        if not vs:
            raise self._no_versions(team)
        if isinstance(ref, str) and ref == "latest":
            return self.player(vs[-1])
        if isinstance(ref, int) or (isinstance(ref, str) and ref.lstrip("-").isdigit()):
            i = int(ref)
            if not -len(vs) <= i < len(vs):
                raise ConfigError(
                    f"version index {i} out of range for team {team!r}: "
                    f"{len(vs)} versions (use 0..{len(vs) - 1} or -1)"
                )
            return self.player(vs[i])
        for v in vs:
            if v.id == ref:
                return self.player(v)
        raise ConfigError(
            f"unknown version {ref!r} of team {team!r}; versions: "
            + ", ".join(nearest(str(ref), [v.id for v in vs])[:6])
            + ", ..."
        )

    def policy(self, p: Player) -> Opponent:
        note_version(str(self.dir), p.version)
        pol = self.archive.policy(p.version)
        self._check_spaces(p, pol)
        return pol

    def spaces(self, team: str) -> tuple[Any, Any]:
        """The (observation, action) spaces of ``team``'s agents in the env."""
        if self._spaces is None:
            env = self.env.make_env()
            try:
                self._spaces = {
                    t: (env.observation_space(ags[0]), env.action_space(ags[0]))
                    for t, ags in self.env.teams.items()
                }
            finally:
                env.close()
        return self._spaces[team]

    def reference_player(self, team: str, name: str) -> Player:
        """Reference ``name`` (``random`` or a scripted bot of the pack) playing ``team``; its
        matches are cached in this run."""
        self.check_team(team)
        sha = reference_sha256(name, self.env.pack, self.env.params)
        return Player(team, f"{PREFIX}{name}", sha, str(self.dir), -1, 0, 0, name)

    def reference_policy(self, p: Player, seed: int, deterministic: bool) -> Opponent:
        """The policy of reference ``p`` in an episode reset with ``seed``: made anew and
        seeded with it when it acts at random (the random policy; a bot with noise), one
        shared bot when it acts deterministically."""
        if p.reference != RANDOM and deterministic:
            key = (p.team, p.reference)
            if key not in self._bots:
                self._bots[key] = make_reference(
                    p.reference, self.env.pack, self.env.params, p.team, self.spaces(p.team), 0
                )
            return self._bots[key]
        return make_reference(
            p.reference, self.env.pack, self.env.params, p.team, self.spaces(p.team), seed
        )

    def _check_spaces(self, p: Player, pol: Any) -> None:
        """A version must fit the spaces of its team's agents in the run's env (a config.yaml
        edited after training would not)."""
        obs_space, act_space = self.spaces(p.team)
        if not isinstance(pol, FrozenPolicy):
            return
        want_obs = tuple(getattr(obs_space, "shape", None) or ())
        n = getattr(act_space, "n", None)
        want_act = (
            f"{int(n)} discrete actions"
            if n is not None
            else f"actions of shape {tuple(getattr(act_space, 'shape', None) or ())}"
        )
        got_act = (
            f"{pol.n_actions} discrete actions"
            if pol.dist == "categorical"
            else f"actions of shape {pol.action_shape}"
        )
        got_obs = pol.obs_shape
        if got_obs != want_obs or got_act != want_act:
            raise ArchiveError(
                f"version {p.version} was trained for observations of shape {got_obs} and "
                f"{got_act}, but team {p.team!r} of the env in "
                f"{self.dir / 'config.yaml'} has {want_obs} and {want_act}: the config no "
                f"longer matches the archive; restore the config.yaml the run was trained with"
            )

    def owns(self, p: Player) -> bool:
        return p.run == str(self.dir)


def _wrapped(env: EnvContext) -> str:
    return f" with env.wrappers={format_wrappers_cli(env.wrappers)}" if env.wrappers else ""


def check_same_env(runs: Sequence[EvalRun]) -> EnvContext:
    """The one env all ``runs`` were trained on (crosstests need one)."""
    first = runs[0]
    for r in runs[1:]:
        if r.env.fingerprint != first.env.fingerprint:
            raise ConfigError(
                f"runs were trained on different envs: {first.dir} has "
                f"{first.env.pack.name} {first.env.params.model_dump(mode='json')} and teams "
                f"{first.env.teams}{_wrapped(first.env)}, {r.dir} has {r.env.pack.name} "
                f"{r.env.params.model_dump(mode='json')} and teams {r.env.teams}"
                f"{_wrapped(r.env)}"
            )
    return first.env
