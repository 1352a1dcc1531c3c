"""The report of one or several runs: one self-contained HTML file (every figure embedded as a
base64 PNG, no external resource) and a Markdown summary next to it.

Sections (:mod:`.sections`): config, training curves, master tournament (heatmaps,
progress score), the last gauntlet (``spwrap gauntlet``: every version against fixed
references), ratings (Elo, OpenSkill, Nash averaging, alpha-rank), opponent sampling, an
episode's trajectories, and the crosstest when several runs are given. Matches come from the
cache when they were played before, so a report after ``spwrap tournament`` plays nothing
new. The sections are rendered to HTML and Markdown by :mod:`.render`.

The report of a sweep (:func:`~.sweep.build_sweep_report`) starts with the sweep: its
grid, the grouped crosstest (:mod:`.grouped`: mean gain per group over seeds, 95% interval,
ranking), training curves per group (mean +- std over seeds), progress scores per group, the
runs and the crosstest of the runs, then every run's sections as above.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from spwrap.errors import ConfigError
from spwrap.evaluation import plots
from spwrap.evaluation.crosstest import CrosstestResult, run_crosstest, save_crosstest
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.grouped import GroupedCrosstest
from spwrap.evaluation.options import ReportOptions
from spwrap.evaluation.ratings.elo import RunRatings
from spwrap.evaluation.report.render import Section, to_html, to_markdown
from spwrap.evaluation.report.sections import crosstest_section, run_sections
from spwrap.evaluation.tournament import TournamentResult, run_tournament
from spwrap.storage.archive import atomic_write


@dataclass
class ReportResult:
    html: Path
    markdown: Path
    figures: list[Path]
    tournaments: list[TournamentResult]
    ratings: list[RunRatings]
    crosstest: CrosstestResult | None
    played: int
    grouped: GroupedCrosstest | None = None  # the report of a sweep


def check_output_folder(path: str | Path, option: str = "out=") -> Path:
    """Check, before any work, that the report's folder can be written: an existing folder,
    or a name whose missing folders can be created (they are, as ``mkdir -p`` would).

    Raises:
        ConfigError: one line saying what is wrong and what would be accepted.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(
            f"{option}{p} is a file; out= names a folder for report.html and "
            f"report.md (an existing one or a new one)"
        )
    folder = p.absolute()
    while not folder.exists() and not folder.is_symlink() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(
            f"{option}{p}: {folder} is a file, not a folder; choose another "
            f"folder for report.html and report.md"
        )
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(
            f"{option}{p}: cannot write in {folder} (permission denied); choose a writable folder"
        )
    return p


def build_report(
    runs: Sequence[EvalRun],
    opts: ReportOptions,
    on_episode: Callable[[int, int], None] | None = None,
) -> ReportResult:
    """Evaluate ``runs`` (playing only uncached matches) and write the report files."""
    out = check_output_folder(opts.out) if opts.out else runs[0].dir
    sections: list[Section] = []
    figures: list[Path] = []
    rats: list[RunRatings] = []
    several = len(runs) > 1
    played = 0
    # Every match first (a version that cannot be loaded fails here, before any file is
    # written), then the figures and the report.
    tours = [run_tournament(r, opts.as_tournament(), on_episode) for r in runs]
    cross = None
    if several:
        cross = run_crosstest(runs, opts.as_crosstest(), on_episode)
        s = Section("Training curves of all runs")
        path = plots.training_curves(
            [r.dir for r in runs],
            out / "figures" / "curves_all.png",
            [r.cfg.sampler.name for r in runs],
        )
        s.p("Mean and standard deviation over the runs (seeds) of each sampler.")
        s.img(path, "training curves, all runs")
        if path:
            figures.append(path)
        sections.append(s)
    for r, tres in zip(runs, tours):
        secs, rr, figs = run_sections(r, opts, r.name if several else "", tres)
        sections += secs
        figures += figs
        rats.append(rr)
        played += tres.played
    if cross is not None:
        save_crosstest(cross, out)
        played += cross.played
        sections.append(crosstest_section(cross))
    title = "spwrap report: " + ", ".join(r.name for r in runs)
    html_path, md_path = out / "report.html", out / "report.md"
    atomic_write(html_path, to_html(title, sections).encode())
    atomic_write(md_path, to_markdown(title, sections, out).encode())
    return ReportResult(html_path, md_path, figures, tours, rats, cross, played)
