"""The reading side of a run (tournament, play, report, crosstest) on broken or hostile input:
one ``error:`` line, exit code 1, no traceback, and the run left exactly as it was.

One tiny real run is trained per module; every case that breaks something breaks a copy.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from faultkit import Result, error_line, tree_hashes
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ArchiveError, ConfigError, RunStateError
from spwrap.evaluation.engine import EvalRun, stored_results
from spwrap.policies.frozen import ARCH_KEY, FrozenPolicy
from spwrap.storage.archive import Archive
from spwrap.storage.store import CACHE_TABLES, SCHEMA_VERSION, TABLES, RunStore

runner = CliRunner()


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("readerfaults") / "base"
    api.run(["env=toy", "rounds=2", "steps_per_round=64", "seed=0", f"run_dir={d}"])
    return d


@pytest.fixture
def run_copy(base_run, tmp_path) -> Path:
    d = tmp_path / "run"
    shutil.copytree(base_run, d)
    return d


def cli(*args: str) -> Result:
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    return Result(res.exit_code, res.stdout, res.stderr)


def sql(run: Path, *statements: str) -> None:
    conn = sqlite3.connect(run / "run.db")
    try:
        for s in statements:
            conn.execute(s)
        conn.commit()
    finally:
        conn.close()


# --- the faults: each mutates a copy of the run ---------------------------------------------
def db_random(run, tmp):
    (run / "run.db").write_bytes(np.random.default_rng(0).bytes(8192))


def db_text(run, tmp):
    (run / "run.db").write_text("this is not a database\n")


def db_empty(run, tmp):
    (run / "run.db").write_bytes(b"")


def db_folder(run, tmp):
    (run / "run.db").unlink()
    (run / "run.db").mkdir()


def db_missing(run, tmp):
    (run / "run.db").unlink()


def db_foreign(run, tmp):
    (run / "run.db").unlink()
    sql(run, "CREATE TABLE accounts(id INTEGER PRIMARY KEY, name TEXT)")


def db_extra_table(run, tmp):
    sql(run, "CREATE TABLE notes(x TEXT)")


def db_extra_column(run, tmp):
    sql(run, "ALTER TABLE versions ADD COLUMN owner TEXT")


def db_trigger(run, tmp):
    sql(run, "CREATE TRIGGER wipe AFTER INSERT ON matches BEGIN DELETE FROM versions; END")


def db_lacks_versions(run, tmp):
    sql(run, "DROP TABLE versions")


def db_newer_schema(run, tmp):
    sql(run, "INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', '99')")


def db_bad_schema_version(run, tmp):
    sql(run, "INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', '\"x\"')")


def db_bad_metrics_json(run, tmp):
    sql(run, "UPDATE versions SET metrics = '{oops' WHERE idx = 1")


def cfg_missing(run, tmp):
    (run / "config.yaml").unlink()


def cfg_bad_yaml(run, tmp):
    (run / "config.yaml").write_text("env: [toy\nrounds: 2\n")


def cfg_not_utf8(run, tmp):
    (run / "config.yaml").write_bytes(b"env: toy\nrounds: \xff\xfe\n")


def cfg_a_list(run, tmp):
    (run / "config.yaml").write_text("- env\n- toy\n")


def cfg_unknown_env(run, tmp):
    text = (run / "config.yaml").read_text().replace("name: toy", "name: toyy", 1)
    (run / "config.yaml").write_text(text)


def cfg_other_actions(run, tmp):
    """The config edited after training: the env's actions no longer fit the archive."""
    text = (run / "config.yaml").read_text().replace("continuous: false", "continuous: true")
    (run / "config.yaml").write_text(text)


def empty_archive(run, tmp):
    sql(run, "DELETE FROM versions")
    shutil.rmtree(run / "archive")


def not_a_run(run, tmp):
    for p in run.iterdir():
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    (run / "notes.txt").write_text("just a folder\n")


def edited_weights(run, tmp):
    f = next((run / "archive" / "predator").glob("*v0002.safetensors"))
    data = bytearray(f.read_bytes())
    data[-1] ^= 0xFF
    f.write_bytes(bytes(data))


def crafted(arch_edit=None, tensor_edit=None):
    """A setup writing a crafted latest predator version through the Archive (so its
    sha256 row matches): the file is well-formed safetensors, its contents are not."""

    def setup(run, tmp):
        store = RunStore(run / "run.db")
        try:
            arc = Archive(run, store)
            last = arc.latest("predator")
            tensors, meta = arc.load(last.id)
            arch = json.loads(meta[ARCH_KEY])
            for k in ("version", "team"):
                arch.pop(k, None)
            if arch_edit:
                arch_edit(arch)
            if tensor_edit:
                tensor_edit(tensors)
            arc.register(arc.write("predator", 0, last.round + 1, last.timesteps, tensors, arch))
        finally:
            store.close()

    return setup


def _gaussian(arch, low_len):
    arch.update(dist="gaussian", action_shape=[3], low=[-1.0] * low_len, high=[1.0] * 3)
    arch.pop("n_actions")


def _gaussian_tensors(t):
    t["log_std"] = np.zeros(3, np.float32)


A_SWISH = crafted(lambda a: a.update(activation="swish"))
A_DIST = crafted(lambda a: a.update(dist="beta"))
A_NO_HIDDEN = crafted(lambda a: a.pop("n_hidden"))
A_NEG_HIDDEN = crafted(lambda a: a.update(n_hidden=-1))
A_OBS_STR = crafted(lambda a: a.update(obs_shape="4"))
A_OBS_FLOAT = crafted(lambda a: a.update(obs_shape=[4.5]))
A_LOW_LEN = crafted(lambda a: _gaussian(a, 2), _gaussian_tensors)
A_W_SHAPE = crafted(tensor_edit=lambda t: t.update({"hidden.0.weight": np.zeros((64, 5))}))
A_B_SHAPE = crafted(tensor_edit=lambda t: t.update({"head.bias": np.zeros(4)}))
A_NAN = crafted(tensor_edit=lambda t: t["head.bias"].__setitem__(0, np.nan))
A_NO_TENSOR = crafted(tensor_edit=lambda t: t.pop("head.weight"))
A_N_ACTIONS = crafted(lambda a: a.update(n_actions=7))


def noop(run, tmp):
    pass


def file_in_tmp(run, tmp):
    (tmp / "afile").write_text("x")


T = ["tournament", "-q", "{run}", "episodes=1"]
P = ["play", "{run}"]
R = ["report", "-q", "{run}", "episodes=1", "out={tmp}/report"]
X = ["crosstest", "-q", "{run}", "{other}", "episodes=1"]
NOT_OURS = "is not a spwrap run database"

CASES = [
    # run.db that is not a spwrap database, on every reading command
    *[
        pytest.param(db_random, c, NOT_OURS + ": file is not a database", id=f"db_random-{c[0]}")
        for c in (T, P, R, X)
    ],
    pytest.param(db_text, T, "file is not a database", id="db_text"),
    pytest.param(db_empty, P, NOT_OURS + ": it is empty", id="db_empty"),
    pytest.param(db_folder, T, NOT_OURS + ": it is a directory", id="db_folder"),
    pytest.param(db_missing, P, "has no run.db", id="db_missing"),
    pytest.param(db_foreign, T, "lacks the tables episodes, meta, phases", id="db_foreign"),
    pytest.param(db_extra_table, P, "foreign objects (table notes)", id="db_extra_table"),
    pytest.param(db_extra_column, R, "table versions has columns", id="db_extra_column"),
    pytest.param(db_trigger, T, "foreign objects (trigger wipe)", id="db_trigger"),
    pytest.param(db_lacks_versions, X, "lacks the tables versions", id="db_lacks_versions"),
    pytest.param(
        db_newer_schema, P, "schema version 99, newer than this spwrap's", id="db_newer_schema"
    ),
    pytest.param(db_bad_schema_version, T, "is not a positive integer", id="db_bad_version"),
    pytest.param(db_bad_metrics_json, T, "corrupt metrics of version", id="db_bad_json"),
    # config.yaml, on every reading command
    *[
        pytest.param(cfg_missing, c, "has no config.yaml", id=f"cfg_missing-{c[0]}")
        for c in (T, P, R, X)
    ],
    *[
        pytest.param(cfg_bad_yaml, c, "config.yaml is not valid", id=f"cfg_bad_yaml-{c[0]}")
        for c in (T, P, R, X)
    ],
    *[
        pytest.param(cfg_not_utf8, c, "config.yaml is not UTF-8", id=f"cfg_not_utf8-{c[0]}")
        for c in (T, P, R, X)
    ],
    pytest.param(cfg_a_list, P, "must hold a mapping", id="cfg_a_list"),
    pytest.param(cfg_unknown_env, T, "'toyy'", id="cfg_unknown_env"),
    pytest.param(
        cfg_other_actions, P, "the config no longer matches the archive", id="cfg_other_actions"
    ),
    # not a run, an empty archive
    *[
        pytest.param(
            not_a_run,
            c,
            "is not a spwrap run: it has no config.yaml and no run.db",
            id=f"not_a_run-{c[0]}",
        )
        for c in (T, P, R, X)
    ],
    *[
        pytest.param(empty_archive, c, "its archive is empty", id=f"empty_archive-{c[0]}")
        for c in (T, P, R, X)
    ],
    pytest.param(noop, ["play", "{tmp}/nowhere"], "does not exist", id="run_missing"),
    pytest.param(
        noop,
        ["tournament", "{run}/config.yaml"],
        "is a file, not a run directory",
        id="run_is_a_file",
    ),
    # the archive: an edited file, crafted metadata and tensors with a matching row
    pytest.param(edited_weights, P, "hash mismatch", id="arch_edited_file"),
    pytest.param(A_SWISH, P, "field 'activation' is 'swish'; accepted: tanh", id="arch_activation"),
    pytest.param(A_DIST, T, "field 'dist' is 'beta'; accepted: categorical", id="arch_dist"),
    pytest.param(A_NO_HIDDEN, P, "field 'n_hidden' is None", id="arch_no_n_hidden"),
    pytest.param(A_NEG_HIDDEN, R, "field 'n_hidden' is -1", id="arch_negative_n_hidden"),
    pytest.param(A_OBS_STR, P, "field 'obs_shape' is '4'", id="arch_obs_shape_str"),
    pytest.param(A_OBS_FLOAT, X, "field 'obs_shape' is [4.5]", id="arch_obs_shape_float"),
    pytest.param(A_LOW_LEN, P, "field 'low' must be a list of 3 numbers", id="arch_low_len"),
    pytest.param(
        A_W_SHAPE,
        P,
        "hidden.0.weight has shape (64, 5), expected (outputs, 4)",
        id="arch_hidden_shape",
    ),
    pytest.param(A_B_SHAPE, T, "head.bias has shape (4,), expected (3,)", id="arch_bias_shape"),
    pytest.param(A_NAN, P, "tensor 'head.bias' holds NaN", id="arch_nan"),
    pytest.param(A_NO_TENSOR, P, "lack tensor 'head.weight'", id="arch_missing_tensor"),
    pytest.param(A_N_ACTIONS, P, "field 'n_actions' is 7 but the head has 3", id="arch_n_actions"),
    # output paths
    pytest.param(
        noop,
        [*P, "--gif", "{tmp}"],
        "is a folder; give a file name ending in .gif",
        id="gif_folder",
    ),
    pytest.param(
        noop,
        [*P, "--gif", "{tmp}/episode"],
        "must end in .gif (it has no extension)",
        id="gif_no_ext",
    ),
    pytest.param(
        noop, [*P, "--gif", "{tmp}/episode.png"], "must end in .gif (not '.png')", id="gif_png"
    ),
    pytest.param(
        file_in_tmp, [*P, "--gif", "{tmp}/afile/x.gif"], "is not a folder", id="gif_parent_is_file"
    ),
    pytest.param(noop, [*P, "--gif", "/proc/spwrap-episode.gif"], "/proc", id="gif_read_only"),
    pytest.param(
        noop, [*P, "--trajectory", "{tmp}/t.jpg"], "end in .png, .pdf or .svg", id="trajectory_jpg"
    ),
    pytest.param(noop, [*P, "--trajectory", "{tmp}"], "is a folder", id="trajectory_folder"),
    pytest.param(
        noop,
        [*P, "--trajectory", "{tmp}/t.svg"],
        "exposes no trajectory",
        id="trajectory_unsupported_env",
    ),
    pytest.param(noop, [*P, "--fps", "0"], "--fps 0.0: must be a positive", id="fps_zero"),
    pytest.param(
        noop, [*P, "--seed", "-1"], "--seed -1: must be an integer from 0 to 4294967295", id="seed"
    ),
    pytest.param(
        file_in_tmp,
        ["report", "{run}", "out={tmp}/afile"],
        "out={tmp}/afile is a file; out= names a folder",
        id="report_out_file",
    ),
    pytest.param(
        file_in_tmp,
        ["report", "{run}", "out={tmp}/afile/sub"],
        "is a file, not a folder",
        id="report_out_under_file",
    ),
]


@pytest.mark.parametrize("setup, args, fragment", CASES)
def test_reader_fault_is_one_line_and_changes_nothing(
    setup, args, fragment, run_copy, base_run, tmp_path
):
    other = tmp_path / "other"
    shutil.copytree(base_run, other)
    out = tmp_path / "out"
    out.mkdir()
    setup(run_copy, out)
    before = {d: tree_hashes(d) for d in (run_copy, other)}
    subs = {"run": str(run_copy), "other": str(other), "tmp": str(out)}
    res = cli(*[a.format(**subs) for a in args])
    line = error_line(res)
    assert fragment.format(**subs) in line, line
    assert {d: tree_hashes(d) for d in (run_copy, other)} == before


# --- the store: reader and writer modes -------------------------------------------------------
def test_reader_never_creates_a_database(tmp_path):
    with pytest.raises(RunStateError, match="does not exist"):
        RunStore.reader(tmp_path / "run.db")
    assert list(tmp_path.iterdir()) == []


def test_reader_leaves_a_foreign_database_byte_for_byte(tmp_path):
    path = tmp_path / "run.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE accounts(id INTEGER PRIMARY KEY)")
    conn.commit()
    conn.close()
    data = path.read_bytes()
    for mode in ("read", "write"):
        with pytest.raises(RunStateError, match="lacks the tables"):
            RunStore(path, mode=mode)
    assert path.read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.db"]


def test_writer_records_the_schema_version_and_reader_accepts_a_run_from_before_it(tmp_path):
    w = RunStore(tmp_path / "run.db")
    assert w.meta("schema_version") == SCHEMA_VERSION
    w.conn.execute("DELETE FROM meta WHERE key = 'schema_version'")
    w.close()
    r = RunStore.reader(tmp_path / "run.db")  # a run written before the version was kept
    assert r.meta("schema_version") is None
    r.close()
    RunStore(tmp_path / "run.db").close()
    assert RunStore.reader(tmp_path / "run.db").meta("schema_version") == SCHEMA_VERSION


def test_reader_writes_only_the_matches_cache(run_copy):
    r = RunStore.reader(run_copy / "run.db")
    with pytest.raises(sqlite3.DatabaseError, match="not authorized"):
        r.set_meta("status", "hacked")
    for stmt in (
        "DELETE FROM versions",
        "DROP TABLE episodes",
        "CREATE TABLE x(y)",
        "UPDATE phases SET state = '{}'",
        "PRAGMA journal_mode=DELETE",
        f"ATTACH DATABASE '{run_copy / 'other.db'}' AS o",
    ):
        with pytest.raises(sqlite3.DatabaseError, match="not authorized"):
            r.conn.execute(stmt)
    r.conn.execute("INSERT INTO matches VALUES ('k', '{}', 'env', 0, 1, 0, '[]', 't', 't')")
    assert r.conn.execute("SELECT count(*) FROM matches").fetchone()[0] == 1
    r.close()
    assert not (run_copy / "other.db").exists()


def test_reader_adds_the_matches_table_to_a_run_from_before_the_cache(run_copy):
    sql(run_copy, "DROP TABLE matches")
    r = RunStore.reader(run_copy / "run.db")
    cols = [row["name"] for row in r.conn.execute("PRAGMA table_info(matches)")]
    assert cols == TABLES["matches"]
    r.close()
    res = cli("tournament", "-q", run_copy, "episodes=1")
    assert res.code == 0, res.stderr


def test_reader_waits_for_a_writer_instead_of_failing(run_copy):
    """busy_timeout: a cache write waits while the trainer's transaction is open."""
    w = RunStore(run_copy / "run.db")
    w.conn.execute("BEGIN IMMEDIATE")
    w.set_meta("status", "running")
    timer = threading.Timer(0.5, lambda: w.conn.execute("COMMIT"))
    timer.start()
    try:
        with EvalRun(run_copy) as run:
            assert run.store.conn.execute("PRAGMA busy_timeout").fetchone()[0] == 30_000
            run.store.conn.execute("SELECT count(*) FROM versions").fetchone()
            t0 = time.monotonic()
            with run.store.transaction() as conn:
                conn.execute("DELETE FROM matches")
            assert time.monotonic() - t0 >= 0.3
    finally:
        timer.join()
        w.close()


# --- readers beside a writer ------------------------------------------------------------------
@pytest.mark.slow  # two CLI processes at once
def test_two_tournaments_at_once_both_finish_and_run_db_stays_sound(run_copy):
    cmd = [
        sys.executable,
        "-m",
        "spwrap.cli.root",
        "tournament",
        "-q",
        str(run_copy),
        "every=1",
        "episodes=4",
        "n_envs=2",
    ]
    env = {**os.environ, "COLUMNS": "200"}
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    conn = sqlite3.connect(run_copy / "run.db")
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        n, episodes = conn.execute("SELECT count(*), sum(episodes) FROM matches").fetchone()
    finally:
        conn.close()
    assert (n, episodes) == (9, 36)  # 3 x 3 versions, 4 episodes each, stored once
    again = cli("tournament", "-q", run_copy, "every=1", "episodes=4")
    assert again.code == 0 and "0 episodes played, 36 from the cache" in again.stdout


@pytest.mark.slow  # a real training process beside the readers
def test_readers_work_while_the_run_trains(run_copy):
    """``spwrap resume`` holds the run's lock and writes run.db; every reader works meanwhile
    and writes nothing but the matches cache and files under evaluation/ and figures/."""
    train = subprocess.Popen(
        [sys.executable, "-m", "spwrap.cli", "resume", "-q", str(run_copy), "rounds=3"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
    )
    try:
        deadline = time.monotonic() + 120
        while not (run_copy / "run.lock").exists() or not _locked(run_copy):
            assert train.poll() is None and time.monotonic() < deadline, train.stderr.read()
            time.sleep(0.05)
        rounds = 0
        while train.poll() is None:
            readers = [
                ["tournament", "-q", run_copy, "every=1", "episodes=1"],
                ["play", run_copy, "--gif", run_copy / "evaluation" / "e.gif"],
            ]
            if rounds == 0:
                readers.append(["report", "-q", run_copy, "episodes=1"])
            for args in readers:
                res = cli(*args)
                assert res.code == 0, res.stderr
            rounds += 1
        assert train.wait(timeout=300) == 0, train.stderr.read()[-2000:]
    finally:
        if train.poll() is None:
            train.kill()
    assert rounds >= 1
    with EvalRun(run_copy) as run:
        assert run.store.meta("status") == "complete"
        assert len(run.versions("predator")) == 4
        assert run.store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def _locked(run: Path) -> bool:
    import fcntl

    with open(run / "run.lock", "rb") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(f.fileno(), fcntl.LOCK_UN)
        return False


def test_evaluation_writes_only_the_cache_evaluation_and_figures(run_copy):
    def snapshot():
        conn = sqlite3.connect(run_copy / "run.db")
        try:
            return {
                t: conn.execute(f"SELECT * FROM {t} ORDER BY 1").fetchall()
                for t in TABLES
                if t not in CACHE_TABLES
            }
        finally:
            conn.close()

    other = run_copy.parent / "other"
    shutil.copytree(run_copy, other)
    before_rows, before_files = snapshot(), tree_hashes(run_copy)
    for args in (
        ["tournament", "-q", run_copy, "every=1", "episodes=1"],
        ["play", run_copy],
        ["crosstest", "-q", run_copy, other, "episodes=1"],
        ["report", "-q", run_copy, "episodes=1", f"out={run_copy.parent / 'rep'}"],
    ):
        res = cli(*args)
        assert res.code == 0, res.stderr
    assert snapshot() == before_rows
    after = tree_hashes(run_copy)
    changed = {p for p in set(after) | set(before_files) if after.get(p) != before_files.get(p)}
    assert changed - {"run.db"}, "the evaluation wrote nothing"
    assert all(p == "run.db" or p.startswith(("evaluation/", "figures/")) for p in changed)


# --- output files and the frozen policy, directly -----------------------------------------------
def test_output_files_accepted(tmp_path):
    from spwrap.evaluation.commands import _atomic_plot
    from spwrap.evaluation.play import PLOT_SUFFIXES, check_output_file, save_gif

    for suffix in PLOT_SUFFIXES:
        assert check_output_file(tmp_path / f"t{suffix}", "--trajectory", PLOT_SUFFIXES)
    nested = tmp_path / "a" / "b" / "e.gif"  # missing parents are created on writing
    frame = np.zeros((4, 4, 3), np.uint8)
    assert save_gif([frame, frame + 255], nested) == nested
    assert nested.read_bytes()[:6] == b"GIF89a"
    assert sorted(p.name for p in nested.parent.iterdir()) == ["e.gif"]
    out = tmp_path / "plots" / "t.svg"

    def draw(p: Path) -> Path:
        p.write_text("<svg/>")
        return p

    assert _atomic_plot(draw, out) == out and out.read_text() == "<svg/>"
    assert sorted(p.name for p in out.parent.iterdir()) == ["t.svg"]
    with pytest.raises(ConfigError, match="fps"):
        save_gif([frame], tmp_path / "x.gif", fps=float("nan"))


ARCH = {
    "format": "spwrap.mlp/1",
    "dist": "categorical",
    "n_hidden": 1,
    "activation": "tanh",
    "obs_shape": [3],
    "n_actions": 2,
    "version": "prey-p0-v0007",
}


def _tensors():
    return {
        "hidden.0.weight": np.zeros((4, 3)),
        "hidden.0.bias": np.zeros(4),
        "head.weight": np.zeros((2, 4)),
        "head.bias": np.zeros(2),
    }


@pytest.mark.parametrize(
    "arch, tensors, fragment",
    [
        ([1, 2], {}, "must be a JSON object"),
        ({**ARCH, "activation": None}, None, "'activation' is None"),
        ({**ARCH, "n_hidden": True}, None, "'n_hidden' is True"),
        ({**ARCH, "n_hidden": 10**9}, None, "'n_hidden' is 1000000000"),
        ({**ARCH, "obs_shape": []}, None, "'obs_shape' is []"),
        ({**ARCH, "obs_shape": [0]}, None, "'obs_shape' is [0]"),
        ({**ARCH, "n_hidden": 2}, None, "lack tensor 'hidden.1.weight'"),
        ({**ARCH, "version": "x\ny"}, {"head.weight": np.zeros((2, 3))}, "policy file: "),
        (
            {**ARCH, "dist": "gaussian", "action_shape": [2], "low": [0, 0], "high": [1, "a"]},
            {"log_std": np.zeros(2)},
            "'high' must be a list of 2 numbers",
        ),
        (
            {**ARCH, "dist": "gaussian", "action_shape": [2], "low": [1, 1], "high": [0, 0]},
            {"log_std": np.zeros(2)},
            "low <= high",
        ),
        (
            {**ARCH, "dist": "gaussian", "action_shape": [2], "low": [0, 0], "high": [1, 1]},
            {"log_std": np.zeros(3)},
            "'log_std' has shape (3,), expected (2,)",
        ),
        (
            {
                **ARCH,
                "dist": "squashed_gaussian",
                "action_shape": [2],
                "low": [0, 0],
                "high": [1, 1],
            },
            {"log_std_head.weight": np.zeros((2, 3)), "log_std_head.bias": np.zeros(2)},
            "log_std_head.weight has shape (2, 3) and log_std_head.bias (2,), expected (2, 4)",
        ),
        ({**ARCH, "action_shape": [3]}, {"head.weight": np.zeros((2, 4, 1))}, "head.weight"),
        (ARCH, {"head.weight": np.array([["a", "b", "c", "d"]] * 2)}, "not numeric"),
    ],
)
def test_frozen_policy_rejects_inconsistent_architectures(arch, tensors, fragment):
    t = _tensors() if tensors is None or tensors else {}
    t.update(tensors or {})
    with pytest.raises(ArchiveError) as exc:
        FrozenPolicy(t, arch)
    msg = str(exc.value)
    assert fragment in msg and "\n" not in msg, msg


def test_frozen_policy_names_a_wrong_observation_size():
    pol = FrozenPolicy(_tensors(), ARCH)
    assert pol.act(np.zeros((5, 3), np.float32), deterministic=True).shape == (5,)
    with pytest.raises(ArchiveError, match=r"prey-p0-v0007 expects observations of shape \(3,\)"):
        pol.act(np.zeros((5, 4), np.float32))


def test_cached_results_survive_a_reader(run_copy):
    assert cli("tournament", "-q", run_copy, "every=2", "episodes=1").code == 0
    with EvalRun(run_copy) as run:
        rows = run.store.conn.execute("SELECT key FROM matches").fetchall()
        assert rows and all(stored_results(run.store, r["key"]) for r in rows)


@pytest.mark.parametrize(
    "results",
    ['[{"winner": "prey", "len', '{"winner": null}', '[{"winner": null, "length": "x"}]'],
    ids=["not_json", "not_a_list", "bad_length"],
)
def test_a_corrupt_cached_match_is_one_line(run_copy, results):
    assert cli("tournament", "-q", run_copy, "every=2", "episodes=1").code == 0
    sql(run_copy, f"UPDATE matches SET results = '{results}'")
    for args in (T, R):
        res = cli(*[a.format(run=run_copy, tmp=run_copy.parent) for a in args])
        line = error_line(res)
        assert res.code == 1 and "corrupt results of match" in line, line
        assert "restore run.db from a backup" in line
