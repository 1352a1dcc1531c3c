"""The evaluation cache's rows in run.db (schema version 2): a match's env and players stored
once in ``match_parts``, its episodes column-wise; rows of version 1 read as they are."""

from __future__ import annotations

import json
import os
import sqlite3
import stat

import pytest

from spwrap.errors import RunStateError
from spwrap.storage.store import MatchRow, RunStore

ENV = json.dumps({"env": "toy", "params": {"size": 5, "randomize": True}, "teams": {}})


def player(team: str, i: int) -> dict:
    return {"version": f"{team}-p0-v{i:04d}", "sha256": f"{i:064x}", "round": i, "idx": i}


def episodes(n: int, seed: int = 0) -> list[dict]:
    return [
        {
            "winner": ["predator", "prey", None][(seed + k) % 3],
            "length": 10 + k,
            "returns": {"predator": 0.25 * k - seed, "prey": -0.25 * k + seed},
        }
        for k in range(n)
    ]


def matches(n: int) -> list[MatchRow]:
    return [
        MatchRow(
            f"{i:064x}",
            {"predator": player("predator", i % 4), "prey": player("prey", i // 4)},
            ENV,
            i,
            True,
            episodes(5, i),
        )
        for i in range(n)
    ]


@pytest.fixture
def store(tmp_path):
    s = RunStore(tmp_path / "run.db")
    yield s
    s.close()


def test_a_match_row_comes_back_as_it_was_stored(store):
    rows = matches(12)
    store.save_matches(rows)
    got = {m.key: m for m in store.matches()}
    for m in rows:
        back = got[m.key]
        assert (back.players, back.env, back.seed, back.deterministic, back.results) == (
            m.players,
            m.env,
            m.seed,
            m.deterministic,
            m.results,
        )
        assert store.match_results(m.key) == m.results


def test_a_new_cache_stores_its_key_once(store):
    assert table_sql(store).endswith("WITHOUT ROWID")
    indexes = "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND tbl_name = 'matches'"
    assert store.conn.execute(indexes).fetchone()[0] == 0  # no second b-tree of the keys


def test_the_env_and_each_player_are_stored_once(store):
    store.save_matches(matches(12))  # 4 predators x 3 prey, one env
    texts = [t for (t,) in store.conn.execute("SELECT text FROM match_parts")]
    assert len(texts) == 1 + 4 + 3
    assert texts.count(ENV) == 1
    raw = store.conn.execute("SELECT players, env, results FROM matches").fetchall()
    assert all(json.loads(r["players"]).keys() == {"predator", "prey"} for r in raw)
    assert all(isinstance(v, int) for r in raw for v in json.loads(r["players"]).values())
    assert all(r["env"].isdigit() for r in raw)
    assert all(isinstance(json.loads(r["results"]), dict) for r in raw)  # column-wise


def test_a_row_is_a_third_of_a_version_1_row(store):
    rows = matches(40)
    store.save_matches(rows)
    v2 = sum(
        len(r["players"]) + len(r["env"]) + len(r["results"])
        for r in store.conn.execute("SELECT players, env, results FROM matches")
    )
    v1 = sum(
        len(json.dumps(m.players, sort_keys=True)) + len(m.env) + len(json.dumps(m.results))
        for m in rows
    )
    assert v2 * 3 < v1


def test_episodes_of_other_teams_keep_one_dict_each(store):
    odd = [
        {"winner": "a", "length": 3, "returns": {"a": 1.0}},
        {"winner": None, "length": 4, "returns": {"a": 0.0, "b": 0.5}},
    ]
    store.save_matches([MatchRow("k" * 64, {"a": player("a", 0)}, ENV, 0, False, odd)])
    assert store.match_results("k" * 64) == odd
    assert isinstance(
        json.loads(store.conn.execute("SELECT results FROM matches").fetchone()[0]), list
    )


V1_TABLE = """CREATE TABLE matches(
    key TEXT PRIMARY KEY, players TEXT NOT NULL, env TEXT NOT NULL, seed INTEGER NOT NULL,
    deterministic INTEGER NOT NULL, episodes INTEGER NOT NULL, results TEXT NOT NULL,
    created_at TEXT NOT NULL, updated_at TEXT NOT NULL)"""


def table_sql(store: RunStore) -> str:
    return store.conn.execute("SELECT sql FROM sqlite_master WHERE name = 'matches'").fetchone()[0]


def v1_row(conn: sqlite3.Connection, m: MatchRow) -> None:
    conn.execute(
        "INSERT INTO matches VALUES (?,?,?,?,?,?,?,?,?)",
        (
            m.key,
            json.dumps(m.players, sort_keys=True),
            m.env,
            m.seed,
            int(m.deterministic),
            len(m.results),
            json.dumps(m.results),
            "2026-01-01T00:00:00",
            "2026-01-01T00:00:00",
        ),
    )


def version_1_run(tmp_path, rows: list[MatchRow]):
    """A run.db as spwrap wrote it before schema version 2: no match_parts, whole texts, a
    matches table with rowids."""
    s = RunStore(tmp_path / "run.db")
    with s.transaction() as conn:
        conn.execute("DROP TABLE match_parts")
        conn.execute("DROP TABLE matches")
        conn.execute(V1_TABLE)
        conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
        for m in rows:
            v1_row(conn, m)
    s.close()
    return tmp_path / "run.db"


def test_version_1_rows_are_read_and_new_rows_join_them(tmp_path):
    old, new = matches(6)[:3], matches(6)[3:]
    path = version_1_run(tmp_path, old)
    reader = RunStore.reader(path)
    has_parts = "SELECT count(*) FROM sqlite_master WHERE name = 'match_parts'"
    try:
        assert [m.results for m in reader.matches()] == [m.results for m in old]
        assert reader.match_results(old[0].key) == old[0].results
        # opening and reading change nothing: a training run of an older spwrap goes on
        assert reader.conn.execute(has_parts).fetchone()[0] == 0
        reader.save_matches(new)  # storing a match adds match_parts (as the reader may)
        assert reader.conn.execute(has_parts).fetchone()[0] == 1
        with pytest.raises(sqlite3.DatabaseError, match="not authorized"):
            reader.conn.execute("CREATE TABLE other(x)")  # the authorizer is back
        got = {m.key: (m.players, m.env, m.results) for m in reader.matches()}
        assert got == {m.key: (m.players, m.env, m.results) for m in old + new}
    finally:
        reader.close()


def test_a_read_only_version_1_run_is_read_as_it_is(tmp_path):
    old = matches(3)
    path = version_1_run(tmp_path, old)
    os.chmod(path, stat.S_IRUSR)
    os.chmod(tmp_path, stat.S_IRUSR | stat.S_IXUSR)
    try:
        reader = RunStore.reader(path)
        try:
            assert [m.players for m in reader.matches()] == [m.players for m in old]
        finally:
            reader.close()
    finally:
        os.chmod(tmp_path, stat.S_IRWXU)
        os.chmod(path, stat.S_IRUSR | stat.S_IWUSR)


def test_deleting_matches_drops_the_parts_no_row_names(store):
    rows = matches(12)
    store.save_matches(rows)
    store.delete_matches([m.key for m in rows if m.players["prey"]["idx"] != 0])
    texts = {t for (t,) in store.conn.execute("SELECT text FROM match_parts")}
    kept = [m for m in rows if m.players["prey"]["idx"] == 0]
    want = {ENV} | {json.dumps(p, sort_keys=True) for m in kept for p in m.players.values()}
    assert texts == want
    assert [m.key for m in store.matches()] == [m.key for m in kept]


def test_a_row_naming_a_missing_part_is_one_error(store):
    store.save_matches(matches(2))
    store.conn.execute("DELETE FROM match_parts WHERE text = ?", (ENV,))
    with pytest.raises(RunStateError, match=r"names part \d+, which match_parts lacks") as e:
        store.matches()
    assert "\n" not in str(e.value)
    store.conn.execute('UPDATE matches SET players = \'{"prey": "x"}\'')
    with pytest.raises(RunStateError, match="corrupt player 'prey' of match"):
        store.matches()


def test_upgrading_rewrites_version_1_rows_with_the_same_meaning_and_times(tmp_path):
    path = version_1_run(tmp_path, matches(8)[:5])
    store = RunStore(path)
    try:
        store.save_matches(matches(8)[5:])
        before = [(m.key, m.players, m.env, m.results) for m in store.matches()]
        times = store.conn.execute("SELECT key, created_at, updated_at FROM matches").fetchall()
        size = store.conn.execute("SELECT sum(length(players) + length(env)) FROM matches")
        size = size.fetchone()[0]
        assert "WITHOUT ROWID" not in table_sql(store)
        assert (
            store.conn.execute(
                "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND tbl_name = 'matches'"
            ).fetchone()[0]
            == 1
        )
        assert store.upgrade_matches() == 5
        assert "WITHOUT ROWID" in table_sql(store)  # the key stored once
        assert (
            store.conn.execute(
                "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND tbl_name = 'matches'"
            ).fetchone()[0]
            == 0
        )
        assert [(m.key, m.players, m.env, m.results) for m in store.matches()] == before
        assert (
            store.conn.execute("SELECT key, created_at, updated_at FROM matches").fetchall()
            == times
        )
        after = store.conn.execute("SELECT sum(length(players) + length(env)) FROM matches")
        assert after.fetchone()[0] * 5 < size
        assert store.upgrade_matches() == 0
    finally:
        store.close()


def test_deleting_matches_of_a_version_1_run(tmp_path):
    rows = matches(4)
    store = RunStore(version_1_run(tmp_path, rows))
    try:
        store.delete_matches([rows[0].key])  # no match_parts to tidy
        assert [m.key for m in store.matches()] == [m.key for m in rows[1:]]
    finally:
        store.close()
