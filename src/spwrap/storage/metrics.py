"""``RUN/metrics.csv``, the run's human-readable training log, written and read here only.

One row per committed phase of ``spwrap run`` (in commit order) or per trained version of a
:class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper` (in round and team order), columns
:data:`METRIC_FIELDS` (plus the online gauntlet's ``gauntlet_<reference>`` with
``eval_every``). An empty cell is a value not measured; ``nan`` a rate over no episode.
The file is rebuilt whole from ``run.db`` when a run is reopened, so it always matches the
committed phases; a reader may meet a half-written last line, which it skips.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from spwrap.storage.archive import atomic_write

METRICS_FILE = "metrics.csv"
#: The columns of ``metrics.csv``, the same for the trainer's runs and the wrapper's.
METRIC_FIELDS = [
    "round",
    "team",
    "population",
    "version",
    "timesteps",
    "episodes",
    "win_rate",
    "draw_rate",
    "mean_reward",
    "mean_ep_length",
    "elo",
    "seconds",
]


def metrics_path(run_dir: str | Path) -> Path:
    return Path(run_dir) / METRICS_FILE


def write_metrics(
    run_dir: str | Path, rows: Iterable[Mapping[str, Any]], fields: Sequence[str] = METRIC_FIELDS
) -> None:
    """Replace ``metrics.csv`` with ``rows`` (atomically: a reader sees the old file or the
    new one); a key a row lacks is an empty cell."""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(fields))
    w.writeheader()
    for row in rows:
        w.writerow({k: row.get(k) for k in fields})
    atomic_write(metrics_path(run_dir), buf.getvalue().encode())


def append_metrics(
    run_dir: str | Path, row: Mapping[str, Any], fields: Sequence[str] = METRIC_FIELDS
) -> None:
    """Add one row to ``metrics.csv`` (with the header when the file is new)."""
    path = metrics_path(run_dir)
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        if new:
            w.writeheader()
        w.writerow({k: row.get(k) for k in fields})


def read_rows(run_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``metrics.csv`` as text (none when the file is missing or unreadable)."""
    try:
        with open(metrics_path(run_dir), newline="") as f:
            return list(csv.DictReader(f))
    except OSError:
        return []


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of ``metrics.csv`` with numbers parsed as floats, other cells as text."""
    rows = []
    for row in read_rows(run_dir):
        out: dict[str, Any] = {}
        for k, v in row.items():
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                out[k] = v
        rows.append(out)
    return rows


def last_rows(run_dir: str | Path) -> dict[str, dict[str, str]]:
    """Each team's last row of ``metrics.csv`` (none before the first phase)."""
    return {row["team"]: row for row in read_rows(run_dir)}


def win_rates(run_dir: str | Path) -> list[tuple[int, str, float | None]]:
    """``(round, team, win rate)`` of every complete row of ``metrics.csv``, the win rate
    ``None`` where the phase finished no episode (the last line may be half written: a row
    that does not parse is skipped)."""
    parsed: list[tuple[int, str, float | None]] = []
    for r in read_rows(run_dir):
        try:
            wr = r["win_rate"]
            parsed.append((int(r["round"]), str(r["team"]), float(wr) if wr != "" else None))
        except (KeyError, TypeError, ValueError):
            continue
    return parsed
