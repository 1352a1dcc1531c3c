"""``scripts/results.py SWEEP SWEEP --stall SWEEP --stall-env KEY=VALUE``: one page for two
games, the stall hypotheses against their baseline, every number from the runs' gauntlets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_results_page import EVAL, match_rows, results, section, table

from spwrap import api
from spwrap.sweep.spec import Sweep, SweepRun

pytestmark = pytest.mark.slow

TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1"]


def make_sweep(d: Path, base: dict[str, Any], grid: dict[str, list[Any]], cells) -> Path:
    """Train ``cells`` (name, overrides, values) into ``d`` and write its sweep.yaml."""
    runs = []
    for name, overrides, values in cells:
        api.run([*TINY, *overrides, f"run_dir={d / name}"])
        runs.append(SweepRun(name, values, d / name))
    (d / "sweep.yaml").write_text(yaml.safe_dump(Sweep(d, base, grid, runs).as_dict()))
    return d


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    base = {"env": {"name": "toy"}, "rounds": 2, "steps_per_round": 64}
    out = {}
    for game, extra in (("line6", []), ("line4", ["env.size=4"])):
        cells = [
            (
                f"sampler-{s}_seed-{k}",
                [*extra, f"sampler={s}", f"seed={k}"],
                {"sampler": s, "seed": k},
            )
            for s in ("uniform", "latest")
            for k in (0, 1)
        ]
        grid = {"sampler": ["uniform", "latest"], "seed": [0, 1]}
        out[game] = make_sweep(tmp_path_factory.mktemp(game), base, grid, cells)
    stall_base = {**base, "sampler": {"name": "latest"}}
    variant = {"name": "toy", "randomize": True}
    cells = [
        (
            f"env-randomize_seed-{k}",
            ["sampler=latest", "env.randomize=true", f"seed={k}"],
            {"env": variant, "seed": k},
        )
        for k in (0, 1)
    ]
    out["stall"] = make_sweep(
        tmp_path_factory.mktemp("stall"), stall_base, {"env": [variant], "seed": [0, 1]}, cells
    )
    return out


def test_one_page_for_two_games_and_the_stall_hypotheses(sweeps, tmp_path, capsys):
    out = tmp_path / "docs"
    argv = [str(sweeps["line6"]), str(sweeps["line4"]), "--out", str(out), *EVAL]
    argv += ["--stall", str(sweeps["stall"]), "--stall-env", "max_cycles=5"]
    assert results.main(argv) == 0, capsys.readouterr()
    md = (out / "results.md").read_text()
    # the first paragraph: a bullet per game (named by its sweep: both play toy), then the stall
    first = md.split("\n\n")[1].splitlines()
    names = [sweeps["line6"].name, sweeps["line4"].name]
    assert [ln.split("**")[1] for ln in first] == [*names, "where learning stalls"]
    for name in names:  # each game's sections, titled with its name, figures in its folder
        rows = table(section(md, f"{name}: Crosstest: gain per group"))
        assert {r[1] for r in rows} == {"sampler=uniform", "sampler=latest"}
        assert (out / "figures" / name / "gauntlet_predator.png").is_file()
        assert f"(figures/{name}/gauntlet_predator.png)" in md
    # the stall table: the baseline (line6's latest runs), the trained hypothesis, the
    # evaluation-only one; each row's last value is the mean of its runs' gauntlets
    rows = table(section(md, "Where learning stalls"))
    labels = list(dict.fromkeys(r[0] for r in rows))
    assert labels == [
        "baseline (sampler=latest)",
        "env=toy(randomize=true)",
        "env.max_cycles=5 (evaluation only)",
    ]
    by = {(r[0], r[3], r[4]): r for r in rows}
    for label, folder, runs in (
        (
            "baseline (sampler=latest)",
            sweeps["line6"],
            ["sampler-latest_seed-0", "sampler-latest_seed-1"],
        ),
        (
            "env=toy(randomize=true)",
            sweeps["stall"],
            ["env-randomize_seed-0", "env-randomize_seed-1"],
        ),
    ):
        for team in ("predator", "prey"):
            last = [
                json.loads((folder / n / "evaluation/gauntlet.json").read_text())["teams"][team][
                    "references"
                ]["still"]["win_rate"][-1]
                for n in runs
            ]
            assert by[(label, team, "still")][7] == f"{np.mean(last):.3f}"
    evaluation_only = by[("env.max_cycles=5 (evaluation only)", "prey", "still")]
    assert evaluation_only[1] == "evaluation" and evaluation_only[2].startswith("2 (")
    # the evaluation-only gauntlet wrote nothing of its own: the baseline runs' gauntlet.json
    # is the page's default one (episodes=2, no max_cycles override)
    g = json.loads((sweeps["line6"] / "sampler-latest_seed-0/evaluation/gauntlet.json").read_text())
    assert "max_cycles" not in g["options"]["env"] and g["options"]["episodes"] == 2
    # the stall line says what each hypothesis did against the baseline, numbers from the table
    stall = first[-1]
    base_prey = by[("baseline (sampler=latest)", "prey", "still")]
    assert f"(baseline {base_prey[7]} " in stall
    # a second call plays nothing and writes the same page
    before = {k: match_rows(v) for k, v in sweeps.items()}
    capsys.readouterr()
    assert results.main(argv) == 0
    log = capsys.readouterr().out
    assert {k: match_rows(v) for k, v in sweeps.items()} == before
    assert " 0 episodes played" in log and "max_cycles" in log
    assert (out / "results.md").read_text() == md
    assert "--stall " in section(md, "Regenerate") and "--stall-env max_cycles=5" in md


def test_a_stall_sweep_without_its_baseline_game_is_one_line(sweeps, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    spec = yaml.safe_load((sweeps["stall"] / "sweep.yaml").read_text())
    spec["base"]["sampler"] = {"name": "pfsp"}
    (other / "sweep.yaml").write_text(yaml.safe_dump(spec))
    argv = [str(sweeps["line6"]), "--out", str(tmp_path / "docs"), *EVAL, "--stall", str(other)]
    assert results.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --stall ") and "pfsp" in err[0], err
    assert "groups: sampler=" in err[0]
