"""A run's config as a plain tree, before it is checked: ``key=value`` arguments parsed,
YAML and TOML files loaded, sources merged; flattened and dumped for the run directory.

The plugin sections (:data:`PLUGIN_SECTIONS`, and each team's ``algo``) take the plugin's
name as a plain value: :func:`normalize` expands ``sampler: uniform`` to ``sampler: {name:
uniform}`` and ``teams.prey: 'agent_*'`` to ``teams.prey: {agents: [agent_*]}``, so that
trees from every source merge key by key (:func:`merge`). :mod:`spwrap.config.schema` validates
the merged tree.

Example:
    >>> parse_overrides(["rounds=2", "sampler=uniform", "algo.learning_rate=3e-4"])
    {'rounds': 2, 'sampler': {'name': 'uniform'}, 'algo': {'learning_rate': 0.0003}}
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from spwrap.config.files import (
    MAX_DEPTH,
    check_depth,
    decode_utf8,
    load_toml_text,
    load_yaml_text,
    read_bounded,
)
from spwrap.errors import ConfigError, cut

#: The top-level sections that name a plugin (``env=NAME`` for ``env.name=NAME``).
PLUGIN_SECTIONS = ("env", "sampler", "algo")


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
            return check_depth(json.loads(s), f"the value {cut(text, 60)}")
        except json.JSONDecodeError:
            pass
        except RecursionError:
            raise ConfigError(f"{cut(text)}: nests deeper than {MAX_DEPTH} levels") from None
        try:
            return load_yaml_text(s, "the value")
        except ConfigError as exc:
            if "refused" in str(exc) or "deeper" in str(exc):
                raise ConfigError(f"{cut(text)}: {exc}") from None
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
                    f"({where}={cut(node[p])}), not a section with keys"
                )
        node[p] = nxt
        node = nxt
    old, new = node.get(parts[-1]), _shorthand(parts, value)
    if isinstance(old, dict) and isinstance(new, dict):
        new = merge(old, new)
    elif isinstance(old, dict) and old and new is not None:
        sub = next(iter(old))
        raise ConfigError(
            f"cannot set both {key}.{sub} and {key}={cut(value)}: {key} is a single "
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
            raise ConfigError(f"expected key=value, got {cut(arg)} (for example rounds=10)")
        parts = key.split(".")
        if not value.strip() and len(parts) == 3 and parts[0] == "teams" and parts[2] == "algo":
            raise ConfigError(
                f"{key} needs a backend name: {key}=NAME (see spwrap plugins), "
                f"or leave it out to use algo"
            )
        set_dotted(tree, key, parse_value(value))
    return normalize(tree)


def format_value(value: Any) -> str:
    """A Python value as the ``value`` of a ``key=value`` argument that :func:`parse_value`
    reads back (``True`` -> ``true``, ``None`` -> ``null``, lists and mappings as JSON)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (list, tuple, dict)):
        try:
            return json.dumps(value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"value {value!r} cannot be written as JSON: {exc}") from None
    if isinstance(value, Path):
        return str(value)
    return str(value) if isinstance(value, str) else repr(value)


def as_overrides(
    values: Sequence[str] | Mapping[str, Any] = (),
    keywords: Mapping[str, Any] | None = None,
    leaf: Any = format_value,
) -> list[str]:
    """``key=value`` strings from strings, a mapping or keyword arguments (later wins): what
    ``spwrap.api`` takes, checked as the command line's are.

    A nested mapping becomes dotted keys (``{"algo": {"name": "ppo", "n_epochs": 5}}`` ->
    ``algo.name=ppo algo.n_epochs=5``), except ``env.kwargs``, kept whole; ``leaf`` formats
    a value.

    Example:
        >>> as_overrides(["rounds=2"], {"algo": {"name": "ppo", "learning_rate": 3e-4}})
        ['rounds=2', 'algo.name=ppo', 'algo.learning_rate=0.0003']
    """
    if isinstance(values, str):
        raise ConfigError(f"give the overrides as a list of key=value strings, not {values!r}")
    out: list[str] = []

    def add(prefix: str, tree: Mapping[Any, Any]) -> None:
        for k, v in tree.items():
            if not isinstance(k, str) or not k:
                raise ConfigError(f"config keys are strings; got {k!r} under {prefix or 'top'}")
            key = f"{prefix}.{k}" if prefix else k
            if isinstance(v, Mapping) and v and key != "env.kwargs":
                add(key, v)
            else:
                out.append(f"{key}={leaf(dict(v) if isinstance(v, Mapping) else v)}")

    if isinstance(values, Mapping):
        add("", values)
    else:
        out.extend(str(v) for v in values)
    add("", dict(keywords or {}))
    return out


def load_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``) or TOML (``.toml``) config file (UTF-8), bounded as
    every file spwrap reads (:mod:`spwrap.config.files`: a regular file, at most
    :data:`~spwrap.config.files.MAX_CONFIG_BYTES`, nesting and aliases limited)."""
    p = Path(path)
    if p.suffix not in (".toml", ".yaml", ".yml", ""):
        raise ConfigError(f"config file {p} must end in .yaml, .yml or .toml")
    what = f"config file {p}"
    text = decode_utf8(read_bounded(p, "config file"), what)
    if p.suffix == ".toml":
        data = load_toml_text(text, what)
    else:
        data = load_yaml_text(text, what)
        data = {} if data is None else data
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
