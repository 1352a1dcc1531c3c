from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import safetensors.numpy

from spwrap.errors import ArchiveError
from spwrap.policies.frozen import ARCH_KEY, make_arch
from spwrap.storage.archive import Archive, atomic_write
from spwrap.storage.store import RunStore

OBS = gym.spaces.Box(-1, 1, (3,), np.float32)
ACT = gym.spaces.Discrete(2)


def _weights(seed=0):
    rng = np.random.default_rng(seed)
    return {
        "hidden.0.weight": rng.normal(size=(4, 3)),
        "hidden.0.bias": np.zeros(4),
        "head.weight": rng.normal(size=(2, 4)),
        "head.bias": np.zeros(2),
    }


@pytest.fixture
def archive(tmp_path):
    store = RunStore(tmp_path / "run.db")
    yield Archive(tmp_path, store, cache_size=2)
    store.close()


def _add(archive, team="prey", seed=0):
    arch = make_arch(OBS, ACT, "categorical", 1, "tanh")
    return archive.register(archive.write(team, 0, 0, 100, _weights(seed), arch, {"win_rate": 0.5}))


def test_add_writes_safetensors_and_row(archive, tmp_path):
    v = _add(archive)
    assert v.id == "prey-p0-v0000" and v.path == "archive/prey/prey-p0-v0000.safetensors"
    row = archive.store.version(v.id)
    assert row is not None and row.sha256 == v.sha256 and row.metrics == {"win_rate": 0.5}
    tensors = safetensors.numpy.load_file(tmp_path / v.path)
    np.testing.assert_allclose(tensors["head.weight"], _weights()["head.weight"], rtol=1e-6)
    v2 = _add(archive, seed=1)
    assert v2.idx == 1 and [x.id for x in archive.versions("prey")] == [v.id, v2.id]
    # a reopened archive sees the same versions
    again = Archive(tmp_path, archive.store)
    assert [x.id for x in again.versions("prey")] == [v.id, v2.id]


def test_load_verifies_hash(archive, tmp_path):
    v = _add(archive)
    archive.load(v.id)
    path = tmp_path / v.path
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ArchiveError) as exc:
        archive.load(v.id)
    assert "hash mismatch" in str(exc.value) and str(path) in str(exc.value)


def test_missing_file_and_unknown_version(archive, tmp_path):
    v = _add(archive)
    (tmp_path / v.path).unlink()
    with pytest.raises(ArchiveError, match="cannot read"):
        archive.load(v.id)
    with pytest.raises(ArchiveError, match="no version"):
        archive.load("nope")


def test_policy_cache_is_bounded(archive):
    ids = [_add(archive, seed=i).id for i in range(4)]
    for vid in ids:
        archive.policy(vid)
    assert len(archive._cache) == 2 and list(archive._cache) == ids[2:]


def test_metadata_is_plain_json_not_pickle(archive, tmp_path):
    v = _add(archive)
    _, meta = archive.load(v.id)
    assert meta[ARCH_KEY].startswith("{")
    assert b"\x80\x04" not in (tmp_path / v.path).read_bytes()[:64]


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "x" / "f.bin"
    atomic_write(p, b"one")
    atomic_write(p, b"two")
    assert p.read_bytes() == b"two"
    assert [q.name for q in p.parent.iterdir()] == ["f.bin"]


def test_discard_after_removes_rows_and_files(archive, tmp_path):
    a, b = _add(archive), _add(archive, seed=1)
    gone = archive.discard_after({a.id})
    assert [g.id for g in gone] == [b.id]
    assert not (tmp_path / b.path).exists()
    assert [v.id for v in archive.store.versions()] == [a.id]
