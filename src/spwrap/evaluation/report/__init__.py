"""The report: of one or several runs (:mod:`.runs`) and of a sweep (:mod:`.sweep`), made of
sections (:mod:`.sections`) rendered to HTML and Markdown (:mod:`.render`)."""

from __future__ import annotations

from spwrap.evaluation.report.runs import (
    ReportResult,
    build_report,
    check_output_folder,
)
from spwrap.evaluation.report.sweep import (
    build_sweep_report,
)

__all__ = [
    "ReportResult",
    "build_report",
    "build_sweep_report",
    "check_output_folder",
]
