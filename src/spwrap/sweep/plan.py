"""From a ``spwrap sweep`` command line and a sweep file to validated runs.

:func:`parse_args` sorts the command line into the runs' overrides, the grid axes (the grid
syntax of :mod:`spwrap.sweep.spec`) and the sweep's settings; :func:`read_sweep_file` reads
a sweep file (``base:``, ``grid:``, settings) or a run config file. :func:`plan_sweep`
merges them (or takes the sweep ``SWEEP/sweep.yaml`` describes, to continue it), expands the
grid into named runs and validates every run's config before anything is written
(:class:`SweepPlan`); :func:`check_same_sweep` refuses a sweep directory that holds another
sweep. :mod:`spwrap.sweep.driver` trains the plan.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from spwrap.config.schema import ResolvedConfig, resolve
from spwrap.config.tree import (
    as_overrides,
    flatten,
    format_value,
    load_file,
    merge,
    normalize,
    parse_overrides,
    parse_value,
    set_dotted,
)
from spwrap.config.validation import validate_model
from spwrap.errors import ConfigError, cut
from spwrap.sweep.spec import (
    SETTING_KEYS,
    SWEEP_FILE,
    Sweep,
    SweepRun,
    SweepSettings,
    expand,
    is_sweep,
    load_sweep,
    run_names,
    split_values,
    unquote,
)

#: What ``load_config`` starts from before a file and the overrides.
DEFAULTS = {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}
#: Run keys a sweep may change when it is run again: its runs are resumed to them.
GROWABLE = ("rounds", "check_finite")
#: Most runs one sweep may hold (the product of its grid's axes), checked before expanding.
MAX_RUNS = 10_000


@dataclass(frozen=True)
class Cell:
    """One run of the sweep: its name, grid values, config tree and resolved config."""

    name: str
    values: dict[str, Any]
    tree: dict[str, Any]
    cfg: ResolvedConfig
    dir: Path


@dataclass
class SweepPlan:
    """A sweep, validated and ready: nothing is written until it runs."""

    spec: Sweep
    settings: SweepSettings
    cells: list[Cell]


@dataclass
class CommandLine:
    """``spwrap sweep`` arguments, sorted: the runs' overrides, the grid axes, the settings."""

    tree: dict[str, Any]
    axes: dict[str, list[Any]]
    settings: dict[str, Any]
    keys: list[str]  # the keys of ``tree`` as given


def _check_key(arg: str, key: str) -> None:
    if not key or any(not p for p in key.split(".")):
        raise ConfigError(f"expected key=value, got {arg!r} (for example seed=0,1,2)")


def _distinct(key: str, values: Sequence[Any]) -> list[Any]:
    seen: set[str] = set()
    for v in values:
        text = json.dumps(v, sort_keys=True, default=str)
        if text in seen:
            raise ConfigError(f"grid {key} lists {cut(v)} twice; give each value once")
        seen.add(text)
    return list(values)


def _flat_grid(tree: Mapping[str, Any], where: str, prefix: str = "") -> dict[str, list[Any]]:
    """``{env: {max_cycles: [5, 9]}}`` -> ``{"env.max_cycles": [5, 9]}``."""
    out: dict[str, list[Any]] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            inner = _flat_grid(v, where, key + ".")
        elif isinstance(v, list) and v:
            inner = {key: _distinct(key, v)}
        else:
            raise ConfigError(
                f"{where}: grid.{key} must be a non-empty list of values, got {cut(v)}"
            )
        for k in inner:  # {env: {max_cycles: [..]}} and env.max_cycles: [..] are one key
            if k in out or k.lower() in {o.lower() for o in out}:
                raise ConfigError(
                    f"{where}: grid sets {k} twice (nested and dotted, or twice dotted); "
                    f"give each key once"
                )
        out |= inner
    return out


def _split_settings(tree: dict[str, Any]) -> dict[str, Any]:
    """Take the sweep's own keys out of a config tree; return them."""
    return {k: tree.pop(k) for k in list(tree) if k in SETTING_KEYS}


def read_sweep_file(
    path: str | Path,
) -> tuple[dict[str, Any], dict[str, list[Any]], dict[str, Any]]:
    """``(base, grid, settings)`` of a sweep file (``base:``, ``grid:``, settings), or of a
    run config file (all of it the base, less the sweep's settings)."""
    data = load_file(path)
    if "base" not in data and "grid" not in data:
        settings = _split_settings(data)
        return data, {}, settings
    base = data.pop("base", None) or {}
    grid = data.pop("grid", None) or {}
    if not isinstance(base, Mapping) or not isinstance(grid, Mapping):
        raise ConfigError(f"sweep file {path}: base: and grid: must be mappings of keys")
    settings = _split_settings(data)
    if data:
        bad = next(iter(data))
        raise ConfigError(
            f"sweep file {path}: unknown key {bad!r}; a sweep file holds base:, "
            f"grid: and the sweep settings ({', '.join(SETTING_KEYS)})"
        )
    base = normalize(dict(base))
    for key in [k for k in base if k in SETTING_KEYS]:
        settings.setdefault(key, base.pop(key))
    return base, _flat_grid(grid, f"sweep file {path}"), settings


def as_sweep_args(
    values: Sequence[str] | Mapping[str, Any], keywords: Mapping[str, Any]
) -> list[str]:
    """``spwrap sweep`` arguments from strings, a mapping and keyword arguments (what
    :func:`spwrap.api.sweep` takes): ``grid`` maps keys to the values of an axis, every other
    value is one value (a list is a list, as ``algo.net_arch=[64,64]``).

    Example:
        >>> as_sweep_args([], {"rounds": 2, "grid": {"seed": [0, 1], "sampler": ["a,b", "c"]}})
        ['rounds=2', 'seed=0,1', "sampler='a,b',c"]
    """
    keywords = dict(keywords)
    grid = keywords.pop("grid", None)
    if isinstance(values, Mapping) and "grid" in values:
        values = dict(values)
        grid = {**values.pop("grid"), **(grid or {})}
    out = as_overrides(values, keywords)
    if grid is None:
        return out
    if not isinstance(grid, Mapping):
        raise ConfigError("grid maps keys to lists of values, e.g. grid={'seed': [0, 1]}")
    for key, axis in _flat_grid(grid, "grid").items():
        texts = [format_value(v) for v in axis]
        if len(texts) == 1:
            out.append(f"{key}={texts[0]}")
            continue
        out.append(
            f"{key}=" + ",".join(f"'{t}'" if "," in t and t[:1] not in "[{" else t for t in texts)
        )
    return out


def parse_args(args: Sequence[str]) -> CommandLine:
    """Sort ``spwrap sweep`` arguments into run overrides, grid axes and sweep settings.

    A value with a comma outside brackets, braces and quotes is an axis; a value wholly in
    quotes is that string, commas and all. A later argument for the same key wins.

    Example:
        >>> c = parse_args(["seed=0,1", "rounds=3", "max_parallel=2"])
        >>> c.tree, c.axes, c.settings
        ({'rounds': 3}, {'seed': [0, 1]}, {'max_parallel': 2})
    """
    tree: dict[str, Any] = {}
    axes: dict[str, list[Any]] = {}
    settings: dict[str, Any] = {}
    keys: list[str] = []
    for arg in args:
        key, sep, value = arg.partition("=")
        key = key.strip()
        if not sep:
            raise ConfigError(f"expected key=value, got {arg!r} (for example seed=0,1,2)")
        _check_key(arg, key)
        pieces = split_values(value)
        top = key.split(".")[0]
        if top in SETTING_KEYS:
            if len(pieces) > 1:
                raise ConfigError(
                    f"{key} is a setting of the sweep and takes one value, got {value!r}"
                )
            set_dotted(settings, key, parse_value(unquote(value)[0]))
            continue
        if top == "run_dir":
            raise ConfigError(
                "run_dir is set by the sweep (SWEEP/<run name>); choose the "
                "sweep's folder with sweep_dir=DIR"
            )
        if len(pieces) > 1:
            vals = []
            for p in pieces:
                if not p.strip():
                    raise ConfigError(
                        f"{key}={value}: an empty value between commas; remove the extra comma"
                    )
                text, quoted = unquote(p)
                vals.append(text if quoted else parse_value(text))
            axes.pop(key, None)
            axes[key] = _distinct(key, vals)
            continue
        axes.pop(key, None)  # a later single value wins over an earlier axis
        text, quoted = unquote(value)
        if not quoted:
            parse_overrides([arg])  # the checks spwrap run makes
        set_dotted(tree, key, text if quoted else parse_value(text))
        keys.append(key)
    return CommandLine(normalize(tree), axes, settings, keys)


def differences(
    old: Mapping[str, Any], new: Mapping[str, Any], skip: Sequence[str] = ()
) -> list[str]:
    """``key: old -> new`` for every leaf that differs (top-level keys in ``skip`` aside)."""
    a, b = flatten(old), flatten(new)
    keys = sorted(
        k for k in a.keys() | b.keys() if a.get(k) != b.get(k) and k.split(".")[0] not in skip
    )
    return [f"{k}: {a.get(k, '(unset)')} -> {b.get(k, '(unset)')}" for k in keys]


def _default_dir(base: Mapping[str, Any], grid: Mapping[str, Any]) -> Path:
    env = base.get("env")
    name = env.get("name") if isinstance(env, Mapping) else None
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    label = (
        name
        if isinstance(name, str) and not any(k.split(".")[0] == "env" for k in grid)
        else "sweep"
    )
    return Path("sweeps") / f"{label}-{stamp}"


def plan_sweep(
    args: Sequence[str] = (), config_file: str | Path | None = None, registry: Any = None
) -> SweepPlan:
    """Parse the command line and the sweep file, expand the grid, validate every run.

    ``spwrap sweep sweep_dir=DIR`` alone (or with ``rounds=N``) continues the sweep
    ``DIR/sweep.yaml`` describes. Nothing is written.

    Raises:
        ConfigError: a bad key or value (naming the run when only some runs have it), or
            ``sweep_dir`` holds another sweep.
    """
    from spwrap.plugins.registry import get_registry

    registry = registry or get_registry()
    cli = parse_args(args)
    file_base: dict[str, Any] = {}
    file_grid: dict[str, list[Any]] = {}
    settings_tree: dict[str, Any] = {}
    if config_file is not None:
        file_base, file_grid, settings_tree = read_sweep_file(config_file)
    settings_tree = merge(settings_tree, cli.settings)
    settings = validate_model(SweepSettings, settings_tree)
    check_ray_cpus(settings)
    stored = (
        load_sweep(settings.sweep_dir)
        if settings.sweep_dir and is_sweep(settings.sweep_dir)
        else None
    )
    if (
        stored is not None
        and config_file is None
        and not cli.axes
        and all(k in GROWABLE for k in cli.keys)
    ):  # continue the stored sweep
        base = merge(stored.base, cli.tree)
        grid = {k: list(v) for k, v in stored.grid.items()}
        if "threads" not in settings_tree:
            settings = settings.model_copy(update={"threads": stored.threads})
    else:
        base = merge(merge(DEFAULTS, file_base), cli.tree)
        grid = {k: v for k, v in file_grid.items() if k not in cli.keys}
        grid.update(cli.axes)
    for key in grid:
        _check_key(key, key)
        if key.split(".")[0] in (*SETTING_KEYS, "run_dir"):
            raise ConfigError(
                f"grid key {key!r} is a setting of the sweep, not of its runs; give it one value"
            )
    sweep_dir = Path(settings.sweep_dir) if settings.sweep_dir else _default_dir(base, grid)
    size = math.prod(len(v) for v in grid.values())
    if size > MAX_RUNS:
        shown = " x ".join(f"{len(v)} {k}" for k, v in grid.items())
        raise ConfigError(
            f"the grid has {size} runs ({shown}), more than the {MAX_RUNS} a sweep may "
            f"hold: give fewer values, or split it into several sweeps"
        )
    cells_values = expand(grid)
    sources = [(f"config file {config_file}", file_base)] if config_file else []
    sources.append(("the overrides", cli.tree))
    cells: list[Cell] = []
    errors: list[tuple[str, str]] = []
    for name, values in zip(run_names(cells_values), cells_values):
        tree = copy.deepcopy(base)
        for k, v in values.items():
            set_dotted(tree, k, copy.deepcopy(v))
        tree = normalize(tree)
        tree["run_dir"] = str((sweep_dir / name).absolute())
        tree["threads"] = settings.threads  # the runs' own key: their bits depend on it
        try:
            cfg = resolve(tree, registry, sources)
        except ConfigError as exc:
            errors.append((name, str(exc)))
            continue
        cells.append(Cell(name, values, tree, cfg, sweep_dir / name))
    if not errors:
        errors = _check_cells(cells)
    if errors:
        name, msg = errors[0]
        if len(errors) == len(cells_values) and len({m for _, m in errors}) == 1:
            raise ConfigError(msg)  # every run has it: a base key, not a grid value
        raise ConfigError(
            f"{msg} (in run {name} of the sweep; {len(errors)} of "
            f"{len(cells_values)} runs are invalid)"
        )
    spec = Sweep(
        sweep_dir, base, grid, [SweepRun(c.name, c.values, c.dir) for c in cells], settings.threads
    )
    if stored is not None:
        check_same_sweep(stored, spec)
    return SweepPlan(spec, settings, cells)


def _check_cells(cells: Sequence[Cell]) -> list[tuple[str, str]]:
    """What resolving a run's config cannot tell, for every cell before any folder is made:
    two cells that are the same run once their values are parsed (``seed=1,1.0``), and each
    distinct env's team patterns and factory (the env is made once per distinct env
    config, as the trainer makes it)."""
    from spwrap.errors import SpwrapError
    from spwrap.storage.run_reader import run_teams

    errors: list[tuple[str, str]] = []
    seen: dict[str, str] = {}
    checked: dict[str, str | None] = {}
    for c in cells:
        resolved = {k: v for k, v in c.cfg.as_dict().items() if k != "run_dir"}
        identity = json.dumps(resolved, sort_keys=True, default=str)
        if identity in seen:
            errors.append(
                (
                    c.name,
                    f"runs {seen[identity]} and {c.name} are the same run once their values "
                    f"are read ({', '.join(f'{k}={cut(v, 40)}' for k, v in c.values.items())}); "
                    f"give each value once",
                )
            )
            continue
        seen[identity] = c.name
        env_key = json.dumps(
            [c.cfg.env.as_dict(), {t: tc.agents for t, tc in c.cfg.raw.teams.items()}],
            sort_keys=True,
            default=str,
        )
        if env_key not in checked:
            try:
                run_teams(c.cfg)
                checked[env_key] = None
            except SpwrapError as exc:
                checked[env_key] = str(exc)
        if checked[env_key] is not None:
            errors.append((c.name, str(checked[env_key])))
    return errors


def check_same_sweep(stored: Sweep, new: Sweep) -> None:
    """Refuse to drive a sweep directory with another grid, base or thread count; ``rounds``
    may grow (its runs train further) and ``check_finite`` change."""
    diffs = [f"grid {d}" for d in differences(stored.grid, new.grid)]
    diffs += [f"base {d}" for d in differences(stored.base, new.base, skip=GROWABLE)]
    old_rounds, new_rounds = stored.base.get("rounds"), new.base.get("rounds")
    if isinstance(old_rounds, int) and isinstance(new_rounds, int) and new_rounds < old_rounds:
        diffs.append(
            f"rounds: {old_rounds} -> {new_rounds} (a sweep's rounds may grow, not shrink)"
        )
    if stored.threads != new.threads:
        diffs.append(f"threads: {stored.threads} -> {new.threads} (the runs' bits depend on it)")
    if not diffs and [r.name for r in stored.runs] != [r.name for r in new.runs]:
        diffs.append("the run names")
    if diffs:
        shown = "; ".join(diffs[:3]) + ("; ..." if len(diffs) > 3 else "")
        raise ConfigError(
            f"{stored.dir / SWEEP_FILE} describes another sweep ({shown}); "
            f"give the same grid and base to continue it, or choose another "
            f"sweep_dir="
        )


def check_ray_cpus(settings: SweepSettings) -> None:
    """Refuse runs that need more CPUs than the Ray started here has (``ray.num_cpus_per_run``,
    or ``threads`` by default, above ``ray.num_cpus``): Ray would queue them for ever. A
    cluster's CPUs are checked when the sweep joins it.

    Raises:
        ConfigError: one line with both numbers.
    """
    ray = settings.ray
    if settings.executor != "ray" or ray.address is not None or ray.num_cpus is None:
        return
    per = ray.num_cpus_per_run or float(settings.threads)
    if per > ray.num_cpus:
        key = "ray.num_cpus_per_run" if ray.num_cpus_per_run else "threads"
        raise ConfigError(
            f"{key}={per:g} is more than ray.num_cpus={ray.num_cpus}: no run could ever "
            f"start; lower {key} or raise ray.num_cpus"
        )
