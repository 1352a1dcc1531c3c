"""Run configuration: one typed schema, three sources, errors that name the nearest key.

Sources, later ones win: the defaults, an optional ``--config FILE`` (YAML or TOML), then
``key=value`` arguments. A plugin section (``env``, ``sampler``, ``algo``,
``teams.<team>.algo``) takes the plugin's name as a plain value (``sampler=uniform``, short
for ``sampler.name=uniform``) and the plugin's own parameters as dotted keys
(``sampler.delta=5``); those are validated against the parameter model the plugin registered.

Order and sources: the order of ``key=value`` arguments never matters, except that a later
value of the same key wins. ``env.max_cycles=77 env=mpe_tag`` is ``env=mpe_tag
env.max_cycles=77``: choosing a plugin by name keeps the parameters already set for that
section. Sources merge key by key the same way, so parameters a config file sets apply to the
plugin the overrides choose. Nothing is dropped: a parameter the chosen plugin does not have
is an error naming the nearest valid one and, when a config file set it, the file and the
plugin it was written for (a file's ``sampler: {name: pfsp, weighting: hard}`` with
``sampler=uniform`` is refused: remove ``weighting`` from the file, or keep ``pfsp``).

Bounds: counts (``rounds``, ``steps_per_round``, ``n_envs``, ...) are at most
:data:`MAX_COUNT`, as are the phases (``rounds x teams x population_size``) and the versions
of a team (``rounds x save_every x population_size``); ``seed`` is in ``0..2**32-1``
(numpy's seed range). Nothing here builds a list from these numbers; the memory a run needs
is checked by :func:`spwrap.training.memory.check_memory` once the env's spaces are known.

This module holds the schema (:class:`RunConfig` and the models in it) and its resolution
against the registry (:func:`resolve`, :func:`load_config`, :func:`run_identity`); the raw
trees (``key=value`` parsing, file loading, merging) are :mod:`spwrap.config.tree`'s, and the
one-line validation messages :mod:`spwrap.config.validation`'s.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from spwrap.config.tree import PLUGIN_SECTIONS, load_file, merge, parse_overrides
from spwrap.config.validation import PLUGIN_KINDS, Sources, validate_model
from spwrap.env.wrappers import WrapperSpec, parse_wrappers
from spwrap.errors import ConfigError, PluginError
from spwrap.params import PluginParams, StrictCounts
from spwrap.plugins.sampler import MetaParams

if TYPE_CHECKING:
    from spwrap.plugins.backend import BackendSpec
    from spwrap.plugins.envpack import EnvPack
    from spwrap.plugins.registry import Catalog, Registry
    from spwrap.plugins.sampler import SamplerSpec

T = TypeVar("T")


class _Plugin(Protocol):
    """What every registered item has: its parameter model."""

    @property
    def Params(self) -> type[PluginParams]: ...


P = TypeVar("P", bound=_Plugin)

#: Upper bound of every count and of the phases and versions of a run (int32, the range
#: SQLite ids, numpy indices and SB3's counters are safe in).
MAX_COUNT = 2**31 - 1
MAX_SEED = 2**32 - 1


class TeamConfig(BaseModel):
    """Per-team settings: ``teams.<team>=PATTERNS`` or ``teams.<team>.algo=sac``."""

    model_config = ConfigDict(extra="forbid")
    agents: list[str] | None = Field(None, description="agent ids or glob patterns of the team")
    algo: dict[str, Any] | None = Field(None, description="this team's backend and parameters")


class RayConfig(BaseModel):
    """``ray.*``: where the tasks of ``executor=ray`` run."""

    model_config = ConfigDict(extra="forbid")
    address: str | None = Field(
        default=None,
        description="a running Ray cluster to join (auto, "
        "ray://host:10001); default: start Ray on this machine",
    )
    num_cpus_per_task: float = Field(
        default=1.0,
        gt=0,
        le=MAX_COUNT,
        description="CPUs Ray reserves for each task (one learner's phase)",
    )


class RunConfig(StrictCounts):
    """Every top-level key of a run's config."""

    model_config = ConfigDict(extra="forbid")
    env: dict[str, Any] = Field(default_factory=dict, description="env pack and its parameters")
    sampler: dict[str, Any] = Field(
        default_factory=lambda: {"name": "uniform"},
        description="opponent sampler and its parameters",
    )
    algo: dict[str, Any] = Field(
        default_factory=lambda: {"name": "ppo"},
        description="backend (RL algorithm) of every team and its parameters",
    )
    teams: dict[str, TeamConfig] = Field(
        default_factory=dict,
        description="the teams and their agents (default: the env pack's); a team's own algo",
    )
    team_order: list[str] | None = Field(None, description="order in which teams train")
    rounds: int = Field(
        50,
        ge=1,
        le=MAX_COUNT,
        description="rounds of the alternating loop: in each, every team trains once "
        "(raise it on resume to train further)",
    )
    steps_per_round: int = Field(
        30_000, ge=1, le=MAX_COUNT, description="learner timesteps per team per round"
    )
    save_every: int = Field(1, ge=1, le=MAX_COUNT, description="versions saved per team per round")
    n_envs: int = Field(1, ge=1, le=MAX_COUNT, description="env copies per learner")
    population_size: int | None = Field(
        None,
        ge=1,
        le=MAX_COUNT,
        description="learners per team sharing one archive (default 1; 5 with sampler=population)",
    )
    batched: bool = Field(True, description="use the env pack's batched core if it has one")
    switch: Literal["episode", "rollout"] = Field(
        "episode",
        description="when opponents are drawn from the sampler: episode (each env copy "
        "at each of its resets) or rollout (all copies at each rollout's start)",
    )
    seed: int = Field(0, ge=0, le=MAX_SEED, description="seed of learners, envs and samplers")
    run_dir: str | None = Field(
        None,
        description="the run directory (default: runs/<env>-<sampler>-<UTC time>)",
    )
    opponent_cache: int = Field(
        64, ge=1, le=MAX_COUNT, description="frozen policies kept in memory"
    )
    elo_k: float = Field(16.0, gt=0, description="K factor of the learners' online Elo")
    deterministic_opponents: bool = Field(
        False,
        description="opponents play their policy's most likely action (final testing) "
        "instead of sampling one (training, the thesis default)",
    )
    threads: int = Field(
        1,
        ge=1,
        le=4096,
        description="torch threads of each learner; the "
        "trained weights depend on the thread count, so it is part of the run "
        "(the same on every machine, in a sweep and on workers)",
    )
    eval_every: int | None = Field(
        None,
        ge=1,
        le=MAX_COUNT,
        description="every k-th round, each team's newest version plays the gauntlet (a "
        "random policy and the pack's bots, as spwrap gauntlet): its win rates go to "
        "metrics.csv (gauntlet_<reference>) and TensorBoard (selfplay/gauntlet/<reference>); "
        "null: none",
    )
    eval_episodes: int = Field(
        10, ge=1, le=MAX_COUNT, description="episodes per reference of that gauntlet"
    )
    check_finite: bool = Field(
        True,
        description="stop with an error naming the agent, step and "
        "env copy when the env returns a NaN or infinite observation or "
        "reward (false lets them through)",
    )
    executor: Literal["local", "ray", None] = Field(
        None,
        description="where the learners of a team train in one phase: null (this "
        "process, one after another), local (a pool of processes), ray (Ray tasks); the "
        "result is the same",
    )
    max_parallel: int | None = Field(
        None,
        ge=1,
        le=MAX_COUNT,
        description="learners "
        "training at once with an executor (default: the cores, "
        "or Ray's CPUs / ray.num_cpus_per_task)",
    )
    ray: RayConfig = Field(default_factory=RayConfig, description="executor=ray settings")
    export: Literal["onnx", None] = Field(
        None,
        description="when the run ends (also a resumed one): onnx writes each team's last "
        "version as RUN/export/<version>.onnx, as spwrap export RUN does (needs the onnx "
        "extra), and lists the files in the run's summary; null: none",
    )


def split_section(section: Mapping[str, Any], key: str) -> tuple[str, dict[str, Any]]:
    """``{"name": "uniform", "delta": 5}`` -> ``("uniform", {"delta": 5})``."""
    name = section.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} needs a name ({key}=NAME); got {name!r}")
    return name, {k: v for k, v in section.items() if k != "name"}


@dataclass
class PluginChoice(Generic[T]):
    """A plugin picked by name, with its validated parameters and the registered item
    (a :class:`~spwrap.plugins.sampler.SamplerSpec`, a backend spec or an env pack)."""

    name: str
    params: PluginParams
    item: T

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.params.model_dump(mode="json")}


@dataclass
class ResolvedConfig:
    """A config checked against the registry: every plugin found, every parameter typed."""

    raw: RunConfig
    env: PluginChoice[EnvPack]
    sampler: PluginChoice[SamplerSpec]
    algo: PluginChoice[BackendSpec]
    team_algos: dict[str, PluginChoice[BackendSpec]] = field(default_factory=dict)
    run_dir: Path = Path("runs")
    #: ``env.wrappers``, validated: applied to every env of the run, in order
    wrappers: list[WrapperSpec] = field(default_factory=list)

    @property
    def population_size(self) -> int:
        """Learners per team: ``population_size``, else the sampler's own default, else 1."""
        if self.raw.population_size is not None:
            return self.raw.population_size
        return int(getattr(self.sampler.params, "population_size", 1))

    def as_dict(self) -> dict[str, Any]:
        """The resolved config as plain data (written to ``RUN/config.yaml``)."""
        d = self.raw.model_dump(mode="json")
        d["env"] = self.env.as_dict()
        if self.wrappers:  # left out when empty: runs from before env.wrappers keep their identity
            d["env"]["wrappers"] = [spec.as_dict() for spec in self.wrappers]
        d["sampler"] = self.sampler.as_dict()
        d["algo"] = self.algo.as_dict()
        for team, choice in self.team_algos.items():
            d["teams"].setdefault(team, {"agents": None, "algo": None})["algo"] = choice.as_dict()
        d["run_dir"] = str(self.run_dir)
        return d


def _needs_name(key: str, kind: str, catalog: Catalog[Any], got: object = None) -> ConfigError:
    shown = f"; got {got!r}" if got is not None else ""
    return ConfigError(
        f"{key} needs a {kind} name: {key}=NAME; available: " + ", ".join(catalog.names()) + shown
    )


def _choose(
    catalog: Catalog[P], section: Mapping[str, Any], key: str, sources: Sources | None = None
) -> PluginChoice[P]:
    name = section.get("name")
    if not isinstance(name, str) or not name:
        raise _needs_name(key, PLUGIN_KINDS[key.split(".")[-1]], catalog, name)
    values = {k: v for k, v in section.items() if k != "name"}
    name = canonical_name(catalog, name)
    try:
        item = catalog.get(name)
    except PluginError as exc:
        msg = f"{key}: {exc}"
        if key == "env" and ("." in name or ":" in name) and "pettingzoo" in catalog:
            msg += (
                f"; for an importable ParallelEnv give env=pettingzoo env.module={name} "
                f"teams.<team>=PATTERNS"
            )
        raise ConfigError(msg) from None
    return PluginChoice(name, validate_model(item.Params, values, key, sources, name), item)


def canonical_name(catalog: Catalog[Any], name: str) -> str:
    """``name`` as registered: ``PPO`` is ``ppo`` when one registered name matches it with
    case and ``-``/``_`` ignored (else ``name``, for the catalog to refuse)."""
    if name in catalog:
        return name
    fold = name.lower().replace("-", "_")
    same = [n for n in catalog.names() if n.lower().replace("-", "_") == fold]
    return same[0] if len(same) == 1 else name


def _check_empty(raw: Mapping[str, Any], catalogs: Mapping[str, Any]) -> None:
    """``env=``, ``sampler=``, ``teams.prey=``: say what the key needs."""
    for key in PLUGIN_SECTIONS:
        if key in raw and raw[key] is None:
            raise _needs_name(key, PLUGIN_KINDS[key], catalogs[key])
    if "teams" in raw and raw["teams"] is None:
        raise ConfigError(
            "teams needs a team: teams.NAME=PATTERNS (agent ids or glob "
            "patterns, e.g. teams.predator='adversary_*')"
        )
    for team, tc in (raw.get("teams") or {}).items():
        if tc is None or (isinstance(tc, Mapping) and tc.get("agents") == []):
            raise ConfigError(
                f"teams.{team} needs agent ids or glob patterns: "
                f"teams.{team}='adversary_*' or teams.{team}=agent_0,agent_1"
            )


def _team_count(cfg: RunConfig, env: PluginChoice) -> int:
    """Teams of the run as far as the config tells (at least two)."""
    from spwrap.errors import SpwrapError

    given = [t for t, tc in cfg.teams.items() if tc.agents]
    if given:
        return max(2, len(given))
    try:
        return max(2, len(env.item.team_spec(env.params).names))
    except SpwrapError:  # e.g. env=pettingzoo without teams: the trainer says so
        return 2


def _check_sizes(cfg: RunConfig, n_teams: int, population: int) -> None:
    """Counts whose products cannot work; cheap, nothing is allocated."""
    r, n, k = cfg.rounds, cfg.steps_per_round, cfg.save_every
    if k > n:
        raise ConfigError(
            f"save_every={k} is more than steps_per_round={n}: each saved version "
            f"needs at least one step; lower save_every or raise steps_per_round"
        )
    phases = r * n_teams * population
    if phases > MAX_COUNT:
        raise ConfigError(
            f"rounds={r} x {n_teams} teams x population_size={population} = "
            f"{phases} phases, more than {MAX_COUNT}: lower rounds or "
            f"population_size"
        )
    versions = r * k * population
    if versions > MAX_COUNT:
        raise ConfigError(
            f"rounds={r} x save_every={k} x population_size={population} = "
            f"{versions} versions per team, more than {MAX_COUNT}: lower rounds, "
            f"save_every or population_size"
        )


def _wrappers(value: Any) -> list[WrapperSpec]:
    """``env.wrappers`` (a list, or the CLI's string form) validated; messages name the key."""
    try:
        return parse_wrappers(value)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(
            msg if msg.startswith("env.wrappers") else f"env.wrappers: {msg}"
        ) from None


def resolve(
    raw: Mapping[str, Any], registry: Registry, sources: Sources | None = None
) -> ResolvedConfig:
    """Validate a merged raw config against the schema and the registry's plugins.

    Args:
        raw: the merged tree.
        registry: the plugins.
        sources: ``(label, tree)`` of each source in merge order (``"config file F"``), for
            messages that say where a bad key was set.
    """
    catalogs = {"env": registry.env_packs, "sampler": registry.samplers, "algo": registry.backends}
    _check_empty(raw, catalogs)
    cfg = validate_model(RunConfig, raw, sources=sources)
    if "name" not in cfg.env:
        raise ConfigError(
            "no env given: pass env=NAME; available: " + ", ".join(registry.env_packs.names())
        )
    env_section = dict(cfg.env)
    wrappers = _wrappers(env_section.pop("wrappers", None))
    env = _choose(registry.env_packs, env_section, "env", sources)
    sampler = _choose(registry.samplers, cfg.sampler, "sampler", sources)
    if isinstance(sampler.params, MetaParams):  # over a base sampler: check the base's too
        try:
            base = registry.sampler(sampler.params.base)
        except PluginError as exc:
            raise ConfigError(f"sampler.base: {exc}") from None
        validate_model(base.Params, sampler.params.base_values(), "sampler", sources)
    algo = _choose(registry.backends, cfg.algo, "algo", sources)
    team_algos: dict[str, PluginChoice] = {}
    for team, tc in cfg.teams.items():
        if tc.algo is None:
            continue
        section = dict(tc.algo)
        if canonical_name(registry.backends, section.get("name", algo.name)) == algo.name:
            section = {**cfg.algo, **section, "name": algo.name}
        team_algos[team] = _choose(registry.backends, section, f"teams.{team}.algo", sources)
    if cfg.run_dir:
        run_dir = Path(cfg.run_dir)
    else:
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        run_dir = Path("runs") / f"{env.name}-{sampler.name}-{stamp}"
    resolved = ResolvedConfig(cfg, env, sampler, algo, team_algos, run_dir, wrappers)
    _check_sizes(cfg, _team_count(cfg, env), resolved.population_size)
    return resolved


def load_config(
    overrides: Sequence[str] = (),
    file: str | Path | None = None,
    registry: Registry | None = None,
) -> ResolvedConfig:
    """Defaults, then ``file``, then ``key=value`` overrides, validated.

    Args:
        overrides: ``key=value`` strings.
        file: a YAML or TOML config file, read before the overrides.
        registry: the plugins to validate against (and that the resolved config's plugins
            come from). When none is given, the process-wide registry is built
            (:func:`spwrap.plugins.registry.get_registry`): a convenience for entry points (the
            CLI, ``spwrap.api``, a user's script) only; code that has a registry passes
            it, and nothing below the entry points looks the process-wide one up.

    Example:
        >>> cfg = load_config(["env=toy", "rounds=2"])  # doctest: +SKIP
    """
    from spwrap.plugins.registry import get_registry

    sources = user_sources(file, overrides)
    tree = default_tree()
    for _, values in sources:
        tree = merge(tree, values)
    return resolve(tree, registry or get_registry(), sources)


def default_tree() -> dict[str, Any]:
    """What a config starts from before its sources: the default sampler and backend."""
    return {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}


def user_sources(
    file: str | Path | None, overrides: Sequence[str]
) -> list[tuple[str, Mapping[str, Any]]]:
    """The config a user gives, as ``(what it is called in a message, values)`` in the order
    they win: the config ``file`` (if any), then the ``key=value`` ``overrides``."""
    sources: list[tuple[str, Mapping[str, Any]]] = []
    if file is not None:
        sources.append((f"config file {file}", load_file(file)))
    sources.append(("the overrides", parse_overrides(overrides)))
    return sources


#: Keys that ``resume`` may change: everything else would make the run a different run.
RESUMABLE_KEYS = (
    "rounds",
    "check_finite",
    "executor",
    "max_parallel",
    "ray",
    "eval_every",
    "eval_episodes",
    "export",
)


def run_identity(cfg: ResolvedConfig) -> dict[str, Any]:
    """What makes a run this run (kept in ``run.db``): the resolved config less the keys
    resume may change (:data:`RESUMABLE_KEYS`) and ``run_dir`` (a run may be moved)."""
    d = json.loads(json.dumps(cfg.as_dict()))
    for key in (*RESUMABLE_KEYS, "run_dir"):
        d.pop(key, None)
    return d
