"""The results page of a sweep: ``docs/results.md`` and its figures, every number read from
the sweep's outputs (``python scripts/results.py SWEEP``).

:func:`evaluate_sweep` runs, on every finished run of the sweep, the gauntlet
(:func:`~.commands.gauntlet`) and the master tournament (:func:`~.commands.tournament`),
then the grouped crosstest of the sweep (:func:`~.grouped.grouped_crosstest`). Each plays
its matches through the cached match engine, so a second call plays nothing and is quick.
:func:`write_results` (in :mod:`.page`) turns that into the page.

What the page shows, per group of the sweep (one group per sampler in a ``sampler x seed``
grid): the crosstest gain with its 95% interval over seeds and the ranking; the progress
score of the runs' tournaments (mean and interval over seeds); the gauntlet curves (win rate
against each fixed reference over rounds, mean over seeds) and the first, peak and last
version's gauntlet win rates; one run's tournament heatmap and a GIF of its latest
versions playing; the runs' own records of wall time and steps; the machine; the sweep's
config; the command that regenerates the page. A human's discussion may be included
verbatim, provided it carries no number (:func:`check_discussion`): the numbers live in the
generated tables, so the words cannot go stale against them.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from spwrap.config.files import decode_utf8, read_bounded
from spwrap.errors import ConfigError
from spwrap.evaluation.grouped import GroupedCrosstest, finished_runs, grouped_crosstest
from spwrap.storage.metrics import read_metrics
from spwrap.storage.store import RunStore
from spwrap.sweep.spec import Sweep, SweepRun, load_sweep

__all__ = [
    "RunRecord",
    "SweepEvaluation",
    "check_discussion",
    "evaluate_sweep",
    "machine_info",
    "run_record",
]

Log = Callable[[str], None]


@dataclass
class RunRecord:
    """What a run recorded of its own training: phases, learner steps and seconds.

    ``seconds`` is the sum of the ``seconds`` column of ``metrics.csv`` (each phase's
    training time); ``span`` the time from the run's first to its last phase commit in
    ``run.db`` (training plus saving, the online tournament and any pause between a stop
    and a resume); ``steps`` the learner timesteps of every team and population;
    ``rebuild`` the sweep command of a slim copy (:mod:`.slim`).
    """

    name: str
    phases: int
    steps: int
    seconds: float
    span: float | None
    #: the sweep command that rebuilds the run, when it is a slim copy (else ``None``)
    rebuild: str | None = None


@dataclass
class SweepEvaluation:
    """The evaluations of a sweep's finished runs (``runs[i]`` is ``members[i]``); the
    sweep is the grouped crosstest's (:attr:`sweep`)."""

    members: list[SweepRun]
    notes: list[str]
    gauntlets: dict[str, Any]
    tournaments: dict[str, Any]
    grouped: GroupedCrosstest
    records: dict[str, RunRecord]
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    played: int = 0
    #: evaluation (gauntlet, tournament, crosstest) -> run (or the sweep) -> the notice that
    #: every episode of some matches was the same episode
    identical: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def sweep(self) -> Sweep:
        return self.grouped.sweep

    def group_runs(self) -> dict[str, list[str]]:
        """Group label -> its runs, in rank order (best group first)."""
        return {g.label: list(g.runs) for g in self.grouped.groups}


def _seconds_between(first: str | None, last: str | None) -> float | None:
    if not first or not last:
        return None
    try:
        return (datetime.fromisoformat(last) - datetime.fromisoformat(first)).total_seconds()
    except ValueError:
        return None


def run_record(run: SweepRun) -> RunRecord:
    """The run's own records of its training (``metrics.csv``, the ``phases`` of run.db)."""
    rows = read_metrics(run.dir)
    seconds = sum(float(r["seconds"]) for r in rows if isinstance(r.get("seconds"), float))
    last: dict[tuple[str, Any], float] = {}
    for r in rows:
        ts = r.get("timesteps")
        if isinstance(ts, float):
            key = (str(r.get("team")), r.get("population"))
            last[key] = max(last.get(key, 0.0), ts)
    store = RunStore.reader(run.dir / "run.db")
    try:
        first, end = store.phase_span()
        slim = store.slim()
    finally:
        store.close()
    return RunRecord(
        run.name,
        len(rows),
        int(sum(last.values())),
        seconds,
        _seconds_between(first, end),
        slim.command if slim is not None else None,
    )


def _options(
    episodes: int | None, every: int | None, env: Mapping[str, Any], keys: Sequence[str]
) -> list[str]:
    out = []
    if episodes is not None and "episodes" in keys:
        out.append(f"episodes={episodes}")
    if every is not None and "every" in keys:
        out.append(f"every={every}")
    out += [f"env.{k}={v}" for k, v in env.items()]
    return out


def evaluate_sweep(
    sweep_dir: str | Path,
    episodes: int | None = None,
    every: int | None = None,
    env: Mapping[str, Any] | None = None,
    registry: Any = None,
    log: Log | None = None,
    executor: Sequence[str] = (),
    search_radius: int | None = None,
) -> SweepEvaluation:
    """Gauntlet and tournament of every finished run of the sweep, and its grouped crosstest
    (written to ``SWEEP/crosstest.json``); matches already in a run's cache are not played.

    Args:
        sweep_dir: the sweep directory (``SWEEP/sweep.yaml``).
        episodes: episodes per match of the three evaluations (default: each one's own,
            gauntlet 20, tournament and crosstest 3).
        every: every k-th version in the gauntlet and the tournament (default: theirs,
            1 and 3).
        env: evaluation overrides of the env's parameters (default: the evaluation
            default ``randomize=true`` where the pack has it).
        registry: plugins (the process-wide registry by default).
        log: called with one line per evaluation done.
        executor: where the matches are played, ``["executor=local", "max_parallel=2"]``
            (default: this process); the same results and cache rows either way.
        search_radius: the crosstest's rounds searched for each run's best version
            (default: the crosstest's own, 3; 1 takes each run's last versions).

    Raises:
        RunStateError: fewer than two finished runs, or a run that cannot be evaluated.
    """
    from spwrap.evaluation.commands import gauntlet, tournament

    say = log or (lambda _line: None)
    identical: dict[str, dict[str, str]] = {"gauntlet": {}, "tournament": {}, "crosstest": {}}
    env = dict(env or {})
    sweep = load_sweep(sweep_dir)
    members, notes = finished_runs(sweep)
    gopts = [*_options(episodes, every, env, ("episodes", "every")), *executor]
    topts = [*_options(episodes, every, env, ("episodes", "every")), *executor]
    copts = [*_options(episodes, every, env, ("episodes",)), *executor]
    if search_radius is not None:
        copts.append(f"search_radius={search_radius}")
    gauntlets: dict[str, Any] = {}
    tournaments: dict[str, Any] = {}
    played = 0
    for m in members:
        with _notices(identical["gauntlet"], m.name):
            g = gauntlet(m.dir, gopts, registry)
        with _notices(identical["tournament"], m.name):
            t = tournament(m.dir, topts, registry)
        gauntlets[m.name], tournaments[m.name] = g, t
        played += g.played + t.played
        say(
            f"{m.name}: gauntlet {g.played} episodes played, {g.cached} from the cache; "
            f"tournament {t.played} played, {t.cached} from the cache"
        )
    with _notices(identical["crosstest"], sweep.dir.name), _workers(copts):
        grouped = grouped_crosstest(sweep, copts, registry, finished=(members, notes))
    cr = grouped.crosstest
    played += cr.played
    say(f"grouped crosstest: {cr.played} episodes played, {cr.cached} from the cache")
    first = members[0].name
    options = {
        "gauntlet": dict(gauntlets[first].options),
        "tournament": dict(tournaments[first].options),
        "crosstest": dict(cr.options),
    }
    records = {m.name: run_record(m) for m in members}
    return SweepEvaluation(
        members, notes, gauntlets, tournaments, grouped, records, options, played, identical
    )


def _workers(options: Sequence[str]) -> AbstractContextManager[None]:
    """The matches played inside go to the workers ``options`` name (``executor=``), as the
    tournament and gauntlet commands do for themselves."""
    from spwrap.evaluation.engine.workers import playing_as
    from spwrap.evaluation.options import CrosstestOptions, parse_options

    return playing_as(parse_options(options, CrosstestOptions, "crosstest"))


@contextmanager
def _notices(into: dict[str, str], name: str) -> Iterator[None]:
    """Record the :class:`~.scoring.IdenticalEpisodes` notice of the evaluation inside as
    ``into[name]`` (instead of printing it); other warnings pass through."""
    from spwrap.evaluation.scoring import IdenticalEpisodes

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", IdenticalEpisodes)
        yield
    for w in seen:
        if w.category is IdenticalEpisodes:
            into[name] = str(w.message)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


# --- the discussion -------------------------------------------------------------------------
def check_discussion(text: str, where: str = "--discussion") -> str:
    """The discussion's markdown, refused when it carries a digit outside code spans and
    code blocks (the page's numbers come from the sweep; words about them cannot go stale).

    Raises:
        ConfigError: one line naming the first line with a digit.
    """
    from markdown_it import MarkdownIt

    lines = text.splitlines()
    for tok in MarkdownIt("commonmark").parse(text):
        if tok.type in ("fence", "code_block"):
            continue
        parts = [tok] if tok.type == "html_block" else list(tok.children or [])
        for part in parts:
            if part.type in ("text", "html_inline", "html_block") and any(
                c.isdigit() for c in part.content
            ):
                line = tok.map[0] + 1 if tok.map else 1
                if tok.map:  # the line of the block on which the digit is
                    for k in range(tok.map[0], tok.map[1]):
                        if k < len(lines) and any(c.isdigit() for c in lines[k]):
                            line = k + 1
                            break
                word = next(w for w in part.content.split() if any(c.isdigit() for c in w))
                raise ConfigError(
                    f"{where}: line {line} has a number ({word!r}) outside a code span; "
                    f"the discussion must carry no numbers (the generated tables and "
                    f"figures do): say it in words, or put it in `code`"
                )
    return text


def read_discussion(path: str | Path) -> str:
    """The checked discussion file (see :func:`check_discussion`).

    Raises:
        ConfigError: the file cannot be read, or it carries a number.
    """
    p = Path(path)
    try:  # bounded as every file spwrap reads: a regular file, at most 1 MiB
        text = decode_utf8(read_bounded(p, "--discussion"), f"--discussion {p}")
    except ConfigError as exc:
        raise ConfigError(f"{exc}; give a markdown file") from None
    return check_discussion(text, f"--discussion {p}")


# --- the machine ----------------------------------------------------------------------------
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Hardware", "Processor") and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine_info() -> dict[str, str]:
    """CPU model (``/proc/cpuinfo``), cores (``os.cpu_count``), OS, Python and the versions
    of the packages that train and evaluate."""
    return {
        "CPU": _cpu_model(),
        "cores": str(os.cpu_count() or "unknown"),
        "OS": platform.platform(),
        "Python": platform.python_version(),
        "torch": _version("torch"),
        "stable-baselines3": _version("stable-baselines3"),
        "spwrap": _version("spwrap"),
    }
