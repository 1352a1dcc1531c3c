"""``scripts/results.py SWEEP``: the results page of a sweep, every number from its
evaluation, figures beside it, a second call from the cache, a discussion without numbers."""

from __future__ import annotations

import importlib.util
import json
import re
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from spwrap import api
from spwrap.errors import ConfigError
from spwrap.evaluation.results.evaluate import check_discussion
from spwrap.evaluation.stats import mean_ci
from spwrap.sweep.spec import Sweep, SweepRun

ROOT = Path(__file__).resolve().parents[2]
TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1"]
SAMPLERS = ("uniform", "latest")
SEEDS = (0, 1)
BASE = {"env": {"name": "toy"}, "rounds": 2, "steps_per_round": 64}
EVAL = ["--episodes", "2", "--every", "1"]


def _script():
    spec = importlib.util.spec_from_file_location("results_script", ROOT / "scripts/results.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


results = _script()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sweep")
    runs = []
    for s in SAMPLERS:
        for k in SEEDS:
            name = f"sampler-{s}_seed-{k}"
            api.run([*TINY, f"sampler={s}", f"seed={k}", f"run_dir={d / name}"])
            runs.append(SweepRun(name, {"sampler": s, "seed": k}, d / name))
    grid: dict[str, list[Any]] = {"sampler": list(SAMPLERS), "seed": list(SEEDS)}
    (d / "sweep.yaml").write_text(
        yaml.safe_dump(Sweep(d, BASE, grid, runs).as_dict(), sort_keys=False)
    )
    return d


@pytest.fixture(scope="module")
def page(sweep, tmp_path_factory):
    out = tmp_path_factory.mktemp("docs")
    assert results.main([str(sweep), "--out", str(out), *EVAL]) == 0
    return out


def section(md: str, title: str) -> str:
    return md.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def table(text: str) -> list[list[str]]:
    """The body rows of the first table in ``text``."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start + 2 :]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return rows


def match_rows(sweep: Path) -> dict[str, tuple[int, str]]:
    out = {}
    for db in sorted(sweep.glob("*/run.db")):
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
            out[db.parent.name] = conn.execute(
                "SELECT count(*), max(updated_at) FROM matches"
            ).fetchone()
    return out


def test_the_page_has_the_grouped_crosstest_numbers(sweep, page):
    md = (page / "results.md").read_text()
    saved = json.loads((sweep / "crosstest.json").read_text())
    rows = {r[1]: r for r in table(section(md, "Crosstest: gain per group"))}
    assert set(rows) == {f"sampler={s}" for s in SAMPLERS}
    teams = saved["teams"]
    for g in saved["groups"]:
        row = rows[g["label"]]
        assert row[0] == str(g["rank"]) and row[2] == str(g["n"]) == "2"
        assert row[3] == f"{g['gain']['mean']:.3f}"
        assert row[4] == f"[{g['gain']['low']:.3f}, {g['gain']['high']:.3f}]"
        for k, t in enumerate(teams):
            tg = g["team_gains"][t]
            assert row[5 + 2 * k] == f"{tg['mean']:.3f}"
            assert row[6 + 2 * k] == f"[{tg['low']:.3f}, {tg['high']:.3f}]"
    ranking = "; ".join(
        f"{g['rank']}. {g['label']} ({g['gain']['mean']:.3f})" for g in saved["groups"]
    )
    assert f"Ranking: {ranking}" in md
    # the progress score of each group: mean and interval over its runs' tournaments
    prog = {r[0]: r for r in table(section(md, "Progress score per group"))}
    for g in saved["groups"]:
        vals = [
            json.loads((sweep / n / "evaluation/tournament.json").read_text())["matrices"][0][
                "progress"
            ]
            for n in g["runs"]
        ]
        st = mean_ci(vals)
        assert prog[g["label"]][3] == f"{st.mean:.3f}"
        assert st.interval is not None
        lo, hi = max(st.interval[0], 0.0), min(st.interval[1], 1.0)  # a score's range
        assert prog[g["label"]][4] == f"[{lo:.3f}, {hi:.3f}]"
    # the gauntlet's last version, mean over seeds, from each run's gauntlet.json
    gt = table(section(md, "Gauntlet: against fixed references"))
    for g in saved["groups"]:
        for team in teams:
            runs = [
                json.loads((sweep / n / "evaluation/gauntlet.json").read_text()) for n in g["runs"]
            ]
            for ref in runs[0]["teams"][team]["references"]:
                last = [r["teams"][team]["references"][ref]["win_rate"][-1] for r in runs]
                row = next(r for r in gt if r[:3] == [g["label"], team, ref])
                assert row[5] == f"{np.mean(last):.3f}"
    # wall time and steps from the runs' own metrics.csv
    tm = {r[0]: r for r in table(section(md, "Wall time and steps"))}
    for g in saved["groups"]:
        for n in g["runs"]:
            lines = (sweep / n / "metrics.csv").read_text().splitlines()[1:]
            assert tm[n][2] == str(len(lines)) == "4"
            assert tm[n][3] == str(2 * 2 * 64)  # two teams, two rounds of 64 steps
    settings = table(section(md, "Evaluation settings"))
    assert [r[0] for r in settings] == ["gauntlet", "tournament", "crosstest"]
    for r in settings:  # the options given, and the evaluation default of randomised starts
        assert "episodes=2" in r[1] and "env.randomize=true" in r[1], r
    cmd = section(md, "Regenerate")
    assert f"python scripts/results.py {sweep} --out {page} --episodes 2 --every 1" in cmd
    assert "cores" in section(md, "Machine") and "torch" in section(md, "Machine")


def test_the_figures_are_written_beside_the_page(page):
    md = (page / "results.md").read_text()
    figs = page / "figures"
    for team in ("predator", "prey"):
        assert (figs / f"gauntlet_{team}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    heat = list(figs.glob("tournament_*.png"))
    gif = list(figs.glob("match_*.gif"))
    assert len(heat) == 1 and len(gif) == 1
    assert gif[0].read_bytes()[:6] == b"GIF89a" and gif[0].stat().st_size < 300_000
    for f in figs.iterdir():
        assert f"(figures/{f.name})" in md  # every figure is on the page, by relative path
    assert not [f for f in figs.iterdir() if f.name.startswith(".")]


def test_a_second_call_plays_nothing_and_adds_the_discussion_verbatim(
    sweep, page, tmp_path, capsys
):
    before = match_rows(sweep)
    text = (page / "results.md").read_text()
    good = tmp_path / "ok.md"
    good.write_text("Uniform and latest are *not* told apart at `episodes=2`.\n\n```\nn=2\n```\n")
    capsys.readouterr()
    assert results.main([str(sweep), "--out", str(page), *EVAL, "--discussion", str(good)]) == 0
    out = capsys.readouterr().out
    assert match_rows(sweep) == before  # no match row added or rewritten
    assert "0 episodes played" in out
    assert re.search(r"(gauntlet|tournament) [1-9]\d* (episodes )?played", out) is None, out
    md = (page / "results.md").read_text()
    # the same page, with the discussion verbatim and the option in the command
    expected = text.replace(
        "## Regenerate", f"## Discussion\n\n{good.read_text().strip()}\n\n## Regenerate"
    ).replace(f"--out {page} --episodes", f"--out {page} --discussion {good} --episodes")
    assert md == expected


def test_a_discussion_with_a_number_is_refused_in_one_line(sweep, page, tmp_path, capsys):
    text = (page / "results.md").read_text()
    bad = tmp_path / "bad.md"
    bad.write_text("# Notes\n\nThe uniform sampler\nwins 3 of 4 seeds.\n")
    capsys.readouterr()
    assert results.main([str(sweep), "--out", str(page), *EVAL, "--discussion", str(bad)]) == 1
    io = capsys.readouterr()
    err = io.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "line 4" in err[0], err
    assert "'3'" in err[0] and "outside a code span" in err[0]
    assert io.out == ""  # refused before any evaluation
    assert (page / "results.md").read_text() == text


@pytest.mark.parametrize(
    "text, ok",
    [
        ("No numbers here.", True),
        ("Inline `0.5` and ``x1`` are code.", True),
        ("    indented code 42\n", True),
        ("~~~\n12\n~~~\n", True),
        ("Seed 2 forgets.", False),
        ("A [link 3](https://example.org)", False),
        ("<b>7</b>", False),
        ("- item\n- item 9\n", False),
    ],
)
def test_check_discussion(text, ok):
    if ok:
        assert check_discussion(text) == text
    else:
        with pytest.raises(ConfigError, match="outside a code span"):
            check_discussion(text)


def test_rate_intervals_are_clipped_to_what_a_rate_can_be():
    from spwrap.evaluation.results.page import RATE, fmt_ci

    wide = mean_ci([0.0, 0.0, 1.0])  # Student-t over three seeds: past both ends
    lo, hi = wide.interval
    assert lo < 0.0 and hi > 1.0
    assert fmt_ci(wide) == f"[{lo:.3f}, {hi:.3f}]"
    assert fmt_ci(wide, RATE) == "[0.000, 1.000]"
    assert fmt_ci(mean_ci([0.4, 0.5, 0.6]), RATE) == fmt_ci(mean_ci([0.4, 0.5, 0.6]))
    assert fmt_ci(mean_ci([0.5]), RATE) == "undefined (n=1)"


@pytest.mark.slow
def test_the_published_page_is_what_the_documented_command_makes_of_the_kept_sweep(
    tmp_path, capsys
):
    """docs/results.md is regenerated, number for number, from results/thesis-arena-small
    (a copy: evaluation writes into the runs) by the command its last section names, and
    plays nothing: every match is in the kept caches."""
    import shutil

    kept = ROOT / "results" / "thesis-arena-small"
    published = (ROOT / "docs" / "results.md").read_text()
    command = section(published, "Regenerate")
    args = re.search(r"python scripts/results\.py (.+)", command)
    assert args is not None, command
    argv = args.group(1).split()
    assert argv[0] == "results/thesis-arena-small"
    sweep = tmp_path / "thesis-arena-small"
    shutil.copytree(kept, sweep)
    out = tmp_path / "docs"
    flags = argv[1:]
    flags[flags.index("--out") + 1] = str(out)
    i = flags.index("--discussion")
    flags[i + 1] = str(ROOT / flags[i + 1])
    assert results.main([str(sweep), *flags]) == 0
    log = capsys.readouterr().out
    assert "grouped crosstest: 0 episodes played" in log
    assert log.count("gauntlet 0 episodes played") == log.count("tournament 0 played") == 30
    made = (out / "results.md").read_text()
    for title in (
        "Evaluation settings",
        "Crosstest: gain per group",
        "Progress score per group",
        "Gauntlet: against fixed references",
        "One run's tournament",
        "A late match",
        "Wall time and steps",
        "Sweep config",
        "Discussion",
    ):
        assert section(made, title) == section(published, title), title
    for fig in re.findall(r"\]\((figures/[^)]+)\)", published):
        assert (out / fig).is_file(), fig


def test_the_first_paragraph_answers_from_the_tables(sweep, page):
    """The page opens with the answer: the crosstest's first and last group with the numbers
    of its table, whether any pair separates, the progress range and the bots' levels."""
    md = (page / "results.md").read_text()
    first = md.split("\n\n")[1]
    assert first.startswith(
        "- **toy** (4 of 4 runs, 2 groups, up to 2 seeds each): The crosstest ranks "
    )
    rows = table(section(md, "Crosstest: gain per group"))
    top, bottom = rows[0], rows[-1]
    assert f"ranks {top[1].removeprefix('sampler=')} first (mean gain {top[3]} {top[4]})" in first
    assert f"and {bottom[1].removeprefix('sampler=')} last ({bottom[3]} {bottom[4]})" in first
    lo = [float(x) for x in top[4].strip("[]").split(", ")]
    hi = [float(x) for x in bottom[4].strip("[]").split(", ")]
    if lo[0] > hi[1]:
        assert "1 of its 1 pairs of groups separate" in first
    else:
        assert "no pair of its 2 groups separates" in first
    prog = [float(r[3]) for r in table(section(md, "Progress score per group"))]
    assert f"from {min(prog):.3f} (" in first and f"to {max(prog):.3f} (" in first
    gt = table(section(md, "Gauntlet: against fixed references"))
    still = [float(r[5]) for r in gt if r[1] == "predator" and r[2] == "still"]
    assert f"predator against still from {min(still):.3f} (" in first
    assert "A run's training took " in first and "(the fastest run: " in first


def test_summary_separations_need_disjoint_intervals():
    from spwrap.evaluation.results.summary import gauntlet_levels, separations

    a, b, c = mean_ci([0.8, 0.9, 1.0]), mean_ci([0.0, 0.1, 0.2]), mean_ci([0.0, 0.5, 1.0])
    assert separations([("a", a), ("b", b), ("c", c)]) == [("a", "b")]
    assert separations([("a", a), ("one", mean_ci([0.0]))]) == []  # one seed: no interval
    g = {"teams": {"predator": {"references": {"still": {"win_rate": [0.0, 1.0, 0.5]}}}}}
    h = {"teams": {"predator": {"references": {"still": {"win_rate": [0.2, 0.4, 0.4]}}}}}
    (lv,) = gauntlet_levels([g, h])
    assert (lv.team, lv.reference, lv.scripted) == ("predator", "still", True)
    assert lv.first == pytest.approx(0.1) and lv.peak == pytest.approx(0.7)
    assert lv.last.mean == pytest.approx(0.45) and lv.last.n == 2


def test_one_slim_command_per_sweep_is_checked_before_anything_is_played(tmp_path, capsys):
    argv = ["a", "b", "--stall", "c", "--out", str(tmp_path / "docs"), "--slim", "spwrap sweep"]
    assert results.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: --slim: 1 commands for 3 sweeps; give one per sweep, in this order: a, b, c"
    ]
    assert not (tmp_path / "docs").exists()


def test_versions_sets_each_sweeps_every_from_its_rounds(sweep, tmp_path, capsys):
    from argparse import Namespace

    every = [results.every_of(sweep, Namespace(every=None, versions=n)) for n in (1, 2, 5)]
    assert every == [2, 1, 1]  # rounds=2: every 2, then 1 (never 0)
    assert results.every_of(sweep, Namespace(every=3, versions=None)) == 3
    argv = [str(sweep), "--out", str(tmp_path / "o"), "--every", "1", "--versions", "4"]
    assert results.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --every 1 and --versions 4: give one")
    assert not (tmp_path / "o" / "results.md").exists()


def test_the_crosstest_takes_the_runs_evaluated_before_it(sweep, page):
    """A run that finishes while the page is made (its sweep still training) is not in the
    crosstest without its gauntlet and tournament: the crosstest takes the evaluated runs."""
    from spwrap.evaluation.grouped import grouped_crosstest
    from spwrap.sweep.spec import load_sweep

    s = load_sweep(sweep)
    two = [r for r in s.runs if r.name.endswith("seed-0")]
    res = grouped_crosstest(s, ["episodes=2"], finished=(two, ["left out: later"]))
    assert sorted(res.run_group) == sorted(r.name for r in two)
    assert res.notes == ["left out: later"]
