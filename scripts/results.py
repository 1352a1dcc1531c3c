"""Write a results page of one or more sweeps: ``OUT/results.md`` and its figures, no number
typed by hand.

Usage::

    python scripts/results.py SWEEP [SWEEP ...] [--out docs] [--discussion FILE]
                              [--episodes N] [--every K | --versions N]
                              [--search-radius R]
                              [--env KEY=VALUE ...] [--stall SWEEP ...]
                              [--stall-env KEY=VALUE ...] [--executor local]
                              [--max-parallel N] [--slim CMD]

Each SWEEP is one game (one env pack's sampler grid); the page has a section of each, titled
with its env. The page opens with the answer its tables give, generated from them
(:mod:`spwrap.evaluation.results.answer`): per game, which groups the crosstest separates
(95% intervals disjoint) and that the others are not told apart, the progress scores, the
last versions' levels against the scripted bots and the cost of a run.

It runs, on every finished run of the sweep, the gauntlet (``spwrap gauntlet RUN``) and
the master tournament (``spwrap tournament RUN``), then the grouped crosstest of the sweep
(``SWEEP/crosstest.json``). Matches are cached in each run's ``run.db``, so a second call
plays nothing new and only rewrites the page. Evaluation writes only into the runs'
``evaluation/`` and ``figures/`` folders and their match cache, and into ``OUT``.

The page (``OUT/results.md``, figures in ``OUT/figures/``): the crosstest gain of each group
(each sampler, in a ``sampler x seed`` grid) with its 95% interval over seeds and the
ranking; the progress score of each group's runs; the gauntlet curves per team (mean over
seeds); one run's tournament heatmap and a GIF of its latest versions; wall time and steps
from the runs' own records; the machine; the sweep's config; this command.

``--executor local`` plays the matches on a pool of processes (``--max-parallel`` of them,
default the cores): the same results and cache rows, sooner on several cores.

``--stall SWEEP`` adds a stall hypothesis trained in a sweep of its own: the config of one
group of the SWEEP of the same env (its baseline, e.g. ``sampler=latest``) with one thing
changed in training (``env.shaping=1.0``, ``env.randomize=true``); its runs get the gauntlet
only. ``--stall-env KEY=VALUE`` adds one changed in evaluation only: the baseline's runs'
gauntlet with that env parameter (``bot_speed=0.5``, a weaker scripted bot), played from
the cache without rewriting the runs' own ``gauntlet.json``. Without ``--stall`` the
baseline is the first SWEEP's best-ranked group. The section "Where learning stalls" shows
each against the baseline (:mod:`spwrap.evaluation.results.stall`).

``--discussion FILE`` includes a human's markdown verbatim under "Discussion". It must not
carry numbers: a digit outside a code span or code block is refused with one line (the
numbers are in the generated tables, where they cannot go stale).

``--slim CMD`` then makes the sweep a slim copy of itself, as ``results/`` keeps it in git
(:mod:`spwrap.evaluation.results.slim`): every run keeps its ``run.db`` (the versions' rows
and hashes, the phases, the match cache), ``config.yaml``, ``metrics.csv``, its evaluation
outputs (``evaluation/``) and the weights of the versions the page plays (its GIF's); the
weights of every other version, the learner checkpoints, the TensorBoard logs, the run's
figures (evaluating draws them again) and the cached matches the page did not read are
removed. ``CMD`` is the sweep command that rebuilds the full sweep; each
run records it and the page names it. On a slim copy, this command with the same settings
plays nothing and writes the same page (the match cache answers). What needs the full
sweep, and says so in one line naming ``CMD`` (``version X's weights are not in this slim
copy ...; rerun the sweep: CMD``): this command with other settings (``--episodes``,
``--every``, ``--search-radius``, ``--env``: matches not in the cache), ``spwrap play``,
``export``, ``resume`` and ``sweep`` (training further), and a gauntlet, tournament or
crosstest with other settings.

Example::

    spwrap sweep --config examples/thesis/arena-small.yaml sweep_dir=sweeps/thesis-arena-small
    python scripts/results.py sweeps/thesis-arena-small --out docs --discussion notes.md
    python scripts/results.py sweeps/thesis-arena-small --out docs --discussion notes.md \
        --slim "spwrap sweep --config examples/thesis/arena-small.yaml sweep_dir=..."
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spwrap.config.tree import parse_value
from spwrap.errors import ConfigError, SpwrapError

PROG = "python scripts/results.py"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Evaluate a sweep (cached) and write OUT/results.md and OUT/figures/.",
        epilog="--discussion FILE must carry no digits outside `code` spans and code "
        "blocks: the numbers are in the generated tables; a file with one is refused.",
    )
    p.add_argument(
        "sweeps",
        type=Path,
        nargs="+",
        metavar="SWEEP",
        help="the sweep directories (each holds sweep.yaml), one per game; one page for all",
    )
    p.add_argument("--out", type=Path, default=Path("docs"), help="folder of results.md")
    p.add_argument(
        "--discussion",
        type=Path,
        default=None,
        help="markdown included verbatim under Discussion (no numbers outside code spans)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes per match of the gauntlet, tournament and crosstest "
        "(default: each one's own: 20, 3, 3)",
    )
    p.add_argument(
        "--every",
        type=int,
        default=None,
        help="every k-th version in the gauntlet and the tournament (default: 1 and 3)",
    )
    p.add_argument(
        "--versions",
        type=int,
        default=None,
        metavar="N",
        help="instead of --every: about N versions of each team in the gauntlet and the "
        "tournament, in each sweep (every = its rounds // N, at least 1), so games of "
        "different lengths are sampled alike",
    )
    p.add_argument(
        "--search-radius",
        type=int,
        default=None,
        help="rounds of each run searched for its best version in the crosstest "
        "(default: the crosstest's 3; 1 takes the last versions, far fewer matches)",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="evaluation override of the env's parameters (default: randomize=true "
        "where the pack has it); repeatable",
    )
    p.add_argument(
        "--stall",
        type=Path,
        action="append",
        default=[],
        metavar="SWEEP",
        help="a stall hypothesis trained in a sweep of its own (its base config is a group "
        "of the SWEEP of the same env, the baseline); gauntlet only; repeatable",
    )
    p.add_argument(
        "--stall-env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a stall hypothesis in evaluation only: the baseline's runs' gauntlet with this "
        "env parameter (e.g. bot_speed=0.5); repeatable, one hypothesis each",
    )
    p.add_argument(
        "--executor",
        choices=["local", "ray"],
        default=None,
        help="play the matches on workers (local: a pool of processes); the same results "
        "and cache rows as in this process (the default)",
    )
    p.add_argument(
        "--max-parallel", type=int, default=None, help="workers at once (default: the cores)"
    )
    p.add_argument(
        "--slim",
        metavar="CMD",
        action="append",
        default=None,
        help="after writing the page, remove from the sweeps every weight file, learner "
        "checkpoint, log and cached match the page did not read; CMD is the sweep command "
        "that rebuilds the full sweep (recorded in each run, named on the page and by "
        "every command that needs a removed file); one per SWEEP, then one per --stall "
        "SWEEP, in order",
    )
    return p


def _env(pairs: Sequence[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        key = key.strip().removeprefix("env.")
        if not sep or not key:
            raise ConfigError(f"--env {item!r}: expected KEY=VALUE, e.g. --env randomize=true")
        out[key] = parse_value(value)
    return out


def baseline_game(evs: Sequence[Any], stall: Sequence[Path]) -> Any:
    """The game whose sweep holds the stall hypotheses' baseline: the first of the env the
    stall sweeps train (the first game without stall sweeps)."""
    from spwrap.evaluation.results.answer import env_name
    from spwrap.sweep.spec import load_sweep

    if not stall:
        return evs[0]
    env = load_sweep(stall[0]).base.get("env")
    name = env.get("name") if isinstance(env, dict) else env
    for ev in evs:
        if env_name(ev) == name:
            return ev
    raise ConfigError(
        f"--stall {stall[0]}: trains env {name}, which no SWEEP of the page plays "
        f"({', '.join(env_name(ev) for ev in evs)}); give the sweep of its baseline too"
    )


def every_of(sweep: Path, args: argparse.Namespace) -> int | None:
    """The ``every`` of ``sweep``'s gauntlet and tournament: ``--every``, or its rounds //
    ``--versions`` (at least 1), or None (the evaluations' defaults).

    Raises:
        ConfigError: both options given.
    """
    if args.versions is None:
        return args.every
    if args.every is not None:
        raise ConfigError(
            f"--every {args.every} and --versions {args.versions}: give one of them (--every "
            f"for all sweeps alike, --versions for about N versions of each)"
        )
    from spwrap.sweep.spec import load_sweep

    rounds = load_sweep(sweep).base.get("rounds")
    return max(1, int(rounds) // args.versions) if isinstance(rounds, int) else None


def slim_commands(args: argparse.Namespace) -> list[str]:
    """The ``--slim`` commands, one per SWEEP then one per ``--stall`` SWEEP (none: no slim
    copy).

    Raises:
        ConfigError: an empty command, or not one per sweep.
    """
    if args.slim is None:
        return []
    cmds = [c.strip() for c in args.slim]
    if not all(cmds):
        raise ConfigError(
            "--slim '': give the sweep command that rebuilds the full sweep, e.g. "
            '--slim "spwrap sweep --config examples/thesis/arena-small.yaml '
            'sweep_dir=sweeps/thesis-arena-small"'
        )
    sweeps = [*args.sweeps, *args.stall]
    if len(cmds) != len(sweeps):
        raise ConfigError(
            f"--slim: {len(cmds)} commands for {len(sweeps)} sweeps; give one per sweep, in "
            f"this order: {', '.join(map(str, sweeps))}"
        )
    return cmds


def check_out(out: Path) -> None:
    """``--out`` is a folder that exists or can be made, and can be written (checked before
    any evaluation)."""
    folder = out.absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(
            f"--out {out}: {folder} is a file; give a folder for results.md and its "
            f"figures/ (an existing one or a new one)"
        )
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: cannot write in {folder}; choose a writable folder")


def command_line(args: argparse.Namespace) -> str:
    """The command that regenerates the page with the same settings (``--executor`` and
    ``--max-parallel`` change where the matches are played, never the page: left out)."""
    parts = [*shlex.split(PROG), *map(str, args.sweeps), "--out", str(args.out)]
    if args.discussion is not None:
        parts += ["--discussion", str(args.discussion)]
    if args.episodes is not None:
        parts += ["--episodes", str(args.episodes)]
    if args.every is not None:
        parts += ["--every", str(args.every)]
    if args.versions is not None:
        parts += ["--versions", str(args.versions)]
    if args.search_radius is not None:
        parts += ["--search-radius", str(args.search_radius)]
    for e in args.env:
        parts += ["--env", e]
    for st in args.stall:
        parts += ["--stall", str(st)]
    for e in args.stall_env:
        parts += ["--stall-env", e]
    return shlex.join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; a :class:`~spwrap.errors.SpwrapError` is one ``error:`` line, exit 1."""
    args = parser().parse_args(argv)
    from spwrap.evaluation.engine.cache import recording
    from spwrap.evaluation.grouped import finished_runs
    from spwrap.evaluation.results.evaluate import evaluate_sweep, read_discussion
    from spwrap.evaluation.results.page import write_results
    from spwrap.evaluation.results.slim import slim_sweep
    from spwrap.evaluation.results.stall import evaluate_stall
    from spwrap.sweep.spec import load_sweep

    try:
        for name, v in (
            ("--episodes", args.episodes),
            ("--every", args.every),
            ("--versions", args.versions),
            ("--search-radius", args.search_radius),
            ("--max-parallel", args.max_parallel),
        ):
            if v is not None and v < 1:
                raise ConfigError(f"{name} {v}: must be a positive integer")
        rebuild = slim_commands(args)
        check_out(args.out)
        discussion = read_discussion(args.discussion) if args.discussion is not None else None
        env = _env(args.env)
        executor = [f"executor={args.executor}"] if args.executor else []
        if args.max_parallel is not None:
            executor.append(f"max_parallel={args.max_parallel}")
        stall_envs = [_env([e]) for e in args.stall_env]
        say = lambda line: print(line, flush=True)  # noqa: E731
        with recording() as read:  # the matches the page reads
            evs = [
                evaluate_sweep(
                    sweep,
                    args.episodes,
                    every_of(sweep, args),
                    env,
                    log=say,
                    executor=executor,
                    search_radius=args.search_radius,
                )
                for sweep in args.sweeps
            ]
            hyps = evaluate_stall(baseline_game(evs, args.stall), args.stall, stall_envs, say)
        for ev, cmd in zip(evs, rebuild):  # the page names the command that rebuilds it
            for r in ev.records.values():
                r.rebuild = cmd
        with recording() as plays:  # the versions the page plays (its GIF)
            page = write_results(evs, args.out, command_line(args), discussion, stall=hyps)
        members = [ev.members for ev in evs]
        members += [finished_runs(load_sweep(s))[0] for s in args.stall] if rebuild else []
        looked = read.lookups | plays.lookups
        slims = [
            slim_sweep(runs, looked, plays.versions, cmd) for runs, cmd in zip(members, rebuild)
        ]
    except SpwrapError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # the page's folder: what the file system refuses is one line
        print(f"error: cannot write {exc.filename or args.out}: {exc.strerror}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "interrupted: the matches played so far are in the runs' caches; the same "
            "command goes on from there",
            file=sys.stderr,
        )
        return 130
    print(f"wrote {page.markdown} and {len(page.figures)} figures under {args.out / 'figures'}")
    for slim in slims:
        print(slim.line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
