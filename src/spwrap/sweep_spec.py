"""The sweep directory's description (``SWEEP/sweep.yaml``), the grid syntax and run names.

A sweep is a grid of ordinary runs, one folder each under ``SWEEP/``. ``sweep.yaml`` holds
the base config shared by every run, the grid (key -> values), the torch threads of each
run and the runs the grid expands to, each with its folder name and the grid values it
takes::

    base: {env: {name: arena}, rounds: 20}
    grid: {sampler: [uniform, latest], seed: [0, 1]}
    threads: 1
    runs:
      - {name: sampler-uniform_seed-0, values: {sampler: uniform, seed: 0}}
      - ...

It is plain YAML (read with ``safe_load``): a sweep directory is data, like a run directory.

On the command line a value with commas outside brackets, braces and quotes is a grid axis
(Hydra's multirun convention): ``seed=0,1,2`` is three values, ``algo.net_arch=[64,64]`` one
list, ``teams.prey='agent_0,agent_1'`` one string (the quotes go). The grid is the product
of its axes, the first axis varying slowest; each run is named from its grid values
(:func:`run_name`). :func:`plan_sweep` turns a command line and a sweep file into
validated runs (:class:`SweepPlan`); :mod:`spwrap.sweep` trains them.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from spwrap.config import (
    MAX_COUNT,
    ResolvedConfig,
    flatten,
    load_file,
    merge,
    normalize,
    parse_overrides,
    parse_value,
    resolve,
    set_dotted,
    validate_model,
)
from spwrap.errors import ConfigError, RunStateError

SWEEP_FILE = "sweep.yaml"
#: Characters kept as they are in a run's folder name; any other is written %XX.
SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._+=-")
#: Longest folder name before it is shortened with a hash of its values.
MAX_NAME = 120
_PAIRS = {"[": "]", "{": "}", "(": ")"}
#: What ``load_config`` starts from before a file and the overrides.
DEFAULTS = {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}
#: Run keys a sweep may change when it is run again: its runs are resumed to them.
GROWABLE = ("rounds", "check_finite")


@dataclass(frozen=True)
class SweepRun:
    """One cell of the grid: its folder name and the value of each swept key."""

    name: str
    values: dict[str, Any]
    dir: Path


@dataclass(frozen=True)
class Sweep:
    """A sweep directory: base config, grid, and the runs of the grid in order."""

    dir: Path
    base: dict[str, Any]
    grid: dict[str, list[Any]]
    runs: list[SweepRun] = field(default_factory=list)
    threads: int = 1

    @property
    def keys(self) -> list[str]:
        """The swept keys, in grid order."""
        return list(self.grid)

    def as_dict(self) -> dict[str, Any]:
        return {
            "base": self.base,
            "grid": self.grid,
            "threads": self.threads,
            "runs": [{"name": r.name, "values": r.values} for r in self.runs],
        }


def is_sweep(path: str | Path) -> bool:
    """Whether ``path`` is a sweep directory (it holds ``sweep.yaml``)."""
    return (Path(path) / SWEEP_FILE).is_file()


def load_sweep(path: str | Path) -> Sweep:
    """Read ``SWEEP/sweep.yaml``; every run folder name must stay inside the sweep."""
    d = Path(path)
    f = d / SWEEP_FILE
    try:
        data = yaml.safe_load(f.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RunStateError(f"{d} is not a sweep: cannot read {f.name} ({exc.strerror})") from None
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        msg = " ".join(str(exc).split())
        raise RunStateError(f"{f} is not a valid sweep file: {msg}") from None
    if (
        not isinstance(data, dict)
        or not isinstance(data.get("runs"), list)
        or not isinstance(data.get("grid"), dict)
    ):
        raise RunStateError(f"{f} is not a valid sweep file: it needs grid: and runs:")
    runs = []
    for item in data["runs"]:
        name = item.get("name") if isinstance(item, dict) else None
        if (
            not isinstance(name, str)
            or not name
            or "/" in name
            or name in (".", "..")
            or name.startswith(".")
        ):
            raise RunStateError(f"{f}: run name {name!r} is not a folder name inside the sweep")
        values = item.get("values")
        runs.append(SweepRun(name, dict(values) if isinstance(values, dict) else {}, d / name))
    threads = data.get("threads", 1)
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise RunStateError(f"{f}: threads {threads!r} is not a positive integer")
    return Sweep(d, dict(data.get("base") or {}), dict(data["grid"]), runs, threads)


# --- the grid syntax ----------------------------------------------------------------------
def split_values(text: str) -> list[str]:
    """``"a,[1,2],'x,y'"`` -> ``["a", "[1,2]", "'x,y'"]``: commas outside brackets, braces
    and quotes separate values. A quote opens only at the start of a value (``it's`` is
    one value).

    Raises:
        ConfigError: a bracket or quote is left open.
    """
    parts: list[str] = []
    cur: list[str] = []
    closers: list[str] = []
    quote = ""
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""
            continue
        if ch in "'\"" and not cur and not closers:
            quote = ch
        elif ch in _PAIRS:
            closers.append(_PAIRS[ch])
        elif closers and ch == closers[-1]:
            closers.pop()
        elif ch == "," and not closers:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    if quote or closers:
        what = f"quote {quote}" if quote else f"bracket (missing {closers[-1]})"
        raise ConfigError(
            f"value {text!r} has an unclosed {what}; close it, or quote the whole value"
        )
    parts.append("".join(cur))
    return parts


def unquote(text: str) -> tuple[str, bool]:
    """``"'a,b'"`` -> ``("a,b", True)``; a value not wholly in matching quotes is kept."""
    if len(text) >= 2 and text[0] in "'\"" and text[-1] == text[0]:
        return text[1:-1], True
    return text, False


def expand(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The cells of a grid: every combination of its values, the first key varying slowest."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, Mapping):
        return "+".join(f"{k}={_text(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return "+".join(_text(v) for v in value)
    return str(value)


def _safe(text: str) -> str:
    return "".join(ch if ch in SAFE else "".join(f"%{b:02X}" for b in ch.encode()) for ch in text)


def _digest(values: Mapping[str, Any]) -> str:
    blob = json.dumps(values, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:10]


def run_name(values: Mapping[str, Any]) -> str:
    """The folder name of a run: ``sampler-uniform_seed-0`` for ``{sampler: uniform, seed:
    0}``. Characters other than letters, digits and ``._+=-`` are written ``%XX`` (no
    ``/``, no spaces, no shell globs); a name longer than :data:`MAX_NAME` is cut and ends
    with a hash of the values. A grid with no axis has one run, ``run``."""
    if not values:
        return "run"
    name = "_".join(f"{_safe(k)}-{_safe(_text(v))}" for k, v in values.items())
    if len(name) > MAX_NAME:
        name = f"{name[: MAX_NAME - 11]}-{_digest(values)}"
    return name


def run_names(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    """:func:`run_name` of every cell, with a hash of its values added where two names
    would be the same folder (also on a case-insensitive filesystem)."""
    names = [run_name(c) for c in cells]
    seen: dict[str, int] = {}
    for n in names:
        seen[n.lower()] = seen.get(n.lower(), 0) + 1
    return [
        f"{n[: MAX_NAME - 11]}-{_digest(c)}" if seen[n.lower()] > 1 else n
        for n, c in zip(names, cells)
    ]


# --- the sweep's own settings ---------------------------------------------------------------
class RaySettings(BaseModel):
    """``ray.*`` of a sweep."""

    model_config = ConfigDict(extra="forbid")
    address: str | None = Field(
        None,
        description="a Ray cluster to join (auto, "
        "ray://host:10001); default: start Ray on this machine",
    )
    num_cpus_per_run: float | None = Field(
        None, gt=0, le=MAX_COUNT, description="CPUs Ray reserves per run (default: threads)"
    )
    num_cpus: int | None = Field(
        None, ge=1, le=MAX_COUNT, description="CPUs of a Ray started here (default: all)"
    )


class SweepSettings(BaseModel):
    """The sweep's own keys: never part of a run's config."""

    model_config = ConfigDict(extra="forbid")
    sweep_dir: str | None = Field(None, description="default sweeps/<env>-<UTC time>")
    executor: Literal["local", "ray"] = "local"
    max_parallel: int | None = Field(
        None,
        ge=1,
        le=MAX_COUNT,
        description="runs at once (default: cores / threads, or Ray's CPUs / ray.num_cpus_per_run)",
    )
    threads: int = Field(
        1,
        ge=1,
        le=4096,
        description="torch threads of each run; part of "
        "what a run computes, so fixed for the sweep",
    )
    crosstest: bool = Field(True, description="the grouped crosstest of the runs at the end")
    ray: RaySettings = Field(default_factory=lambda: RaySettings())


SETTING_KEYS = tuple(SweepSettings.model_fields)


# --- from the command line and a sweep file to validated runs ------------------------------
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
            raise ConfigError(f"grid {key} lists {v!r} twice; give each value once")
        seen.add(text)
    return list(values)


def _flat_grid(tree: Mapping[str, Any], where: str, prefix: str = "") -> dict[str, list[Any]]:
    """``{env: {max_cycles: [5, 9]}}`` -> ``{"env.max_cycles": [5, 9]}``."""
    out: dict[str, list[Any]] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out |= _flat_grid(v, where, key + ".")
        elif isinstance(v, list) and v:
            out[key] = _distinct(key, v)
        else:
            raise ConfigError(f"{where}: grid.{key} must be a non-empty list of values, got {v!r}")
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
    from spwrap.registry import get_registry

    registry = registry or get_registry()
    cli = parse_args(args)
    file_base: dict[str, Any] = {}
    file_grid: dict[str, list[Any]] = {}
    settings_tree: dict[str, Any] = {}
    if config_file is not None:
        file_base, file_grid, settings_tree = read_sweep_file(config_file)
    settings_tree = merge(settings_tree, cli.settings)
    settings = validate_model(SweepSettings, settings_tree)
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
