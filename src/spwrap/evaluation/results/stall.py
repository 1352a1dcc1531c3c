"""Where learning stalls: hypotheses measured against a baseline group of the page's sweep,
each by its gauntlet against the pack's fixed references.

A hypothesis is either a sweep of its own (``--stall SWEEP``: the baseline's config with one
thing changed, such as a shaped reward or random starts in training; one hypothesis per
group of its grid) or an evaluation-only change (``--stall-env KEY=VALUE``: the baseline's
own runs played again with an env parameter changed, such as a weaker scripted bot). The
baseline is the group of the page's sweep whose grid values are the stall sweep's base
config (for ``sampler=latest``, the sweep's ``latest`` runs, the same seeds).

Each hypothesis is shown as the baseline is: the gauntlet levels of its runs
(:func:`~.summary.gauntlet_levels`), so a hypothesis that lifts the last version's win rate
against a bot above the baseline's interval is told apart from one that does not.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spwrap.errors import ConfigError, reading_runs
from spwrap.evaluation.grouped import finished_runs, group_keys, group_label
from spwrap.evaluation.results.evaluate import SweepEvaluation
from spwrap.evaluation.results.summary import Level, gauntlet_levels
from spwrap.sweep.spec import Sweep, load_sweep

__all__ = ["BASELINE", "Hypothesis", "baseline_label", "evaluate_stall", "gauntlet_options"]

Log = Callable[[str], None]

#: The label of the baseline row.
BASELINE = "baseline"


@dataclass
class Hypothesis:
    """One row group of the stall table: what changed, how, on which runs, and the levels."""

    label: str
    #: ``training`` (a sweep of its own) or ``evaluation`` (the baseline's runs replayed)
    kind: str
    source: str
    runs: list[str]
    levels: list[Level] = field(default_factory=list)


def baseline_label(page: SweepEvaluation, stall: Sweep) -> str:
    """The page sweep's group whose grid values are the stall sweep's base config.

    Raises:
        ConfigError: the stall sweep's base has no value for a grid key of the page's sweep,
            or no group of the page's sweep has those values.
    """
    keys = group_keys(page.sweep)
    missing = [k for k in keys if k not in stall.base]
    if missing:
        raise ConfigError(
            f"--stall {stall.dir}: its base config sets no {', '.join(missing)}; the "
            f"baseline is the group of {page.sweep.dir.name} with the stall sweep's "
            f"{', '.join(keys)}"
        )
    label = group_label({k: stall.base[k] for k in keys}, keys)
    groups = page.group_runs()
    if label not in groups:
        raise ConfigError(
            f"--stall {stall.dir}: its base is {label}, which is no finished group of "
            f"{page.sweep.dir.name} (groups: {', '.join(groups)})"
        )
    return label


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    return ",".join(map(str, v)) if isinstance(v, list | tuple) else str(v)


def gauntlet_options(page: SweepEvaluation) -> list[str]:
    """The page's gauntlet settings as options (``episodes=5 every=5 ... env.K=V``), played
    in this process: every row of the stall table is measured as the page's gauntlet is."""
    opts = page.options["gauntlet"]
    keys = ("every", "episodes", "deterministic", "seed", "metric", "references", "n_envs")
    out = [f"{k}={_text(opts[k])}" for k in keys if opts.get(k) is not None]
    return out + [f"env.{k}={_text(v)}" for k, v in (opts.get("env") or {}).items()]


def _gauntlet_dict(run_dir: Path, options: Sequence[str], env: Mapping[str, Any]) -> Any:
    """The gauntlet of ``run_dir`` with ``env`` on top of the options, played (or read from
    the run's match cache) without writing its outputs: the run's own ``gauntlet.json`` stays
    the one of its default settings."""
    from spwrap.evaluation.engine.evalrun import EvalRun
    from spwrap.evaluation.gauntlet import run_gauntlet
    from spwrap.evaluation.options import GauntletOptions, parse_options

    given = [*options, *(f"env.{k}={_text(v)}" for k, v in env.items())]
    opts = parse_options(given, GauntletOptions, "gauntlet")
    with reading_runs([run_dir]), EvalRun(run_dir, None, opts.env, defaults=True) as run:
        return run_gauntlet(run.require_versions(), opts)


def evaluate_stall(
    page: SweepEvaluation,
    sweeps: Sequence[str | Path],
    eval_envs: Sequence[Mapping[str, Any]],
    log: Log | None = None,
) -> list[Hypothesis]:
    """The baseline and every hypothesis, in the order given (baseline first).

    Args:
        page: the evaluation of the page's sweep (its baseline group's gauntlets are reused).
        sweeps: stall sweeps, each the baseline's config with one thing changed in training.
        eval_envs: evaluation-only hypotheses, each env overrides the baseline's runs are
            played with.
        log: called with one line per evaluation done.

    Raises:
        ConfigError: a stall sweep whose base is no group of the page's sweep.
        RunStateError: a stall sweep with fewer than two finished runs.
    """
    from spwrap.evaluation.commands import gauntlet

    say = log or (lambda _line: None)
    options = gauntlet_options(page)
    stalls = [load_sweep(s) for s in sweeps]
    labels = {baseline_label(page, s) for s in stalls}
    if not labels:
        labels = {next(iter(page.group_runs()))} if eval_envs else set()
    if len(labels) > 1:
        raise ConfigError(
            f"--stall: the sweeps have different baselines ({', '.join(sorted(labels))}); "
            f"give stall sweeps of one base config"
        )
    if not labels:
        return []
    label = labels.pop()
    base_runs = page.group_runs()[label]
    out = [
        Hypothesis(
            f"{BASELINE} ({label})",
            "training",
            page.sweep.dir.name,
            base_runs,
            gauntlet_levels([page.gauntlets[n].as_dict() for n in base_runs]),
        )
    ]
    for s in stalls:
        members, _notes = finished_runs(s)
        keys = group_keys(s)
        groups: dict[str, list[Any]] = {}
        for m in members:
            g = gauntlet(m.dir, options)
            say(f"{s.dir.name}/{m.name}: gauntlet {g.played} episodes played, {g.cached} cached")
            groups.setdefault(group_label(m.values, keys), []).append((m.name, g.as_dict()))
        for glabel, items in groups.items():
            out.append(
                Hypothesis(
                    glabel,
                    "training",
                    s.dir.name,
                    [n for n, _ in items],
                    gauntlet_levels([d for _, d in items]),
                )
            )
    base_dirs = {m.name: m.dir for m in page.members}
    for env in eval_envs:
        dicts = []
        for n in base_runs:
            g = _gauntlet_dict(base_dirs[n], options, env)
            say(f"{n} with {env}: gauntlet {g.played} episodes played, {g.cached} cached")
            dicts.append(g.as_dict())
        text = ", ".join(f"env.{k}={v}" for k, v in env.items())
        out.append(
            Hypothesis(
                f"{text} (evaluation only)",
                "evaluation",
                page.sweep.dir.name,
                base_runs,
                gauntlet_levels(dicts),
            )
        )
    return out
