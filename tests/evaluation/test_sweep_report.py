"""The evaluation of a sweep: the grouped crosstest (groups by the swept keys other than seed,
mean gain and Student-t interval over seeds) and ``spwrap report SWEEP``."""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest
import yaml
from rich.console import Console
from runkit import Crash, CrashAfter
from scipy import stats
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import SpwrapError
from spwrap.evaluation.grouped import (
    GroupedCrosstest,
    group_label,
    grouped_crosstest,
    rich_grouped_tables,
    summarize,
)
from spwrap.evaluation.stats import mean_ci
from spwrap.sweep.spec import Sweep, SweepRun, load_sweep

TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1"]
SAMPLERS = ("uniform", "latest")
SEEDS = (0, 1)
GRID = {"sampler": list(SAMPLERS), "seed": list(SEEDS)}
BASE = {"env": {"name": "toy"}, "rounds": 2, "steps_per_round": 64}
OPTS = ["episodes=1", "search_radius=1"]
PNG = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()


def cell(sampler, seed):
    return f"sampler-{sampler}_seed-{seed}", {"sampler": sampler, "seed": seed}


def write_sweep(d, cells, grid=GRID):
    runs = [SweepRun(name, values, d / name) for name, values in cells]
    (d / "sweep.yaml").write_text(
        yaml.safe_dump(Sweep(d, BASE, grid, runs).as_dict(), sort_keys=False)
    )
    return d


def train(d, sampler, seed, reporter=None):
    name, _ = cell(sampler, seed)
    api.run([*TINY, f"sampler={sampler}", f"seed={seed}", f"run_dir={d}/{name}"], reporter=reporter)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    cells = []
    for s in SAMPLERS:
        for k in SEEDS:
            train(d, s, k)
            cells.append(cell(s, k))
    return write_sweep(d, cells)


@pytest.fixture(scope="module")
def grouped(sweep) -> GroupedCrosstest:
    return grouped_crosstest(sweep, OPTS)


def one_error_line(res, fragment):
    assert res.exit_code == 1, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert fragment in lines[0], res.output


def test_grouped_crosstest_groups_by_sampler_over_seeds(sweep, grouped):
    assert grouped.group_keys == ["sampler"]
    assert {g.label for g in grouped.groups} == {"sampler=uniform", "sampler=latest"}
    assert [g.rank for g in grouped.groups] == [1, 2]
    assert grouped.groups[0].gain.mean >= grouped.groups[1].gain.mean
    assert grouped.notes == [] and grouped.left_out == []
    # the same crosstest, run on its own (every match from the cache), gives the same gains
    names = [cell(s, k)[0] for s in SAMPLERS for k in SEEDS]
    ct = api.crosstest([sweep / n for n in names], OPTS)
    assert ct.played == 0 and ct.labels == names
    np.testing.assert_allclose(ct.total, grouped.crosstest.total)
    n = len(names)
    per_run = {
        nm: np.mean([ct.total[i, j] for j in range(n) if j != i]) for i, nm in enumerate(names)
    }
    per_team = {
        t: {
            nm: np.mean([ct.team_gains[t][i, j] for j in range(n) if j != i])
            for i, nm in enumerate(names)
        }
        for t in ct.teams
    }
    for s in SAMPLERS:
        g = grouped.group(f"sampler={s}")
        runs = [cell(s, k)[0] for k in SEEDS]
        assert g.runs == runs and g.values == {"sampler": s} and g.gain.n == 2
        vals = np.array([per_run[r] for r in runs])
        assert g.gain.mean == pytest.approx(vals.mean(), abs=1e-12)
        half = stats.t.ppf(0.975, 1) * vals.std(ddof=1) / math.sqrt(2)
        assert g.gain.half_width == pytest.approx(half, abs=1e-12)
        assert g.gain.interval == pytest.approx((vals.mean() - half, vals.mean() + half))
        for t in ct.teams:
            tv = np.array([per_team[t][r] for r in runs])
            assert g.team_gains[t].mean == pytest.approx(tv.mean(), abs=1e-12)
            half = stats.t.ppf(0.975, 1) * tv.std(ddof=1) / math.sqrt(2)
            assert g.team_gains[t].half_width == pytest.approx(half, abs=1e-12)
        assert sum(g.team_gains[t].mean for t in ct.teams) == pytest.approx(g.gain.mean)
    # win metric, two teams: constant-sum matches, so group against group is antisymmetric
    a, b = (f"sampler={s}" for s in SAMPLERS)
    assert grouped.vs[a][b] == pytest.approx(-grouped.vs[b][a])
    console = Console(record=True, width=200)
    tables = rich_grouped_tables(grouped)
    assert len(tables) == 2
    for t in tables:
        console.print(t)
    text = console.export_text()
    assert "sampler=uniform" in text and "95% CI" in text and "predator gain" in text


def test_group_labels_read_as_the_grid_was_written():
    keys = ["sampler", "n_envs"]
    assert group_label({"sampler": "uniform", "n_envs": 8}, keys) == "sampler=uniform, n_envs=8"
    values = {"sampler": {"name": "delta_uniform", "delta": 3}, "n_envs": 8}
    assert group_label(values, keys) == "sampler=delta_uniform(delta=3), n_envs=8"
    assert group_label({"sampler": {"name": "latest"}}, ["sampler"]) == "sampler=latest"
    assert group_label({"sampler": "x"}, []) == "all"


def test_the_result_is_saved_in_the_sweep(sweep, grouped):
    data = json.loads((sweep / "crosstest.json").read_text())
    assert grouped.path == sweep / "crosstest.json"
    assert data["group_keys"] == ["sampler"] and data["left_out"] == []
    assert [g["label"] for g in data["groups"]] == [g.label for g in grouped.groups]
    for g, saved in zip(grouped.groups, data["groups"]):
        assert saved["n"] == 2 and saved["gain"]["mean"] == pytest.approx(g.gain.mean)
        assert saved["gain"]["low"] == pytest.approx(g.gain.interval[0])
        assert set(saved["team_gains"]) == {"predator", "prey"}
    assert np.allclose(data["crosstest"]["total"], grouped.crosstest.total)
    assert {r["name"] for r in data["runs"]} == set(grouped.run_scores)


def test_one_group_without_other_keys_and_n1_without_seed(sweep, grouped):
    res, names = grouped.crosstest, [cell(s, k)[0] for s in SAMPLERS for k in SEEDS]
    only_seed = Sweep(
        sweep,
        BASE,
        {"seed": [0, 1]},
        [SweepRun(n, {"seed": i % 2}, sweep / n) for i, n in enumerate(names)],
    )
    one = summarize(only_seed, only_seed.runs, res)
    [g] = one.groups
    assert g.label == "all" and g.gain.n == 4 and one.group_keys == []
    assert g.gain.mean == pytest.approx(np.mean(list(grouped.run_scores.values())))
    no_seed = Sweep(
        sweep,
        BASE,
        {"lr": [1, 2, 3, 4]},
        [SweepRun(n, {"lr": i + 1}, sweep / n) for i, n in enumerate(names)],
    )
    each = summarize(no_seed, no_seed.runs, res)
    assert [g.gain.n for g in each.groups] == [1] * 4
    assert all(g.gain.half_width is None and g.gain.interval is None for g in each.groups)
    assert each.groups[0].gain.interval_text() == "undefined (n=1)"
    assert "n=1" in each.groups[0].team_gains["prey"].text()
    assert mean_ci([1.0, 1.0, 1.0]).half_width == 0.0


@pytest.mark.slow
def test_unfinished_and_missing_runs_are_left_out_with_a_note(sweep, tmp_path):
    d = tmp_path / "partial"
    d.mkdir()
    for k in SEEDS:
        shutil.copytree(sweep / cell("uniform", k)[0], d / cell("uniform", k)[0])
    with pytest.raises(Crash):
        train(d, "latest", 0, reporter=CrashAfter(1))  # killed after its first phase
    cells = [cell(s, k) for s in SAMPLERS for k in SEEDS]
    write_sweep(d, cells)
    res = grouped_crosstest(d, OPTS)
    assert res.left_out == [cell("latest", 0)[0], cell("latest", 1)[0]]
    assert len(res.notes) == 2 and all("\n" not in n for n in res.notes)
    assert "sampler-latest_seed-0: not finished" in res.notes[0]
    assert "spwrap resume" in res.notes[0]
    assert "sampler-latest_seed-1: missing" in res.notes[1]
    assert [g.label for g in res.groups] == ["sampler=uniform"]
    assert json.loads((d / "crosstest.json").read_text())["notes"] == res.notes
    console = Console(record=True, width=300)
    console.print(rich_grouped_tables(res)[0])
    assert "left out sampler-latest_seed-1: missing" in console.export_text()
    # the report notes them too
    out = runner.invoke(app, ["report", "-q", str(d), "every=1", *OPTS])
    assert out.exit_code == 0, out.output
    assert "left out sampler-latest_seed-0: not finished" in (d / "report.md").read_text()
    # one finished run is not enough
    shutil.rmtree(d / cell("uniform", 1)[0])
    with pytest.raises(
        SpwrapError, match="1 of 4 runs finished, a grouped crosstest needs at least 2"
    ):
        grouped_crosstest(d, OPTS)
    one_error_line(runner.invoke(app, ["report", str(d)]), "needs at least 2")


@pytest.mark.slow
def test_report_of_a_sweep(sweep, grouped):
    res = runner.invoke(app, ["report", "-q", str(sweep), "every=1", *OPTS])
    assert res.exit_code == 0, res.output
    assert f"report: {sweep / 'report.html'}" in res.stdout
    html = (sweep / "report.html").read_text()
    md = (sweep / "report.md").read_text()
    for title in (
        "Grouped crosstest",
        "Training curves per group",
        "Progress scores per group",
        "Runs",
        "Crosstest of the runs",
        "Config (sampler-latest_seed-1)",
    ):
        assert f"<h2>{title}" in html and f"## {title}" in md
    for s in SAMPLERS:
        assert html.count(f"sampler={s}") >= 3  # group table, group x group, curves, ...
    assert "| # | group | n | mean gain | 95% CI | predator gain | prey gain |" in md
    assert "Samplers over seeds" not in html  # the groups say it
    for metric in ("win_rate", "mean_ep_length"):
        fig = sweep / "figures" / f"sweep_{metric}.png"
        assert fig.read_bytes()[:8] == PNG
        assert f"](figures/sweep_{metric}.png)" in md
    imgs = re.findall(r"<img [^>]*src='([^']*)'", html)
    assert all(s.startswith("data:image/png;base64,") for s in imgs)
    assert len(imgs) == len(re.findall(r"!\[[^]]*\]\(([^)]+)\)", md))
    # every run's progress score is in its group's row, with their mean
    rows = [r for r in md.splitlines() if r.startswith("| sampler=")]
    assert any("predator vs prey" in r for r in rows)
    assert json.loads((sweep / "crosstest.json").read_text())["ranking"]
    assert (sweep / cell("uniform", 0)[0] / "evaluation" / "tournament.json").exists()


def test_bad_sweeps_are_one_line(sweep, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "sweep.yaml").write_text(
        yaml.safe_dump(
            {"base": {}, "grid": {"seed": [0]}, "runs": [{"name": "../x", "values": {}}]}
        )
    )
    one_error_line(
        runner.invoke(app, ["report", str(outside)]),
        "run name '../x' is not a folder name inside the sweep",
    )
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "a").symlink_to(sweep / cell("uniform", 0)[0])
    (linked / "b").symlink_to(sweep / cell("uniform", 1)[0])
    write_sweep(linked, [("a", {"seed": 0}), ("b", {"seed": 1})], {"seed": [0, 1]})
    with pytest.raises(SpwrapError, match="outside the sweep"):
        grouped_crosstest(load_sweep(linked))
    one_error_line(runner.invoke(app, ["report", str(linked)]), "outside the sweep")
    one_error_line(
        runner.invoke(app, ["report", str(sweep), str(sweep / cell("latest", 0)[0])]),
        "give a sweep alone",
    )
    one_error_line(runner.invoke(app, ["report", str(sweep), "evry=1"]), "unknown option 'evry'")
    with pytest.raises(SpwrapError, match="unknown option 'bogus'"):
        grouped_crosstest(sweep, ["bogus=1"])
