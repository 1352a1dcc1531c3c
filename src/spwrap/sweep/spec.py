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
(:func:`run_name`). The sweep's own settings (:class:`SweepSettings`) are never part of
a run's config. :func:`spwrap.sweep.plan.plan_sweep` turns a command line and a sweep file
into validated runs; :mod:`spwrap.sweep.driver` trains them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from spwrap.config.files import decode_utf8, load_yaml_text, read_bounded
from spwrap.config.schema import MAX_COUNT
from spwrap.errors import ConfigError, RunStateError
from spwrap.params import StrictCounts

SWEEP_FILE = "sweep.yaml"
#: Characters kept as they are in a run's folder name; any other is written %XX.
SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._+=-")
#: Longest folder name before it is shortened with a hash of its values.
MAX_NAME = 120
_PAIRS = {"[": "]", "{": "}", "(": ")"}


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
    if not f.exists():
        raise RunStateError(f"{d} is not a sweep: it has no {f.name}")
    try:
        data = load_yaml_text(decode_utf8(read_bounded(f, "sweep file"), str(f)), str(f))
    except ConfigError as exc:
        raise RunStateError(f"{f} is not a valid sweep file: {exc}") from None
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


class SweepSettings(StrictCounts):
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
