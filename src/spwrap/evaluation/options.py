"""``key=value`` options of the evaluation commands, validated against a pydantic model.

Example:
    >>> parse_options(["every=2", "episodes=5"], TournamentOptions, "tournament").every
    2
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from spwrap.config.schema import MAX_SEED
from spwrap.config.tree import parse_value, set_dotted
from spwrap.config.validation import validate_model
from spwrap.errors import ConfigError, cut
from spwrap.params import StrictCounts

M = TypeVar("M", bound=BaseModel)

Metric = Literal["win", "length"]


def _env_mapping(value: Any) -> Any:
    if value is not None and not isinstance(value, Mapping):
        raise ValueError(
            f"env takes env.KEY=VALUE (a parameter of the run's env pack, e.g. "
            f"env.randomize=true), not env={value!r}"
        )
    return value


class _Options(StrictCounts):
    model_config = ConfigDict(extra="forbid")


class RayOptions(_Options):
    """``ray.*``: where the match workers of ``executor=ray`` run."""

    address: str | None = Field(
        None,
        description="a running Ray cluster to join (auto, "
        "ray://host:10001); default: start Ray on this machine",
    )
    num_cpus_per_task: float = Field(
        1.0, gt=0, description="CPUs Ray reserves for each share of the matches"
    )


#: Most episodes of one match (``episodes=``): its seeds and results are held in memory.
MAX_EPISODES = 1_000_000
#: Most env copies an evaluation steps together (``n_envs=``).
MAX_EVAL_ENVS = 4096


class MatchOptions(_Options):
    """Settings shared by every command that plays matches."""

    episodes: int = Field(3, ge=1, le=MAX_EPISODES, description="episodes per match (per cell)")
    seed: int = Field(
        0,
        ge=0,
        le=MAX_SEED,
        description="episode k of a match resets the env with seed + k (seed + episodes "
        "stays within 0..2**32-1, numpy's seed range)",
    )
    deterministic: bool = Field(True, description="policies act deterministically")
    n_envs: int = Field(64, ge=1, le=MAX_EVAL_ENVS, description="env copies stepped together")
    batched: bool = Field(
        True,
        description="play on the env pack's batched core when it has one (and every "
        "env.wrappers entry has a batched equivalent), else per-copy envs; its matches are "
        "cached apart from the per-copy ones (they agree only within float tolerance)",
    )
    metric: Metric = Field("win", description="performance: win rate or episode length")
    long_team: str | None = Field(
        None, description="metric=length: the team that wants long episodes (default: prey)"
    )
    env: dict[str, Any] | None = Field(
        None,
        description="env.KEY=VALUE: evaluation overrides of the env's parameters, checked "
        "against the pack's (default: env.randomize=true where the pack has it)",
    )

    _env_is_a_mapping = field_validator("env", mode="before")(_env_mapping)

    @model_validator(mode="after")
    def _seeds_in_range(self) -> MatchOptions:
        last = self.seed + self.episodes - 1
        if last > MAX_SEED:
            raise ValueError(
                f"seed={self.seed} with episodes={self.episodes} reaches seed {last}, past "
                f"{MAX_SEED}: lower seed or episodes"
            )
        return self


class ExecutorOptions(_Options):
    """Where the matches are played (``tournament``, ``crosstest``); the command opens
    :meth:`spwrap.evaluation.engine.Workers.of` these and plays inside ``playing_on``."""

    executor: Literal["local", "ray", None] = Field(
        None,
        description="play the matches on workers: local (a pool of processes) or ray; "
        "the same results and cache rows as in this process (the default)",
    )
    max_parallel: int | None = Field(
        None,
        ge=1,
        description="workers at once (default: the cores, or Ray's CPUs / ray.num_cpus_per_task)",
    )
    ray: RayOptions = Field(
        default_factory=lambda: RayOptions.model_validate({}), description="executor=ray settings"
    )


class _TournamentKeys(MatchOptions):
    every: int = Field(3, ge=1, description="every k-th version of each team, plus the last")


class _CrosstestKeys(MatchOptions):
    search_radius: int = Field(
        3, ge=1, description="the best version is searched in the last r rounds"
    )


class TournamentOptions(ExecutorOptions, _TournamentKeys):
    pass


class CrosstestOptions(ExecutorOptions, _CrosstestKeys):
    pass


def _names(value: Any) -> Any:
    """``"random,bots"`` -> ``["random", "bots"]``; an empty value says what is accepted."""
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if value is None or value == []:
        raise ValueError(
            "references= is empty: give random (a uniformly random policy), bots (every "
            "scripted bot of the env pack) or a bot's name, comma-separated"
        )
    return value


class GauntletOptions(ExecutorOptions, MatchOptions):
    """``spwrap gauntlet RUN every=1 episodes=20 references=random,bots``."""

    every: int = Field(1, ge=1, description="every k-th version of each team, plus the last")
    episodes: int = Field(20, ge=1, description="episodes per match (per version and reference)")
    references: list[str] = Field(
        default_factory=lambda: ["random", "bots"],
        min_length=1,
        description="what every version plays: random (a uniformly random policy), bots "
        "(every scripted bot of the pack) or a bot's name; comma-separated",
    )

    _split_references = field_validator("references", mode="before")(_names)


class ReportOptions(_TournamentKeys):
    search_radius: int = Field(3, ge=1)
    out: str | None = Field(
        None, description="folder of report.html and report.md (default: the first run)"
    )

    def as_tournament(self) -> TournamentOptions:
        """The options of the report's tournaments (its keys that a tournament has)."""
        return self._as(TournamentOptions)

    def as_crosstest(self) -> CrosstestOptions:
        """The options of the report's crosstest (its keys that a crosstest has)."""
        return self._as(CrosstestOptions)

    def _as(self, model: type[M]) -> M:
        return model(**{k: v for k, v in self.model_dump().items() if k in model.model_fields})


class PlayOptions(_Options):
    """``spwrap play RUN env.KEY=VALUE``: the env overrides of one episode."""

    env: dict[str, Any] | None = Field(
        None, description="env.KEY=VALUE: evaluation overrides of the env's parameters"
    )

    _env_is_a_mapping = field_validator("env", mode="before")(_env_mapping)


def parse_options(args: Sequence[str] | Mapping[str, Any], model: type[M], command: str) -> M:
    """``["every=2"]`` (or a mapping) -> a validated ``model``; a bad key or value raises a
    :class:`~spwrap.errors.ConfigError` naming it and what is accepted."""
    values: dict[str, Any] = {}
    if isinstance(args, Mapping):
        pairs = [(str(k), v) for k, v in args.items()]
    else:
        pairs = []
        for arg in args:
            key, sep, value = str(arg).partition("=")
            if not sep or not key.strip():
                raise ConfigError(
                    f"{command}: expected key=value, got {cut(arg)}; keys: "
                    + ", ".join(model.model_fields)
                )
            pairs.append((key.strip(), parse_value(value)))
    for key, value in pairs:  # ray.address=auto -> {"ray": {"address": "auto"}}
        try:
            set_dotted(values, key, value)
        except ConfigError as exc:
            raise ConfigError(f"{command}: {exc}") from None
    try:
        return validate_model(model, values, "")
    except ConfigError as exc:
        msg = str(exc).replace("unknown config key", "unknown option")
        raise ConfigError(f"{command}: {msg}") from None


def split_runs_and_options(args: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``RUN_1 RUN_2 episodes=3`` into run directories and ``key=value`` options."""
    runs: list[str] = []
    opts: list[str] = []
    for a in args:
        key, sep, _ = a.partition("=")
        dotted = all(part.isidentifier() for part in key.split("."))
        (opts if sep and dotted else runs).append(a)
    return runs, opts
