"""Evaluation env overrides (``env.KEY=VALUE``) and the identical-episodes notice."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ConfigError
from spwrap.evaluation import commands
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchResult
from spwrap.evaluation.scoring import IdenticalEpisodes, identical_notice

runner = CliRunner()


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("evalenv") / "run"
    api.run(["env=toy", "rounds=1", "steps_per_round=64", "seed=0", f"run_dir={d}"])
    return d


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdenticalEpisodes)
        return fn(*args, **kwargs)


def test_overrides_change_the_cache_key_and_equal_overrides_share_it(toy_run):
    base = _quiet(commands.tournament, toy_run, ["episodes=2", "env.randomize=false"])
    assert base.played > 0 and base.options["env"] == {"randomize": False}
    again = _quiet(commands.tournament, toy_run, ["episodes=2", "env.randomize=false"])
    assert (again.played, again.cached) == (0, base.played + base.cached)
    other = _quiet(commands.tournament, toy_run, ["episodes=2", "env.max_cycles=7"])
    assert other.played == base.played + base.cached  # a new env: nothing shared
    with EvalRun(toy_run, env={"max_cycles": 7}) as run, EvalRun(toy_run) as plain:
        assert run.env.params.max_cycles == 7 and plain.env.params.max_cycles == 20
        assert run.env.fingerprint != plain.env.fingerprint


def test_evaluation_defaults_to_random_starts_where_the_pack_has_them(toy_run):
    res = _quiet(commands.tournament, toy_run, ["episodes=2"])
    assert res.options["env"] == {"randomize": True}
    with EvalRun(toy_run, defaults=True) as run, EvalRun(toy_run) as training:
        assert run.env.params.randomize is True
        assert training.env.params.randomize is False  # the trainer's view is untouched


@pytest.mark.parametrize(
    "option, fragment",
    [
        ("env.randomise=true", "has no parameter 'randomise'"),
        ("env.randomise=true", "did you mean env.randomize"),
        ("env.max_cycles=0", "bad value for env.max_cycles: 0"),
        ("env.randomize=maybe", "bad value for env.randomize"),
        ("env=arena", "evaluation plays the run's own env pack 'toy'"),
    ],
)
def test_bad_overrides_are_one_line(toy_run, option, fragment):
    with pytest.raises(ConfigError, match=fragment.replace("(", r"\(")):
        commands.tournament(toy_run, [option])
    res = runner.invoke(app, ["tournament", "-q", str(toy_run), option])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], res.output


def test_identical_episodes_are_said_once_with_the_way_out(toy_run):
    with pytest.warns(IdenticalEpisodes) as seen:
        commands.tournament(toy_run, ["episodes=3", "env.randomize=false"])
    assert len(seen) == 1
    msg = str(seen[0].message)
    assert "every episode was the same episode" in msg
    assert "env.randomize=true" in msg and "deterministic=false" in msg
    res = runner.invoke(
        app, ["tournament", "-q", str(toy_run), "episodes=3", "env.randomize=false"]
    )
    assert res.exit_code == 0
    notes = [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")]
    assert len(notes) == 1 and "env.randomize=true" in notes[0]


def test_the_notice_counts_only_matches_of_identical_episodes(toy_run):
    same = [EpisodeOutcome("prey", 20, {"prey": 1.0})] * 3
    differ = [EpisodeOutcome("prey", 20), EpisodeOutcome("predator", 4)]
    with EvalRun(toy_run, env={"randomize": False}) as run:
        assert identical_notice([MatchResult(None, differ)], run.env, True) is None
        assert identical_notice([MatchResult(None, same[:1])], run.env, True) is None
        msg = identical_notice([MatchResult(None, same), MatchResult(None, differ)], run.env, False)
    assert msg is not None and msg.startswith("in 1 of 2 matches every episode")
    assert "env.randomize=true" in msg and "deterministic=false" not in msg  # already sampled
    with EvalRun(toy_run, env={"randomize": True}) as run:
        # random starts: the same end from different starts (a prey never caught) is no
        # replayed game, so nothing is said
        assert identical_notice([MatchResult(None, same)], run.env, True) is None


def test_crosstest_and_play_take_overrides(toy_run, tmp_path):
    other = tmp_path / "other"
    api.run(["env=toy", "rounds=1", "steps_per_round=64", "seed=1", f"run_dir={other}"])
    res = _quiet(commands.crosstest, [toy_run, other], ["episodes=1", "env.max_cycles=5"])
    assert res.options["env"] == {"randomize": True, "max_cycles": 5}
    rec = commands.play(toy_run, env={"max_cycles": 3, "randomize": False})
    assert rec.length <= 3
    cli = runner.invoke(app, ["play", str(toy_run), "env.max_cycles=2"])
    assert cli.exit_code == 0, cli.output
    assert "after 1 steps" in cli.stdout or "after 2 steps" in cli.stdout
