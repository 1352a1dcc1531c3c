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
is checked by :func:`spwrap.budget.check_memory` once the env's spaces are known.

Example:
    >>> parse_overrides(["rounds=2", "sampler=uniform", "algo.learning_rate=3e-4"])
    {'rounds': 2, 'sampler': {'name': 'uniform'}, 'algo': {'learning_rate': 0.0003}}
"""

from __future__ import annotations

import difflib
import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from spwrap.env_wrappers import WrapperSpec, parse_wrappers
from spwrap.errors import ConfigError, PluginError, nearest
from spwrap.params import PluginParams
from spwrap.samplers import MetaParams

if TYPE_CHECKING:
    from spwrap.backends import BackendSpec
    from spwrap.envpack import EnvPack
    from spwrap.registry import Catalog, Registry
    from spwrap.samplers import SamplerSpec

T = TypeVar("T")


class _Plugin(Protocol):
    """What every registered item has: its parameter model."""

    @property
    def Params(self) -> type[PluginParams]: ...


P = TypeVar("P", bound=_Plugin)

PLUGIN_SECTIONS = ("env", "sampler", "algo")
#: What each plugin section names, for the messages.
PLUGIN_KINDS = {"env": "pack", "sampler": "sampler", "algo": "backend"}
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


class RunConfig(BaseModel):
    """Every top-level key of a run's config."""

    model_config = ConfigDict(extra="forbid")
    env: dict[str, Any] = Field(default_factory=dict, description="env pack and its parameters")
    sampler: dict[str, Any] = Field(default_factory=lambda: {"name": "uniform"})
    algo: dict[str, Any] = Field(default_factory=lambda: {"name": "ppo"})
    teams: dict[str, TeamConfig] = Field(default_factory=dict)
    team_order: list[str] | None = Field(None, description="order in which teams train")
    rounds: int = Field(50, ge=1, le=MAX_COUNT)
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
    switch: Literal["episode", "rollout"] = "episode"
    seed: int = Field(0, ge=0, le=MAX_SEED, description="seed of learners, envs and samplers")
    run_dir: str | None = None
    opponent_cache: int = Field(
        64, ge=1, le=MAX_COUNT, description="frozen policies kept in memory"
    )
    elo_k: float = Field(16.0, gt=0, description="K factor of the learners' online Elo")
    deterministic_opponents: bool = False
    threads: int = Field(
        1,
        ge=1,
        le=4096,
        description="torch threads of each learner; the "
        "trained weights depend on the thread count, so it is part of the run "
        "(the same on every machine, in a sweep and on workers)",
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


# --- parsing ----------------------------------------------------------------------------
def parse_value(text: str) -> Any:
    """A ``key=value`` value: int, float, bool, null, a JSON/YAML list or map, else a string."""
    s = text.strip()
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none", "~"):
        return None
    if s[:1] in "[{":
        try:
            return json.loads(s)
        except json.JSONDecodeError:
            try:
                return yaml.safe_load(s)
            except yaml.YAMLError:
                pass
    return text


def set_dotted(tree: dict[str, Any], key: str, value: Any) -> None:
    """Set ``a.b.c=value`` in ``tree``; a plugin name and its parameters combine in any order.

    Raises:
        ConfigError: the key goes through a single value (``rounds=1 rounds.x=1``), or a
            single value would replace keys already set under it (``rounds.x=1 rounds=1``).
    """
    parts = key.split(".")
    node = tree
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if nxt is None:
            nxt = {}
        elif not isinstance(nxt, dict):
            nxt = _shorthand(parts[: i + 1], nxt)
            if not isinstance(nxt, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(
                    f"cannot set {key}: {where} is a single value "
                    f"({where}={node[p]!r}), not a section with keys"
                )
        node[p] = nxt
        node = nxt
    old, new = node.get(parts[-1]), _shorthand(parts, value)
    if isinstance(old, dict) and isinstance(new, dict):
        new = merge(old, new)
    elif isinstance(old, dict) and old and new is not None:
        sub = next(iter(old))
        raise ConfigError(
            f"cannot set both {key}.{sub} and {key}={value!r}: {key} is a single "
            f"value here, not a section with keys"
        )
    node[parts[-1]] = new


def parse_overrides(args: Sequence[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": 1}, "c": "x"}`` (shorthands normalised)."""
    tree: dict[str, Any] = {}
    for arg in args:
        key, sep, value = arg.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"expected key=value, got {arg!r} (for example rounds=10)")
        parts = key.split(".")
        if not value.strip() and len(parts) == 3 and parts[0] == "teams" and parts[2] == "algo":
            raise ConfigError(
                f"{key} needs a backend name: {key}=NAME (see spwrap plugins), "
                f"or leave it out to use algo"
            )
        set_dotted(tree, key, parse_value(value))
    return normalize(tree)


class DuplicateKeyError(yaml.YAMLError):
    """A YAML mapping holds the same key twice."""

    def __init__(self, key: str, first: int, second: int) -> None:
        super().__init__(f"key {key!r} appears twice (lines {first} and {second}); keep one")


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key that appears twice in one mapping (PyYAML keeps
    the last silently). Keys merged in by ``<<: *anchor`` may be overridden, as YAML says."""

    def construct_document(self, node: yaml.Node) -> Any:
        self._check_keys(node, (), set())
        return super().construct_document(node)

    def _check_keys(self, node: yaml.Node, path: tuple[str, ...], seen_nodes: set[int]) -> None:
        if id(node) in seen_nodes:
            return
        seen_nodes.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                self._check_keys(child, (*path, str(i)), seen_nodes)
        elif isinstance(node, yaml.MappingNode):
            lines: dict[str, int] = {}
            for key_node, value_node in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = None
                if isinstance(key_node, yaml.ScalarNode):  # as normalize() will see it
                    key = str(self.construct_object(key_node))
                    line = key_node.start_mark.line + 1
                    if key in lines:
                        raise DuplicateKeyError(".".join((*path, key)), lines[key], line)
                    lines[key] = line
                self._check_keys(value_node, (*path, key or "?"), seen_nodes)


def load_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``) or TOML (``.toml``) config file (UTF-8)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(
            f"cannot read config file {p}: it is a directory; pass a .yaml, .yml or .toml file"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"config file {p} is not UTF-8 text: byte {raw[exc.start]:#04x} on "
            f"line {line}; save it as UTF-8"
        ) from None
    try:
        if p.suffix == ".toml":
            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml", ""):
            data = yaml.load(text, Loader=UniqueKeyLoader) or {}
        else:
            raise ConfigError(f"config file {p} must end in .yaml, .yml or .toml")
    except DuplicateKeyError as exc:
        raise ConfigError(f"config file {p}: {exc}") from None
    except (yaml.YAMLError, tomllib.TOMLDecodeError) as exc:
        msg = str(exc).replace("\n", " ")
        raise ConfigError(f"config file {p} is not valid: {msg}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of keys, got {type(data).__name__}")
    return normalize(data)


def _shorthand(path: Sequence[str], value: Any) -> Any:
    """Expand ``sampler: uniform`` and ``teams.prey: 'agent_*'`` to their mapping form."""
    if value is None or isinstance(value, dict):
        return value
    top = path[0]
    if len(path) == 1 and top in PLUGIN_SECTIONS:
        return {"name": value}
    if top == "teams" and len(path) == 2:
        return {"agents": value}
    if top == "teams" and len(path) == 3 and path[2] == "algo":
        return {"name": value}
    return value


def normalize(tree: Mapping[str, Any], path: tuple[str, ...] = ()) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        v = _shorthand((*path, str(k)), v)
        if isinstance(v, dict) and not (path[:1] == ("env",) and len(path) >= 1 and k == "kwargs"):
            v = normalize(v, (*path, str(k)))
        if path[:1] == ("teams",) and len(path) == 1 and isinstance(v, dict):
            agents = v.get("agents")
            if isinstance(agents, str):
                v["agents"] = [a.strip() for a in agents.split(",") if a.strip()]
        out[str(k)] = v
    return out


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge; mappings merge key by key, anything else is replaced."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


# --- validation -------------------------------------------------------------------------
def _model_keys(model: type[BaseModel]) -> list[str]:
    return list(model.model_fields)


Sources = Sequence[tuple[str, Mapping[str, Any]]]


def _lookup(tree: Any, parts: Sequence[str]) -> Any:
    for p in parts:
        if not isinstance(tree, Mapping) or p not in tree:
            return _MISSING
        tree = tree[p]
    return tree


_MISSING = object()


def _origin_note(key: str, prefix: str, sources: Sources | None, plugin: str | None) -> str:
    """`` (set in config file F ...)`` when the last source that set ``key`` is a file."""
    parts = key.split(".")
    label, tree = next(
        ((lb, t) for lb, t in reversed(sources or ()) if _lookup(t, parts) is not _MISSING),
        ("", None),
    )
    if not label.startswith("config file"):
        return ""
    note = f" (set in {label}"
    written_for = _lookup(tree, [*prefix.split("."), "name"]) if prefix else _MISSING
    if plugin and isinstance(written_for, str) and written_for != plugin:
        kind = PLUGIN_KINDS.get(prefix.split(".")[-1], "plugin")
        note += (
            f" for {kind} {written_for!r}, but {kind} {plugin!r} is chosen: remove it "
            f"from the file or choose {written_for!r}"
        )
    return note + ")"


def _accepted(fld: Any) -> str:
    """``0 to 4294967295`` from a field's bounds, or ``""``."""
    lo = hi = None
    for m in getattr(fld, "metadata", ()):
        lo = getattr(m, "ge", lo)
        hi = getattr(m, "le", hi)
        if getattr(m, "gt", None) is not None:
            lo = f"more than {m.gt}"
        if getattr(m, "lt", None) is not None:
            hi = f"less than {m.lt}"
    if lo is not None and hi is not None:
        return f"{lo} to {hi}" if not isinstance(lo, str) else f"{lo}, {hi}"
    if lo is not None:
        return f"{lo} or more" if not isinstance(lo, str) else lo
    if hi is not None:
        return f"at most {hi}" if not isinstance(hi, str) else hi
    return ""


def _format_error(
    err: Mapping[str, Any],
    prefix: str,
    model: type[BaseModel],
    sources: Sources | None = None,
    plugin: str | None = None,
) -> str:
    loc = [str(p) for p in err["loc"]]
    key = ".".join([prefix, *loc] if prefix else loc)
    note = _origin_note(key, prefix, sources, plugin)
    if err["type"] == "extra_forbidden":
        sub: type[BaseModel] | None = model
        for part in loc[:-1]:
            fld = sub.model_fields.get(part) if sub else None
            ann = getattr(fld, "annotation", None)
            sub = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        valid = _model_keys(sub) if sub else []
        if prefix and len(loc) == 1 and "name" not in valid:
            valid = ["name", *valid]
        base = ".".join([prefix, *loc[:-1]] if prefix else loc[:-1])
        near = [f"{base}.{v}" if base else v for v in nearest(loc[-1], valid)]
        close = difflib.get_close_matches(loc[-1], valid, n=1, cutoff=0.5)
        hint = f"; did you mean {base + '.' if base else ''}{close[0]}?" if close else ";"
        shown = ", ".join(near[:8]) + (", ..." if len(near) > 8 else "")
        return f"unknown config key {key!r}{note}{hint} valid keys here: {shown}"
    value = err.get("input")
    expected = ""
    fld = model.model_fields.get(loc[0]) if loc else None
    if fld is not None and len(loc) == 1:
        ann = fld.annotation
        name = getattr(ann, "__name__", None) or str(ann).replace("typing.", "")
        accepted = _accepted(fld)
        expected = (
            f" (accepted: {accepted})"
            if accepted
            and err["type"]
            in ("greater_than_equal", "less_than_equal", "greater_than", "less_than")
            else f" (expected {name})"
        )
        if isinstance(value, dict) and value and err["type"] not in ("dict_type", "model_type"):
            sub = next(iter(value))
            return (
                f"cannot set {key}.{sub}{note}: {key} is a single value{expected[:-1]}), "
                f"not a section with keys"
            )
    return f"bad value for {key}: {value!r}{note}: {err['msg']}{expected}"


def validate_model(
    model: type[BaseModel],
    values: Mapping[str, Any],
    prefix: str = "",
    sources: Sources | None = None,
    plugin: str | None = None,
) -> Any:
    """``model(**values)``, with the first error turned into a one-line ConfigError.

    ``sources`` (label -> tree, in merge order) lets the message say which config file set
    a bad key; ``plugin`` is the name chosen for the section ``prefix``.
    """
    try:
        return model(**values)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc.errors()[0], prefix, model, sources, plugin)) from None
    except TypeError as exc:
        raise ConfigError(f"bad config section {prefix or 'top level'}: {exc}") from None


def split_section(section: Mapping[str, Any], key: str) -> tuple[str, dict[str, Any]]:
    """``{"name": "uniform", "delta": 5}`` -> ``("uniform", {"delta": 5})``."""
    name = section.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} needs a name ({key}=NAME); got {name!r}")
    return name, {k: v for k, v in section.items() if k != "name"}


@dataclass
class PluginChoice(Generic[T]):
    """A plugin picked by name, with its validated parameters and the registered item
    (a :class:`~spwrap.samplers.SamplerSpec`, a backend spec or an env pack)."""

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
    try:
        item = catalog.get(name)
    except PluginError as exc:
        raise ConfigError(f"{key}: {exc}") from None
    return PluginChoice(name, validate_model(item.Params, values, key, sources, name), item)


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
        if section.get("name", algo.name) == algo.name:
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
            (:func:`spwrap.registry.get_registry`): a convenience for entry points (the
            CLI, ``spwrap.api``, a user's script) only; code that has a registry passes
            it, and nothing below the entry points looks the process-wide one up.

    Example:
        >>> cfg = load_config(["env=toy", "rounds=2"])  # doctest: +SKIP
    """
    from spwrap.registry import get_registry

    tree: dict[str, Any] = {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}
    sources: list[tuple[str, Mapping[str, Any]]] = []
    if file is not None:
        from_file = load_file(file)
        tree = merge(tree, from_file)
        sources.append((f"config file {file}", from_file))
    from_args = parse_overrides(overrides)
    tree = merge(tree, from_args)
    sources.append(("the overrides", from_args))
    return resolve(tree, registry or get_registry(), sources)


#: Keys that ``resume`` may change: everything else would make the run a different run.
RESUMABLE_KEYS = ("rounds", "check_finite", "executor", "max_parallel", "ray")


def run_identity(cfg: ResolvedConfig) -> dict[str, Any]:
    """What makes a run this run (kept in ``run.db``): the resolved config less the keys
    resume may change (:data:`RESUMABLE_KEYS`) and ``run_dir`` (a run may be moved)."""
    d = json.loads(json.dumps(cfg.as_dict()))
    for key in (*RESUMABLE_KEYS, "run_dir"):
        d.pop(key, None)
    return d


def flatten(tree: Any, prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": "1"}`` (leaf values as JSON): configs compared key
    by key."""
    if isinstance(tree, Mapping):
        out: dict[str, str] = {}
        for k, v in tree.items():
            out |= flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: json.dumps(tree, sort_keys=True)}


def dump_yaml(data: Mapping[str, Any]) -> str:
    return yaml.safe_dump(dict(data), sort_keys=False)
