"""The ``spwrap`` command line: thin Typer commands over :mod:`spwrap.api`.

This module holds the Typer ``app`` (``spwrap.cli.root:app``), the training commands (``run``,
``resume``, their progress display from :mod:`spwrap.training.progress`) and ``plugins``, and
the console script (``spwrap.cli.root:main``); it registers
``sweep`` (:mod:`spwrap.cli.sweep`) and the evaluation commands (:mod:`spwrap.cli.evaluate`) in
the order ``spwrap --help`` lists them. The consoles, the ``error:`` line and the
evaluation progress bar are in :mod:`spwrap.cli.console`.

Every :class:`~spwrap.errors.SpwrapError` is shown as one line on stderr with exit code 1.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from spwrap import api

try:  # typer vendors click since 0.2x; its usage errors derive from TyperException
    from typer import TyperException as CliError
except ImportError:  # pragma: no cover - older typer on real click
    from click import ClickException as CliError  # type: ignore[assignment]
from spwrap.cli.console import Quiet, RunDir, err, fail, interrupted, one_config, out
from spwrap.cli.evaluate import crosstest, export, gauntlet, play, report, tournament
from spwrap.cli.sweep import sweep
from spwrap.errors import SpwrapError
from spwrap.training.progress import ConsoleReporter

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Self-play reinforcement learning for competitive PettingZoo envs.",
)


def _print_version(value: bool) -> None:
    if value:
        from spwrap import __version__

        out.print(f"spwrap {__version__}", markup=False, highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        help="print spwrap's version and exit",
        is_eager=True,
        callback=_print_version,
    ),
) -> None:
    """Self-play reinforcement learning for competitive PettingZoo envs."""


def _print_summary(summary: dict[str, Any]) -> None:
    out.print(f"run: {summary['run_dir']}", markup=False, highlight=False)
    out.print(
        f"{summary['rounds']} rounds, {summary['versions']} versions, "
        f"{summary['episodes']} episodes in {summary['seconds']:.1f}s"
    )
    for team, t in summary["teams"].items():
        wr = "-" if t["last_win_rate"] is None else f"{t['last_win_rate']:.2f}"
        ln = "-" if t["last_mean_ep_length"] is None else f"{t['last_mean_ep_length']:.1f}"
        out.print(
            f"  {team}: {t['versions']} versions, last round win rate {wr}, "
            f"mean episode length {ln}",
            highlight=False,
        )
    for team, path in summary.get("export", {}).items():
        out.print(f"  {team}: exported {path}", markup=False, highlight=False)


#: What an interrupted run keeps (the ``interrupted:`` line of ``spwrap run`` and ``resume``).
RUN_KEEPS = "the run keeps every completed phase"


@app.command(context_settings={"ignore_unknown_options": True})
def run(
    overrides: list[str] | None = typer.Argument(
        None, help="key=value settings, e.g. env=arena rounds=10"
    ),
    config: list[Path] | None = typer.Option(
        None, "--config", "-c", help="YAML or TOML config file"
    ),
    quiet: Quiet = False,
) -> None:
    """Train a self-play run to the end and print its directory and a summary."""
    reporter = None if quiet else ConsoleReporter(err)
    cfg = None
    try:
        cfg = api.load_config(overrides or [], one_config(config))
        summary = api.run(cfg, reporter=reporter)
    except SpwrapError as exc:
        fail(exc)
    except KeyboardInterrupt:
        where = cfg.run_dir if cfg is not None else "RUN"
        interrupted(RUN_KEEPS, f"it with spwrap resume {where}")
    _print_summary(summary)


@app.command()
def resume(
    run_dir: RunDir,
    overrides: list[str] | None = typer.Argument(None, help="rounds=N to train further"),
    quiet: Quiet = False,
) -> None:
    """Continue an interrupted run from its last complete phase."""
    reporter = None if quiet else ConsoleReporter(err)
    try:
        summary = api.resume(run_dir, overrides or [], reporter=reporter)
    except SpwrapError as exc:
        fail(exc)
    except KeyboardInterrupt:
        interrupted(RUN_KEEPS, f"it with spwrap resume {run_dir}")
    _print_summary(summary)


app.command(context_settings={"ignore_unknown_options": True})(sweep)  # spwrap.cli.sweep


@app.command()
def plugins(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """List the registered samplers, backends and env packs."""
    try:
        data = api.plugins()
    except SpwrapError as exc:
        fail(exc)
    if as_json:
        sys.stdout.write(json.dumps(data, indent=2) + "\n")
        return
    table = Table("name", "kind", "package", "version")
    for kind, key in (("sampler", "samplers"), ("backend", "backends"), ("env pack", "env_packs")):
        for item in data[key]:
            table.add_row(item["name"], kind, item["package"], item["version"])
    out.print(table)


# the evaluation commands (spwrap.cli.evaluate), in this order in ``spwrap --help``
for _command in (tournament, gauntlet, crosstest, report, play, export):
    app.command()(_command)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    err.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)


def main() -> None:
    """The ``spwrap`` console script: usage errors too are one ``error:`` line, exit 1."""
    warnings.showwarning = _show_warning  # one line each, no source lines
    try:
        code = app(standalone_mode=False)
    except CliError as exc:  # a missing argument, an unknown option or command
        ctx = getattr(exc, "ctx", None)
        cmd = ctx.command_path if ctx is not None else "spwrap"
        msg = " ".join(exc.format_message().split())
        if not msg:  # no arguments at all: the help was shown
            sys.exit(0)
        err.print(f"error: {msg} (see {cmd} --help)", markup=False, highlight=False, soft_wrap=True)
        sys.exit(1)
    except typer.Abort:
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
