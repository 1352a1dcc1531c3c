"""The sweep directory's description: ``SWEEP/sweep.yaml``.

A sweep is a grid of ordinary runs, one folder each under ``SWEEP/``. ``sweep.yaml`` holds
the base config shared by every run, the grid (key -> values) and the runs it expands to,
each with its folder name and the grid values it takes::

    base: {env: {name: arena}, rounds: 20}
    grid: {sampler: [uniform, latest], seed: [0, 1]}
    runs:
      - {name: sampler-uniform_seed-0, values: {sampler: uniform, seed: 0}}
      - ...

It is plain YAML (read with ``safe_load``): a sweep directory is data, like a run directory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from spwrap.errors import RunStateError

SWEEP_FILE = "sweep.yaml"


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

    @property
    def keys(self) -> list[str]:
        """The swept keys, in grid order."""
        return list(self.grid)

    def as_dict(self) -> dict[str, Any]:
        return {"base": self.base, "grid": self.grid,
                "runs": [{"name": r.name, "values": r.values} for r in self.runs]}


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
        raise RunStateError(f"{d} is not a sweep: cannot read {f.name} ({exc.strerror})") \
            from None
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        msg = " ".join(str(exc).split())
        raise RunStateError(f"{f} is not a valid sweep file: {msg}") from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list) \
            or not isinstance(data.get("grid"), dict):
        raise RunStateError(f"{f} is not a valid sweep file: it needs grid: and runs:")
    runs = []
    for item in data["runs"]:
        name = item.get("name") if isinstance(item, dict) else None
        if not isinstance(name, str) or not name or "/" in name or name in (".", "..") \
                or name.startswith("."):
            raise RunStateError(f"{f}: run name {name!r} is not a folder name inside the sweep")
        values = item.get("values")
        runs.append(SweepRun(name, dict(values) if isinstance(values, dict) else {}, d / name))
    return Sweep(d, dict(data.get("base") or {}), dict(data["grid"]), runs)
