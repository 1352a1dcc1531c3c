"""Learner checkpoints without pickle: exact roundtrips, and crafted files that must not run."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import re
import shutil
import sqlite3
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from spwrap import api
from spwrap.builtin.sb3.register import (
    PPOParams,
    SACParams,
    load_ppo,
    load_sac,
    make_ppo,
    make_sac,
)
from spwrap.builtin.toy import ToyTag
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import RunStateError
from spwrap.policies.frozen import RandomOpponent

ROOT = Path(__file__).resolve().parents[3]
TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}
SAC_PARAMS = SACParams(learning_starts=8, buffer_size=500, batch_size=16, net_arch=[32, 32])


def _venv(continuous: bool) -> SelfPlayVecEnv:
    env = ToyTag(continuous=continuous)
    opp = FixedOpponents({"predator": RandomOpponent(env.action_space("predator_0"), 0)})
    return SelfPlayVecEnv([lambda: ToyTag(continuous=continuous)] * 2, TEAMS, "prey", opp)


def _continue(learner, venv, steps: int = 64) -> None:
    """Train on a fresh venv from fixed seeds (what each phase of the trainer does)."""
    learner.model.set_env(venv)
    learner.begin_phase(7)
    venv.seed(7)
    learner.learn(steps)


def _assert_same_state(a, b) -> None:
    ta, da = a.state()
    tb, db = b.state()
    ta.pop("rng.torch"), tb.pop("rng.torch")
    assert sorted(ta) == sorted(tb)
    for k in ta:
        assert ta[k].dtype == tb[k].dtype and th.equal(ta[k], tb[k]), k
    assert da == db


CASES = [
    pytest.param("ppo", False, id="ppo-discrete"),
    pytest.param("ppo", True, id="ppo-box"),
    pytest.param("sac", True, id="sac", marks=pytest.mark.slow),  # SAC's 1e6 buffer
]


@pytest.mark.parametrize("algo, continuous", CASES)
def test_save_load_roundtrip_is_exact(tmp_path, algo, continuous):
    make, load, params = (
        (make_ppo, load_ppo, PPOParams(n_epochs=1))
        if algo == "ppo"
        else (make_sac, load_sac, SAC_PARAMS)
    )
    learner = make(_venv(continuous), params, seed=0, steps_hint=64)
    learner.learn(64)
    path = tmp_path / "learners" / "prey-p0-s00001.safetensors"
    hashes = learner.save(path, root=tmp_path)
    names = {"learners/prey-p0-s00001.safetensors", "learners/prey-p0-s00001.json"}
    if algo == "sac":
        names.add("learners/prey-p0-s00001.buffer.safetensors")
    assert set(hashes) == names
    for rel, digest in hashes.items():
        assert hashlib.sha256((tmp_path / rel).read_bytes()).hexdigest() == digest
    assert not [p for p in (tmp_path / "learners").iterdir() if p.name.startswith(".")]
    doc = json.loads((tmp_path / "learners" / "prey-p0-s00001.json").read_text())
    assert doc["format"] == "spwrap.learner/1" and doc["counters"]["num_timesteps"] == 64

    loaded = load(path, _venv(continuous), params, 0, team="prey", steps_hint=64, hashes=hashes)
    assert loaded.num_timesteps == learner.num_timesteps == 64
    assert loaded.model._n_updates == learner.model._n_updates > 0
    if algo == "ppo":
        assert loaded.model.n_steps == learner.model.n_steps == 32  # shrunk alike
    _assert_same_state(learner, loaded)  # weights, every optimizer moment and step, counters
    if algo == "sac":
        assert th.equal(loaded.model.log_ent_coef, learner.model.log_ent_coef)
        for f in ("observations", "actions", "rewards", "dones"):
            n = learner.model.replay_buffer.pos
            np.testing.assert_array_equal(
                getattr(loaded.model.replay_buffer, f)[:n],
                getattr(learner.model.replay_buffer, f)[:n],
            )
        assert loaded.model.replay_buffer.pos == learner.model.replay_buffer.pos
    obs = np.random.default_rng(1).random(
        (16, *loaded.model.observation_space.shape), dtype=np.float32
    )
    np.testing.assert_array_equal(
        loaded.model.predict(obs, deterministic=True)[0],
        learner.model.predict(obs, deterministic=True)[0],
    )
    # and both train on identically, bit for bit
    _continue(learner, _venv(continuous))
    _continue(loaded, _venv(continuous))
    _assert_same_state(learner, loaded)


def test_load_checks_every_file(tmp_path):
    learner = make_sac(_venv(True), SAC_PARAMS, seed=0)
    learner.learn(32)
    path = tmp_path / "learners" / "prey-p0-s00001.safetensors"
    hashes = learner.save(path, root=tmp_path)

    def load(h=hashes):
        with pytest.raises(RunStateError) as e:
            load_sac(path, _venv(True), SAC_PARAMS, 0, hashes=h)
        assert "\n" not in str(e.value)
        return str(e.value)

    buf = tmp_path / "learners" / "prey-p0-s00001.buffer.safetensors"
    data = buf.read_bytes()
    buf.write_bytes(data[: len(data) // 2])  # truncated
    assert "learners/prey-p0-s00001.buffer.safetensors is corrupt (sha256 mismatch)" in load()
    truncated = {**hashes, buf.relative_to(tmp_path).as_posix(): _sha(buf)}
    assert "is not a valid safetensors file" in load(truncated)
    buf.unlink()
    assert "learners/prey-p0-s00001.buffer.safetensors is missing" in load()
    assert "no recorded sha256" in load(None)
    # a checkpoint of another architecture: every hash right, the shapes wrong
    other = make_sac(
        _venv(True), SACParams(learning_starts=8, buffer_size=500, net_arch=[8]), seed=0
    )
    hashes = other.save(path, root=tmp_path)
    assert "does not fit" in load(hashes) and "policy.actor.latent_pi.0.weight" in load(hashes)


# --- crafted run directories --------------------------------------------------------------
TINY = ["env=toy", "rounds=1", "steps_per_round=64", "seed=0"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    api.run([*TINY, "algo.n_epochs=1", f"run_dir={base}/ppo"])
    api.run(
        [
            *TINY,
            "algo=sac",
            "env.continuous=true",
            "algo.learning_starts=16",
            "algo.buffer_size=500",
            "algo.batch_size=16",
            "algo.net_arch=[32,32]",
            f"run_dir={base}/sac",
        ]
    )
    return base


def _copy(runs: Path, algo: str, dest: Path) -> Path:
    run = dest / algo
    shutil.copytree(runs / algo, run, ignore=shutil.ignore_patterns("run.lock"))
    return run


def _state(run: Path) -> dict:
    conn = sqlite3.connect(run / "run.db")
    try:
        return json.loads(
            conn.execute("SELECT state FROM phases ORDER BY seq DESC LIMIT 1").fetchone()[0]
        )
    finally:
        conn.close()


def _set_state(run: Path, state: dict) -> None:
    """Edit the last phase's state as a crafted run.db would."""
    conn = sqlite3.connect(run / "run.db")
    try:
        seq = conn.execute("SELECT max(seq) FROM phases").fetchone()[0]
        conn.execute("UPDATE phases SET state = ? WHERE seq = ?", (json.dumps(state), seq))
        conn.commit()
    finally:
        conn.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rehash(run: Path) -> None:
    """A crafted run.db whose hashes match the crafted files."""
    state = _state(run)
    for files in state["learner_files"].values():
        for rel in files:
            if (run / rel).exists():
                files[rel] = _sha(run / rel)
    _set_state(run, state)


class Evil:
    """Unpickling this creates the marker file (as ``os.system`` would run a command)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _payload(marker: Path) -> bytes:
    return pickle.dumps(Evil(marker))


def _sb3_zip(marker: Path) -> bytes:
    """An SB3-style checkpoint zip whose ``data`` holds a ``:serialized:`` pickle."""
    data = {
        "policy_class": {
            ":type:": "<class 'abc.ABCMeta'>",
            ":serialized:": base64.b64encode(_payload(marker)).decode(),
        },
        "lr_schedule": {
            ":type:": "<class 'function'>",
            ":serialized:": base64.b64encode(_payload(marker)).decode(),
        },
    }
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("data", json.dumps(data))
        z.writestr("_stable_baselines3_version", "2.9.2")
        z.writestr("policy.pth", _payload(marker))
    return out.getvalue()


def _refused(run: Path, marker: Path, *expected: str) -> str:
    with pytest.raises(RunStateError) as e:
        api.resume(run)
    msg = str(e.value)
    assert "\n" not in msg and all(x in msg for x in expected), msg
    assert not marker.exists()
    return msg


def test_the_payload_would_run_if_unpickled(tmp_path):
    """The crafted files below are live: unpickling them creates the marker."""
    marker = tmp_path / "pwned"
    pickle.loads(_payload(marker))
    assert marker.exists()


@pytest.mark.parametrize("rehash", [False, True], ids=["same-db", "crafted-db"])
def test_crafted_json_is_refused(runs, tmp_path, rehash):
    run, marker = _copy(runs, "ppo", tmp_path), tmp_path / "pwned"
    rel = _state(run)["learners"]["predator-p0"]
    doc_path = run / rel.replace(".safetensors", ".json")
    doc = json.loads(doc_path.read_text())
    doc["counters"]["num_timesteps"] = {"py/reduce": [{"py/function": "os.system"}, ["touch x"]]}
    doc["lr_schedule"] = {":serialized:": base64.b64encode(_payload(marker)).decode()}
    doc_path.write_text(json.dumps(doc))
    if rehash:
        _rehash(run)
        msg = _refused(
            run, marker, doc_path.relative_to(run).as_posix(), "not a valid spwrap learner document"
        )
        assert "lr_schedule" in msg
        # one key at a time: a payload where a number belongs
        del doc["lr_schedule"]
        doc_path.write_text(json.dumps(doc))
        _rehash(run)
        _refused(run, marker, "counter num_timesteps")
    else:
        _refused(run, marker, doc_path.relative_to(run).as_posix(), "sha256 mismatch")


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("rehash", [False, True], ids=["same-db", "crafted-db"])
def test_pickle_in_place_of_the_safetensors_is_refused(runs, tmp_path, algo, rehash):
    run, marker = _copy(runs, algo, tmp_path), tmp_path / "pwned"
    rel = _state(run)["learners"]["predator-p0"]
    (run / rel).write_bytes(_payload(marker))
    if algo == "sac":  # the replay buffer too
        (run / rel.replace(".safetensors", ".buffer.safetensors")).write_bytes(_payload(marker))
    if rehash:
        _rehash(run)
    _refused(run, marker, rel, "not a valid safetensors file" if rehash else "sha256 mismatch")


def test_sb3_zip_in_place_of_the_checkpoint_is_refused(runs, tmp_path):
    run, marker = _copy(runs, "ppo", tmp_path), tmp_path / "pwned"
    rel = _state(run)["learners"]["predator-p0"]
    (run / rel).write_bytes(_sb3_zip(marker))
    _refused(run, marker, rel, "sha256 mismatch")
    _rehash(run)
    _refused(run, marker, rel, "not a valid safetensors file")


def test_a_run_of_the_old_zip_format_is_refused(runs, tmp_path):
    run, marker = _copy(runs, "ppo", tmp_path), tmp_path / "pwned"
    state = _state(run)
    for name in state["learners"]:
        zrel = f"learners/{name}-s00009.zip"
        (run / zrel).write_bytes(_sb3_zip(marker))
        state["learners"][name] = zrel
    del state["learner_files"]
    _set_state(run, state)
    _refused(run, marker, "learners/predator-p0-s00009.zip", "made by an older spwrap")


def test_resume_of_an_untouched_copy_works(runs, tmp_path):
    """The copies above fail only because of what the tests did to them."""
    run = _copy(runs, "sac", tmp_path)
    api.resume(run)  # loads every learner; nothing left to train
    assert len(_state(run)["learner_files"]["prey-p0"]) == 3


# --- the guard ----------------------------------------------------------------------------
FORBIDDEN = [
    r"^\s*(import|from)\s+(cloud)?pickle\b",
    r"\b(cloud)?pickle\.loads?\(",
    r"\b(PPO|SAC|A2C|DQN|TD3|DDPG|BaseAlgorithm)\.load\(",
    r"\bload_from_zip_file\b",
    r"allow_pickle\s*=\s*True",
    r"\bdill\b",
    r"\bjoblib\.load\(",
    r"\bshelve\b",
    r"\bmarshal\.loads?\(",
    r"yaml\.unsafe_load\(",
    r"yaml\.(Unsafe|Full)?Loader\b",
    r"\bnp\.load\((?![^)]*allow_pickle\s*=\s*False)",
]
TORCH_LOAD = re.compile(r"\b(torch|th)\.load\(")
YAML_LOAD = re.compile(r"\byaml\.load\((?:.*Loader\s*=\s*(\w+))?")


def _safe_yaml_loader(path: Path, name: str | None) -> bool:
    """``yaml.load(..., Loader=name)`` is safe when ``name`` is a SafeLoader (subclass)."""
    import importlib

    import yaml

    if name is None:
        return False
    parts = path.with_suffix("").parts
    module = importlib.import_module(".".join(parts[parts.index("src") + 1 :]))
    loader = getattr(module, name, None) or getattr(yaml, name, None)
    return isinstance(loader, type) and issubclass(loader, yaml.SafeLoader)


def test_no_code_path_can_unpickle():
    files = [
        p
        for d in ("src", "plugins")
        for p in (ROOT / d).rglob("*.py")
        if "tests" not in p.relative_to(ROOT).parts
    ]
    assert any(p.parts[-2:] == ("sb3", "learner.py") for p in files)
    hits = []
    for p in files:
        for n, line in enumerate(p.read_text().splitlines(), 1):
            yaml_load = YAML_LOAD.search(line)
            if (
                any(re.search(rx, line) for rx in FORBIDDEN)
                or (TORCH_LOAD.search(line) and "weights_only=True" not in line)
                or (yaml_load and not _safe_yaml_loader(p, yaml_load.group(1)))
            ):
                hits.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)
