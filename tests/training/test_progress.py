"""The progress of a run through ``spwrap.api``: SB3's ``verbose`` and ``progress_bar``."""

from __future__ import annotations

import re

import pytest

from spwrap import api
from spwrap.errors import ConfigError

TINY = ["env=toy", "rounds=1", "steps_per_round=64", "n_envs=1", "algo.n_epochs=1"]
PHASE = re.compile(r"^round +0 (predator|prey) +p0 win .* elo .* episodes .*s$")


def test_api_run_is_silent_by_default_as_sb3(tmp_path, capsys):
    api.run([*TINY, f"run_dir={tmp_path / 'quiet'}"])
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_api_run_verbose_prints_a_line_per_phase_and_resume_too(tmp_path, capsys):
    run = tmp_path / "loud"
    summary = api.run([*TINY, f"run_dir={run}"], verbose=1, progress_bar=True)
    lines = capsys.readouterr().out.splitlines()
    phases = [ln for ln in lines if PHASE.match(ln)]
    assert [PHASE.match(ln).group(1) for ln in phases] == ["predator", "prey"], lines
    assert summary["rounds"] == 1
    api.resume(run, ["rounds=2"], verbose=1)
    lines = capsys.readouterr().out.splitlines()
    assert sum(ln.startswith("round   1 ") for ln in lines) == 2, lines


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"verbose": -1}, "verbose=-1"),
        ({"verbose": "yes"}, "verbose='yes'"),
        ({"progress_bar": 1}, "progress_bar=1"),
    ],
)
def test_bad_verbose_or_progress_bar_is_one_config_error(tmp_path, kwargs, fragment):
    with pytest.raises(ConfigError, match=re.escape(fragment)):
        api.run([*TINY, f"run_dir={tmp_path / 'bad'}"], **kwargs)
    assert not (tmp_path / "bad" / "run.db").exists()
