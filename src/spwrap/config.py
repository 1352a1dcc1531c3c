"""Run configuration: one typed schema, three sources, errors that name the nearest key.

Sources, later ones win: the defaults, an optional ``--config FILE`` (YAML or TOML), then
``key=value`` arguments. A plugin section (``env``, ``sampler``, ``algo``,
``teams.<team>.algo``) takes the plugin's name as a plain value (``sampler=uniform``, short
for ``sampler.name=uniform``) and the plugin's own parameters as dotted keys
(``sampler.delta=5``); those are validated against the parameter model the plugin registered.

Example:
    >>> parse_overrides(["rounds=2", "sampler=uniform", "algo.learning_rate=3e-4"])
    {'rounds': 2, 'sampler': {'name': 'uniform'}, 'algo': {'learning_rate': 0.0003}}
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from spwrap.envpack import PackParams
from spwrap.errors import ConfigError, nearest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PLUGIN_SECTIONS = ("env", "sampler", "algo")


class TeamConfig(BaseModel):
    """Per-team settings: ``teams.<team>=PATTERNS`` or ``teams.<team>.algo=sac``."""

    model_config = ConfigDict(extra="forbid")
    agents: list[str] | None = Field(None, description="agent ids or glob patterns of the team")
    algo: dict[str, Any] | None = Field(None, description="this team's backend and parameters")


class RunConfig(BaseModel):
    """Every top-level key of a run's config."""

    model_config = ConfigDict(extra="forbid")
    env: dict[str, Any] = Field(default_factory=dict, description="env pack and its parameters")
    sampler: dict[str, Any] = Field(default_factory=lambda: {"name": "uniform"})
    algo: dict[str, Any] = Field(default_factory=lambda: {"name": "ppo"})
    teams: dict[str, TeamConfig] = Field(default_factory=dict)
    team_order: list[str] | None = Field(None, description="order in which teams train")
    rounds: int = Field(50, ge=1)
    steps_per_round: int = Field(30_000, ge=1, description="learner timesteps per team per round")
    save_every: int = Field(1, ge=1, description="versions saved per team per round")
    n_envs: int = Field(1, ge=1, description="env copies per learner")
    population_size: int | None = Field(None, ge=1, description="learners per team sharing "
                                        "one archive (default 1; 5 with sampler=population)")
    batched: bool = Field(True, description="use the env pack's batched core if it has one")
    switch: Literal["episode", "rollout"] = "episode"
    seed: int = 0
    run_dir: str | None = None
    opponent_cache: int = Field(64, ge=1, description="frozen policies kept in memory")
    elo_k: float = Field(16.0, gt=0, description="K factor of the learners' online Elo")
    deterministic_opponents: bool = False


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
    parts = key.split(".")
    node = tree
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            nxt = _shorthand(parts[: i + 1], nxt) if nxt is not None else {}
            node[p] = nxt
        node = nxt
    node[parts[-1]] = value


def parse_overrides(args: Sequence[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": 1}, "c": "x"}`` (shorthands normalised)."""
    tree: dict[str, Any] = {}
    for arg in args:
        key, sep, value = arg.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"expected key=value, got {arg!r} (for example rounds=10)")
        set_dotted(tree, key, parse_value(value))
    return normalize(tree)


def load_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``) or TOML (``.toml``) config file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror}") from None
    try:
        if p.suffix == ".toml":
            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml", ""):
            data = yaml.safe_load(text) or {}
        else:
            raise ConfigError(f"config file {p} must end in .yaml, .yml or .toml")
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


def _format_error(err: Mapping[str, Any], prefix: str, model: type[BaseModel]) -> str:
    loc = [str(p) for p in err["loc"]]
    key = ".".join([prefix, *loc] if prefix else loc)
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
        full = [f"{base}.{v}" if base else v for v in valid]
        near = nearest(key, full)
        hint = f"; did you mean {near[0]}?" if near and near[0] in full[: len(full)] else ""
        shown = ", ".join(near[:8]) + (", ..." if len(near) > 8 else "")
        return f"unknown config key {key!r}{hint} valid keys here: {shown}"
    value = err.get("input")
    expected = ""
    fld = model.model_fields.get(loc[0]) if loc else None
    if fld is not None and len(loc) == 1:
        ann = fld.annotation
        expected = f" (expected {getattr(ann, '__name__', None) or str(ann).replace('typing.', '')})"
    return f"bad value for {key}: {value!r}: {err['msg']}{expected}"


def validate_model(model: type[BaseModel], values: Mapping[str, Any], prefix: str = "") -> Any:
    """``model(**values)``, with the first error turned into a one-line ConfigError."""
    try:
        return model(**values)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc.errors()[0], prefix, model)) from None
    except TypeError as exc:
        raise ConfigError(f"bad config section {prefix or 'top level'}: {exc}") from None


def split_section(section: Mapping[str, Any], key: str) -> tuple[str, dict[str, Any]]:
    """``{"name": "uniform", "delta": 5}`` -> ``("uniform", {"delta": 5})``."""
    name = section.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} needs a name ({key}=NAME); got {name!r}")
    return name, {k: v for k, v in section.items() if k != "name"}


@dataclass
class PluginChoice:
    """A plugin picked by name, with its validated parameters."""

    name: str
    params: PackParams
    item: Any = None

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.params.model_dump(mode="json")}


@dataclass
class ResolvedConfig:
    """A config checked against the registry: every plugin found, every parameter typed."""

    raw: RunConfig
    env: PluginChoice
    sampler: PluginChoice
    algo: PluginChoice
    team_algos: dict[str, PluginChoice] = field(default_factory=dict)
    run_dir: Path = Path("runs")

    def as_dict(self) -> dict[str, Any]:
        """The resolved config as plain data (written to ``RUN/config.yaml``)."""
        d = self.raw.model_dump(mode="json")
        d["env"] = self.env.as_dict()
        d["sampler"] = self.sampler.as_dict()
        d["algo"] = self.algo.as_dict()
        for team, choice in self.team_algos.items():
            d["teams"].setdefault(team, {"agents": None, "algo": None})["algo"] = choice.as_dict()
        d["run_dir"] = str(self.run_dir)
        return d


def _choose(catalog_get: Any, section: Mapping[str, Any], key: str) -> PluginChoice:
    from spwrap.errors import PluginError

    name, values = split_section(section, key)
    try:
        item = catalog_get(name)
    except PluginError as exc:
        raise ConfigError(f"{key}: {exc}") from None
    return PluginChoice(name, validate_model(item.Params, values, key), item)


def resolve(raw: Mapping[str, Any], registry: Any) -> ResolvedConfig:
    """Validate a merged raw config against the schema and the registry's plugins."""
    cfg = validate_model(RunConfig, raw)
    if not cfg.env.get("name"):
        raise ConfigError("no env given: pass env=NAME; available: "
                          + ", ".join(registry.env_packs.names()))
    env = _choose(registry.env_pack, cfg.env, "env")
    sampler = _choose(registry.sampler, cfg.sampler, "sampler")
    base_values = getattr(sampler.params, "base_values", None)
    if callable(base_values):  # a sampler over a base sampler: check the base's parameters
        from spwrap.errors import PluginError

        try:
            base = registry.sampler(sampler.params.base)
        except PluginError as exc:
            raise ConfigError(f"sampler.base: {exc}") from None
        validate_model(base.Params, base_values(), "sampler")
    algo = _choose(registry.backend, cfg.algo, "algo")
    team_algos: dict[str, PluginChoice] = {}
    for team, tc in cfg.teams.items():
        if tc.algo is None:
            continue
        section = dict(tc.algo)
        if section.get("name", algo.name) == algo.name:
            section = {**cfg.algo, **section, "name": algo.name}
        team_algos[team] = _choose(registry.backend, section, f"teams.{team}.algo")
    if cfg.run_dir:
        run_dir = Path(cfg.run_dir)
    else:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        run_dir = Path("runs") / f"{env.name}-{sampler.name}-{stamp}"
    return ResolvedConfig(cfg, env, sampler, algo, team_algos, run_dir)


def load_config(overrides: Sequence[str] = (), file: str | Path | None = None,
                registry: Any = None) -> ResolvedConfig:
    """Defaults, then ``file``, then ``key=value`` overrides, validated.

    Example:
        >>> cfg = load_config(["env=toy", "rounds=2"])  # doctest: +SKIP
    """
    from spwrap.registry import get_registry

    tree: dict[str, Any] = {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}
    if file is not None:
        tree = merge(tree, load_file(file))
    tree = merge(tree, parse_overrides(overrides))
    return resolve(tree, registry or get_registry())


def dump_yaml(data: Mapping[str, Any]) -> str:
    return yaml.safe_dump(dict(data), sort_keys=False)
