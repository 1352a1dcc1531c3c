"""``scripts/results.py --slim CMD``: a sweep that keeps only what its results page reads
regenerates the same page playing nothing, and a command that needs a removed file says so
in one line naming ``CMD``."""

from __future__ import annotations

import importlib.util
import re
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ArchiveError, RunStateError
from spwrap.storage.store import RunStore
from spwrap.sweep.spec import Sweep, SweepRun

ROOT = Path(__file__).resolve().parents[2]
TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1"]
SAMPLERS = ("uniform", "latest")
BASE = {"env": {"name": "toy"}, "rounds": 2, "steps_per_round": 64}
EVAL = ["--episodes", "2", "--every", "1"]
REBUILD = "spwrap sweep sampler=uniform,latest seed=0 env=toy rounds=2 sweep_dir=sweep"
NOTE = "The sweep's runs are a slim copy"


def _script():
    spec = importlib.util.spec_from_file_location("results_slim", ROOT / "scripts/results.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


results = _script()


def _page(folder: Path, *extra: str) -> str:
    """The page of ``folder/sweep`` written to ``folder/docs`` (relative paths, so that the
    command on the page is the same in every folder)."""
    assert results.main(["sweep", "--out", "docs", *EVAL, *extra]) == 0
    return (folder / "docs/results.md").read_text()


def _cache(folder: Path) -> dict[str, tuple[int, str | None]]:
    out = {}
    for db in sorted((folder / "sweep").glob("*/run.db")):
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
            out[db.parent.name] = conn.execute(
                "SELECT count(*), max(updated_at) FROM matches"
            ).fetchone()
    return out


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> Path:
    """A tiny sweep (toy, 2 rounds) and its page, in ``FULL/sweep`` and ``FULL/docs``."""
    top = tmp_path_factory.mktemp("full")
    d = top / "sweep"
    runs = []
    for s in SAMPLERS:
        name = f"sampler-{s}_seed-0"
        api.run([*TINY, f"sampler={s}", "seed=0", f"run_dir={d / name}"])
        runs.append(SweepRun(name, {"sampler": s, "seed": 0}, d / name))
    grid: dict[str, list[Any]] = {"sampler": list(SAMPLERS), "seed": [0]}
    (d / "sweep.yaml").write_text(
        yaml.safe_dump(Sweep(d, BASE, grid, runs).as_dict(), sort_keys=False)
    )
    mp = pytest.MonkeyPatch()
    mp.chdir(top)
    try:
        _page(top)
    finally:
        mp.undo()
    return top


@pytest.fixture(scope="module")
def slim(full, tmp_path_factory) -> Path:
    """The same sweep made slim with ``--slim``, in ``SLIM/sweep``."""
    top = tmp_path_factory.mktemp("slim")
    shutil.copytree(full / "sweep", top / "sweep")
    mp = pytest.MonkeyPatch()
    mp.chdir(top)
    try:
        _page(top, "--slim", REBUILD)
    finally:
        mp.undo()
    # the runs' own figures are gone (evaluating draws them again; the page has its own)
    assert not list((top / "sweep").glob("*/figures"))
    return top


def test_the_slim_page_is_the_full_page_and_plays_nothing(full, slim, monkeypatch, capsys):
    monkeypatch.chdir(slim)
    before = _cache(slim)
    md = _page(slim)  # again, on the slim copy
    assert _cache(slim) == before  # no match played, no row written
    out = capsys.readouterr().out
    played = re.findall(r"(\d+) (?:episodes )?played", out)
    assert len(played) == 5 and set(played) == {"0"}, out
    want = (full / "docs/results.md").read_text()
    head, note = md.split(NOTE)
    assert head.rstrip() == want.rstrip()  # the same page, then the note of the slim copy
    assert f"```bash\n{REBUILD}\n```" in note
    for fig in sorted((full / "docs/figures").iterdir()):
        assert (slim / "docs/figures" / fig.name).read_bytes() == fig.read_bytes(), fig.name


def test_a_slim_run_keeps_its_rows_and_only_the_played_weights(full, slim):
    for run in sorted((slim / "sweep").glob("sampler-*")):
        store = RunStore.reader(run / "run.db")
        try:
            rec = store.slim()
            versions = store.versions()
            progress = store.progress()
            states = [store.phase_state(seq) for seq in store.phase_seqs()]
            picks = len(store.pick_counts())
        finally:
            store.close()
        assert rec is not None and rec.command == REBUILD
        assert progress.episodes == 0 and picks == 0  # no per-episode training log
        assert progress.phases == 4 and len(versions) == 6  # the phases and versions stay
        assert all(set(st) == {"versions"} for st in states[:-1])
        assert {"learners", "pools", "elo"} <= set(states[-1])  # the last phase whole
        files = {p.stem for p in (run / "archive").rglob("*.safetensors")}
        assert files == {v.id for v in versions} - rec.pruned  # the GIF's, at most
        assert len(files) <= 2 and len(versions) == 6  # every row stays
        assert not (run / "learners").exists() and not (run / "tb").exists()
        assert not list(run.glob("run.db-*"))  # a rollback journal: readers leave no -wal, -shm
        with sqlite3.connect(f"file:{run / 'run.db'}?mode=ro", uri=True) as conn:
            assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
        full_run = full / "sweep" / run.name
        assert (run / "run.lock").exists() == (full_run / "run.lock").exists()  # none added
        assert (run / "config.yaml").is_file() and (run / "metrics.csv").is_file()
        assert (run / "metrics.csv").read_text() == (full_run / "metrics.csv").read_text()
    kept = sum(
        len(list((r / "archive").rglob("*.safetensors")))
        for r in (slim / "sweep").glob("sampler-*")
    )
    assert kept == 2  # the latest version of each team of the run the page shows


def _pruned(slim: Path) -> tuple[Path, str]:
    """A run of the slim copy and one of its pruned versions."""
    run = next(r for r in sorted((slim / "sweep").glob("sampler-*")) if (r / "archive").is_dir())
    store = RunStore.reader(run / "run.db")
    try:
        rec = store.slim()
    finally:
        store.close()
    assert rec is not None and rec.pruned
    return run, sorted(rec.pruned)[0]


def test_playing_a_pruned_version_is_one_line_naming_the_sweep(slim):
    run, vid = _pruned(slim)
    team = vid.split("-p")[0]
    with pytest.raises(ArchiveError) as err:
        api.play(run, {team: vid})
    msg = str(err.value)
    assert msg.startswith(f"version {vid}'s weights are not in this slim copy")
    assert msg.endswith(f"rerun the sweep: {REBUILD}") and "\n" not in msg
    res = CliRunner().invoke(app, ["play", str(run), "-v", f"{team}={vid}"])
    assert res.exit_code == 1
    assert res.output.strip().splitlines()[-1].startswith("error: version ")
    assert "Traceback" not in res.output and "crafted" not in res.output


def test_resuming_a_slim_run_is_one_line_and_writes_nothing(slim):
    run, _ = _pruned(slim)
    config = (run / "config.yaml").read_bytes()
    with pytest.raises(RunStateError, match=r"is a slim copy of a run .* rerun the sweep: "):
        api.resume(run, ["rounds=3"])
    assert (run / "config.yaml").read_bytes() == config


def test_the_page_with_other_settings_says_it_needs_the_full_sweep(slim, monkeypatch, capsys):
    monkeypatch.chdir(slim)
    assert results.main(["sweep", "--out", "other", "--episodes", "3", "--every", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert "not in this slim copy" in err[0] and err[0].endswith(REBUILD)


def test_an_empty_slim_command_is_refused(full, capsys):
    assert results.main([str(full / "sweep"), "--out", str(full / "x"), "--slim", " "]) == 1
    assert "give the sweep command" in capsys.readouterr().err


def test_the_report_of_a_slim_run_says_why_it_plays_no_episode(slim, tmp_path):
    # the run the page does not show keeps no weights at all, its latest versions neither
    for run in sorted((slim / "sweep").glob("sampler-*")):
        if not list((run / "archive").rglob("*.safetensors")):
            break
    else:
        raise AssertionError("every run kept weights")
    out = tmp_path / "report"
    api.report([run], ["episodes=2", "every=1", f"out={out}"])
    md = (out / "report.md").read_text()
    assert "No episode: version " in md and f"rerun the sweep: {REBUILD}" in md
    assert "The opponent picks are not in this slim copy" in md
