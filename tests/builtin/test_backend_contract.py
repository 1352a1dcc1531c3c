"""The backend contract: a backend written here (pure numpy, no SB3) registered through
``spwrap_register_backends`` trains a run end to end and resumes bit for bit; it and the
built-in SB3 backends pass ``spwrap.testing.check_backend``; the trainer touches learners
only through the protocol."""

from __future__ import annotations

import hashlib
import json
import math
import re
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import safetensors.numpy
import yaml
from pydantic import Field

from spwrap import api
from spwrap.errors import ConfigError, RunStateError
from spwrap.params import PluginParams
from spwrap.plugins.backend import BackendSpec, LearnCallbacks, Learner
from spwrap.plugins.hookspecs import hookimpl
from spwrap.plugins.registry import build_registry
from spwrap.policies.frozen import make_arch
from spwrap.storage.archive import atomic_write
from spwrap.testing import check_backend

ROOT = Path(__file__).resolve().parents[2]


# --- a backend that is not SB3: random search over a linear policy -----------------------
class SearchParams(PluginParams):
    sigma: float = Field(0.2, gt=0, description="std of each weight perturbation")
    rollout: int = Field(8, ge=1, description="vectorised steps each candidate is scored on")


class SearchLearner:
    """Hill climbing on a linear policy: perturb, score the candidate on a short rollout,
    keep it if it scores at least as well as the current weights did."""

    algo = "search"

    def __init__(self, venv: Any, params: SearchParams, seed: int) -> None:
        self.venv, self.params = venv, params
        self.discrete = isinstance(venv.action_space, gym.spaces.Discrete)
        n_in = math.prod(venv.observation_space.shape)
        n_out = int(venv.action_space.n) if self.discrete else math.prod(venv.action_space.shape)
        self.w = np.zeros((n_out, n_in), np.float32)
        self.b = np.zeros(n_out, np.float32)
        self.score = -np.inf
        self.num_timesteps = 0
        self.rng = np.random.default_rng(seed)
        self._obs: np.ndarray | None = None
        self._metrics: dict[str, float] = {}

    def begin_phase(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._obs = None

    def _act(self, w: np.ndarray, b: np.ndarray, obs: np.ndarray) -> np.ndarray:
        out = obs.reshape(len(obs), -1) @ w.T + b
        if self.discrete:
            return out.argmax(axis=1)
        space = self.venv.action_space
        return np.clip(out.reshape(len(obs), *space.shape), space.low, space.high)

    def learn(self, steps: int, callbacks: LearnCallbacks | None = None) -> None:
        cb = callbacks or LearnCallbacks()
        if self._obs is None:
            self._obs = self.venv.reset()
        end = self.num_timesteps + steps
        while self.num_timesteps < end:
            cb.on_rollout_start()
            sigma = self.params.sigma
            w = self.w + self.rng.normal(0, sigma, self.w.shape).astype(np.float32)
            b = self.b + self.rng.normal(0, sigma, self.b.shape).astype(np.float32)
            total, n = 0.0, 0
            while n < self.params.rollout and self.num_timesteps < end:
                self._obs, rewards, dones, infos = self.venv.step(self._act(w, b, self._obs))
                self.num_timesteps += self.venv.num_envs
                total, n = total + float(np.mean(rewards)), n + 1
                cb.on_step(self.num_timesteps, dones, infos)
            if total / n >= self.score:
                self.w, self.b = w, b
            self.score = max(self.score, total / n) * 0.9 + 0.1 * (total / n)
            self._metrics = {"candidate_return": total / n, "score": float(self.score)}
        cb.on_learn_end(self.num_timesteps)

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        space = self.venv.action_space
        tensors = {"head.weight": self.w.copy(), "head.bias": self.b.copy()}
        if not self.discrete:
            tensors["log_std"] = np.full(space.shape, -5.0, np.float32)
        dist = "categorical" if self.discrete else "gaussian"
        arch = make_arch(self.venv.observation_space, space, dist, 0, "identity", algo=self.algo)
        return tensors, arch

    def save(self, path: str | Path, root: str | Path) -> dict[str, str]:
        path, root = Path(path), Path(root)
        doc = path.with_name(path.name.removesuffix(".safetensors") + ".json")
        blobs = {
            path: safetensors.numpy.save({"w": self.w, "b": self.b}),
            doc: json.dumps(
                {
                    "score": self.score if np.isfinite(self.score) else None,
                    "num_timesteps": self.num_timesteps,
                    "rng": self.rng.bit_generator.state,
                }
            ).encode(),
        }
        for f, data in blobs.items():
            atomic_write(f, data)
        return {
            f.relative_to(root).as_posix(): hashlib.sha256(d).hexdigest() for f, d in blobs.items()
        }

    def metrics(self) -> dict[str, float]:
        return dict(self._metrics)

    def set_tensorboard(self, folder: str | Path | None) -> None:
        pass  # nothing of its own to log

    def close(self) -> None:
        pass


def make_search(
    venv: Any, params: SearchParams, seed: int, team: str = "", steps_hint: int | None = None
) -> SearchLearner:
    return SearchLearner(venv, params, seed)


def load_search(
    path: str | Path,
    venv: Any,
    params: SearchParams,
    seed: int,
    team: str = "",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> SearchLearner:
    path = Path(path)
    files = {"state": path, "doc": path.with_name(path.name.removesuffix(".safetensors") + ".json")}
    by_name = {Path(k).name: v for k, v in (hashes or {}).items()}
    blobs = {}
    for role, f in files.items():
        data = f.read_bytes() if f.is_file() else b""
        if hashlib.sha256(data).hexdigest() != by_name.get(f.name):
            raise RunStateError(f"learner checkpoint {f.name} is missing or corrupt")
        blobs[role] = data
    learner = SearchLearner(venv, params, seed)
    state = safetensors.numpy.load(blobs["state"])
    doc = json.loads(blobs["doc"])
    learner.w, learner.b = state["w"], state["b"]
    learner.score = -np.inf if doc["score"] is None else doc["score"]
    learner.num_timesteps = doc["num_timesteps"]
    learner.rng.bit_generator.state = doc["rng"]
    return learner


SEARCH = BackendSpec("search", make_search, load_search, SearchParams, doc="random search")


class SearchPlugin:
    """What a third-party package's entry point module would hold."""

    @hookimpl
    def spwrap_register_backends(self) -> list[BackendSpec]:
        return [SEARCH]


@pytest.fixture(scope="module")
def with_search():
    return build_registry(extra_plugins=[SearchPlugin()])


# --- tests --------------------------------------------------------------------------------
def test_the_numpy_backend_is_a_learner_and_passes_check_backend():
    learner = make_search(_toy_venv(), SearchParams(), 0)
    assert isinstance(learner, Learner)
    check_backend(SEARCH, {"rollout": 4}, steps=64)


def _toy_venv():
    from spwrap.builtin.toy import ToyTag
    from spwrap.env.copies import FixedOpponents
    from spwrap.env.vec.selfplay import SelfPlayVecEnv
    from spwrap.policies.frozen import RandomOpponent

    teams = {"predator": ["predator_0"], "prey": ["prey_0"]}
    opp = FixedOpponents({"predator": RandomOpponent(ToyTag().action_space("predator_0"), 0)})
    return SelfPlayVecEnv([ToyTag] * 2, teams, "prey", opp)


def _facts(run_dir: Path) -> dict[str, list[Any]]:
    conn = sqlite3.connect(run_dir / "run.db")
    try:
        return {
            "versions": conn.execute("SELECT id, sha256 FROM versions ORDER BY id").fetchall(),
            "episodes": conn.execute(
                "SELECT round, team, opponents, winner, length, timesteps FROM episodes ORDER BY id"
            ).fetchall(),
            "picks": conn.execute("SELECT * FROM picks ORDER BY id").fetchall(),
        }
    finally:
        conn.close()


ARGS = ["env=toy", "teams.prey.algo=search", "steps_per_round=64", "algo.n_epochs=1", "seed=2"]


def test_a_backend_from_the_hook_trains_a_run_end_to_end_and_resumes_bit_for_bit(
    tmp_path, with_search
):
    whole = tmp_path / "whole"
    summary = api.run([*ARGS, "rounds=3", f"run_dir={whole}"], registry=with_search)
    assert summary["teams"]["prey"]["versions"] == 4  # version 0 + one per round
    facts = _facts(whole)
    prey = [sha for vid, sha in facts["versions"] if vid.startswith("prey")]
    assert len(set(prey)) == 4, "every round changed the searched weights"
    assert any(team == "prey" for _, team, *_ in facts["episodes"])
    config = yaml.safe_load((whole / "config.yaml").read_text())
    assert config["teams"]["prey"]["algo"]["name"] == "search"

    part = tmp_path / "part"
    api.run([*ARGS, "rounds=1", f"run_dir={part}"], registry=with_search)
    api.resume(part, ["rounds=3"], registry=with_search)
    assert _facts(part) == facts


def test_sb3_backends_pass_check_backend():
    registry = build_registry(autoload=False)
    check_backend(registry.backend("ppo"), {"n_epochs": 2, "batch_size": 32, "net_arch": [16]})
    check_backend(
        registry.backend("sac"),
        {"learning_starts": 8, "buffer_size": 500, "batch_size": 16, "net_arch": [16]},
    )


def test_builtin_backends_register_through_the_hook_like_any_plugin():
    registry = build_registry(autoload=False)
    entries = {e.name: e for e in registry.backends.entries()}
    assert {"ppo", "sac"} <= set(entries)
    assert entries["ppo"].package == "spwrap"
    assert registry.pm.get_plugin("spwrap.builtin.sb3.register") is not None
    assert registry.backend("sac").action_spaces == (gym.spaces.Box,)


TRAINER_FILES: Sequence[Path] = sorted((ROOT / "src/spwrap/training").glob("*.py"))


@pytest.mark.parametrize("path", TRAINER_FILES, ids=lambda p: p.name)
def test_the_trainer_uses_learners_only_through_the_protocol(path):
    text = path.read_text()
    for banned in (
        r"stable_baselines3",
        r"SB3Learner",
        r"builtin\.sb3",
        r"\.model\b",
        r"_last_obs",
        r"set_num_threads",  # a backend's threads are its spec's (BackendSpec.set_threads)
    ):
        assert not re.search(banned, text), f"{path.name} mentions {banned}"


def test_backends_module_is_light():
    import subprocess
    import sys

    code = "import sys, spwrap.plugins.backend; print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_a_private_plugin_on_workers_is_refused_before_anything_is_written(tmp_path, with_search):
    """Workers build the run from the installed packages' entry points: a backend
    registered only in the registry passed to api.run is unknown there, so executor=local
    with learners at once is one ConfigError up front; with one learner at a time (here,
    as executor=null) it trains."""
    run = tmp_path / "private"
    on_workers = [*ARGS, "rounds=1", "population_size=2", "executor=local", "max_parallel=2"]
    with pytest.raises(ConfigError, match=r"executor=local: .*entry points.*'search'") as err:
        api.run([*on_workers, f"run_dir={run}"], registry=with_search)
    assert "\n" not in str(err.value) and "executor=null" in str(err.value)
    assert not run.exists()
    here = [*ARGS, "rounds=1", "population_size=2", "executor=local", "max_parallel=1"]
    api.run([*here, f"run_dir={run}"], registry=with_search)
    assert (run / "run.db").is_file()


def test_eval_every_with_a_private_plugin_is_refused_before_anything_is_written(
    tmp_path, with_search
):
    run = tmp_path / "private_eval"
    with pytest.raises(ConfigError, match=r"^eval_every: .*entry points.*'search'") as err:
        api.run([*ARGS, "rounds=1", "eval_every=1", f"run_dir={run}"], registry=with_search)
    assert "leave eval_every out" in str(err.value) and not run.exists()


# --- what a backend needs of the run: part of its spec ------------------------------------
def test_a_backends_threads_and_memory_come_from_its_spec(tmp_path):
    """The trainer sets the threads of the backends its teams use (and puts them back), and
    the memory estimate counts what the spec says; SB3's defaults stay SB3's."""
    from dataclasses import replace

    from spwrap.builtin.sb3.register import PPO, sb3_buffer
    from spwrap.config import load_config
    from spwrap.plugins.backend import BufferNeed, no_buffer, torch_threads
    from spwrap.training.memory import estimate_memory

    calls: list[Any] = []

    def threads(n: int) -> Any:
        calls.append(n)
        return lambda: calls.append("restored")

    def memory(params: Any, shape: Any) -> BufferNeed:
        calls.append(shape)
        return BufferNeed("archive of candidates", 1000 * shape.slots, 5000, ("rollout",))

    spec = replace(SEARCH, set_threads=threads, memory_estimate=memory)

    class Plugin:
        @hookimpl
        def spwrap_register_backends(self) -> list[BackendSpec]:
            return [spec]

    registry = build_registry(extra_plugins=[Plugin()])
    args = ["env=toy", "algo=search", "n_envs=3", "threads=2"]
    cfg = load_config(args, registry=registry)
    est = estimate_memory(
        cfg,
        {"predator": (4,), "prey": (4,)},
        {"predator": (), "prey": ()},
        {"predator": 1, "prey": 1},
    )
    assert est.parts["prey archive of candidates"] == 3000
    assert est.keys["prey archive of candidates"] == ("algo.rollout",)
    assert est.allocation == 5000
    calls.clear()
    api.run(
        [*args, "rounds=1", "steps_per_round=24", f"run_dir={tmp_path / 'r'}"], registry=registry
    )
    assert calls[0] == 2 and calls[-1] == "restored" and calls.count(2) == 1
    assert SEARCH.set_threads is torch_threads and SEARCH.memory_estimate is no_buffer
    assert PPO.memory_estimate is sb3_buffer  # SB3's buffers are the SB3 backend's own


def test_check_backend_tells_safetensors_from_pickle_and_zip():
    import io
    import pickle
    import zipfile

    from spwrap.testing.backends import _pickle_or_zip

    for n in range(1, 200):  # some header lengths start with pickle's 0x80
        data = safetensors.numpy.save({"x" * n: np.zeros(1, np.float32)})
        assert not _pickle_or_zip(data)
    assert any(
        safetensors.numpy.save({"x" * n: np.zeros(1, np.float32)})[0] == 0x80 for n in range(1, 200)
    )
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("data.pkl", pickle.dumps({"a": 1}))
    assert _pickle_or_zip(pickle.dumps({"a": 1}, protocol=2)) and _pickle_or_zip(buf.getvalue())
