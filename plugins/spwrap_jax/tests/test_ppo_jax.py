"""ppo_jax through spwrap: light plugin, ppo's parameters, SB3's PPO replayed (GAE and the
whole update on the same data in the same order), the backend check, versions that act as
the learner does, truncation bootstrapping, checkpoints refused in one line, mixed runs on
toy (fast) and arena (slow) that resume bit for bit and evaluate."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from spwrap import api
from spwrap.builtin.sb3.register import PPOParams, make_ppo
from spwrap.builtin.toy import ToyTag
from spwrap.config import load_config
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import ConfigError, RunStateError
from spwrap.plugins.backend import LearnCallbacks
from spwrap.plugins.registry import build_registry
from spwrap.policies import FrozenPolicy, RandomOpponent
from spwrap.testing import check_backend, version_hashes
from spwrap.training.memory import estimate_memory
from spwrap_jax.plugin import PPO_JAX, PPOJaxParams

ROOT = Path(__file__).resolve().parents[3]
TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}
TINY = {"n_steps": 16, "batch_size": 8, "n_epochs": 2, "net_arch": [16]}


def toy_venv(continuous: bool, n: int = 2, seed: int = 0) -> SelfPlayVecEnv:
    space = ToyTag(continuous=continuous).action_space("predator_0")
    opponent = RandomOpponent(space, seed=seed)
    venv = SelfPlayVecEnv(
        [lambda: ToyTag(continuous=continuous)] * n,
        TEAMS,
        "prey",
        FixedOpponents({"predator": opponent}),
    )
    venv.seed(seed)
    return venv


def learner(continuous: bool, **params: Any) -> Any:
    p = PPOJaxParams(**(TINY | params))
    return PPO_JAX.make_learner(toy_venv(continuous), p, 0, team="prey", steps_hint=64)


# --- the plugin ----------------------------------------------------------------------------
def test_spwrap_and_plugin_discovery_never_import_jax():
    code = (
        "import sys, spwrap, spwrap_jax.plugin; from spwrap.plugins.registry import build_registry; "
        "r = build_registry(); assert r.backend('ppo_jax').name == 'ppo_jax'; "
        "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_parameters_are_ppos_names_and_defaults():
    ours, ppo = PPOJaxParams.model_fields, PPOParams.model_fields
    assert list(ours) == list(ppo)
    assert PPOJaxParams().model_dump() == PPOParams().model_dump()


def test_device_other_than_cpu_is_one_line(tmp_path):
    with pytest.raises(ConfigError) as exc:
        api.run(["env=toy", "algo=ppo_jax", "algo.device=cuda", f"run_dir={tmp_path}/r"])
    assert "\n" not in str(exc.value) and "device" in str(exc.value)
    assert not (tmp_path / "r").exists()


def test_memory_estimate_counts_the_rollout_and_its_copies():
    cfg = load_config(["env=toy", "algo=ppo_jax", "algo.n_steps=100", "n_envs=4"])
    shapes = ({"predator": (10,), "prey": (10,)}, {"predator": (2,), "prey": ()})
    est = estimate_memory(cfg, *shapes, {"predator": 1, "prey": 1})
    assert est.parts["predator rollout buffer"] == 4 * 100 * 4 * (10 + 2 + 6) * 4
    assert est.keys["prey rollout buffer"] == ("algo.n_steps", "n_envs")


def test_xla_threads_are_set_once_per_process(tmp_path):
    from spwrap_jax import xla
    from spwrap_jax.runtime import jnp

    jnp.zeros(1).block_until_ready()  # XLA started (with the default: one thread)

    flags = xla.xla_flags("--xla_dump_to=/x --xla_cpu_multi_thread_eigen=true", 1)
    assert flags.split() == [
        "--xla_dump_to=/x",
        "--xla_cpu_multi_thread_eigen=false",
        "intra_op_parallelism_threads=1",
    ]
    assert xla.xla_flags(flags, 2) == "--xla_dump_to=/x"
    xla.set_threads(1)()  # the setting it runs with: accepted, nothing to restore
    with pytest.raises(ConfigError, match=r"threads=2: .* 1 thread\(s\)"):
        xla.set_threads(2)
    with pytest.raises(ConfigError, match="in a new process") as exc:  # a run: no folder left
        api.run(["env=toy", "algo=ppo_jax", "threads=2", "rounds=1", f"run_dir={tmp_path}/r"])
    assert "\n" not in str(exc.value) and not (tmp_path / "r").exists()


# --- SB3's semantics: the same rollout through SB3's buffer and PPO.train -------------------
def _sb3_twin(ours: Any, venv: SelfPlayVecEnv) -> Any:
    """An SB3 PPO with ours' hyperparameters and weights (fresh Adam on both sides)."""
    p = ours.params
    sb3 = make_ppo(venv, PPOParams(**p.model_dump()), 0, steps_hint=64).model
    host = ours._host
    pol = sb3.policy
    nets = {"pi": pol.mlp_extractor.policy_net, "vf": pol.mlp_extractor.value_net}
    with th.no_grad():
        for name, seq in nets.items():
            layers = [m for m in seq if isinstance(m, th.nn.Linear)]
            for i, layer in enumerate(layers):
                layer.weight.copy_(th.from_numpy(host[f"{name}.{i}.weight"].T.copy()))
                layer.bias.copy_(th.from_numpy(host[f"{name}.{i}.bias"]))
        for head, name in ((pol.action_net, "pi"), (pol.value_net, "vf")):
            head.weight.copy_(th.from_numpy(host[f"{name}.head.weight"].T.copy()))
            head.bias.copy_(th.from_numpy(host[f"{name}.head.bias"]))
        if "log_std" in host:
            pol.log_std.copy_(th.from_numpy(host["log_std"]))
    return sb3


def _sb3_weights(sb3: Any, n_hidden: int) -> dict[str, np.ndarray]:
    pol = sb3.policy
    out = {}
    for name, seq in (("pi", pol.mlp_extractor.policy_net), ("vf", pol.mlp_extractor.value_net)):
        layers = [m for m in seq if isinstance(m, th.nn.Linear)]
        for i, layer in enumerate(layers):
            out[f"{name}.{i}.weight"] = layer.weight.detach().numpy().T
            out[f"{name}.{i}.bias"] = layer.bias.detach().numpy()
    out["pi.head.weight"] = pol.action_net.weight.detach().numpy().T
    out["pi.head.bias"] = pol.action_net.bias.detach().numpy()
    out["vf.head.weight"] = pol.value_net.weight.detach().numpy().T
    out["vf.head.bias"] = pol.value_net.bias.detach().numpy()
    if hasattr(pol, "log_std"):
        out["log_std"] = pol.log_std.detach().numpy()
    return out


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size:UserWarning")
# One case in the default suite, the other three in the slow one (CI runs both).
@pytest.mark.parametrize(
    "continuous, batch_size",
    [
        pytest.param(True, 8, id="even-box"),
        pytest.param(False, 8, id="even-discrete", marks=pytest.mark.slow),
        pytest.param(True, 12, id="last-batch-smaller-box", marks=pytest.mark.slow),
        pytest.param(False, 12, id="last-batch-smaller-discrete", marks=pytest.mark.slow),
    ],
)
def test_gae_and_update_replay_sb3s_ppo_train(continuous, batch_size):
    from spwrap_jax import ppo

    ours = learner(continuous, batch_size=batch_size, ent_coef=0.01)
    ours.begin_phase(3)
    ours._reset()
    rollout = ours._collect(LearnCallbacks())
    assert rollout.episode_starts[1:].any(), "the rollout should cross an episode's end"
    sb3 = _sb3_twin(ours, toy_venv(continuous))
    buf = sb3.rollout_buffer
    buf.reset()
    for t in range(ours.cfg.n_steps):
        action = rollout.actions[t].reshape(len(rollout.actions[t]), -1)
        buf.add(
            rollout.obs[t],
            action,
            rollout.rewards[t],
            rollout.episode_starts[t],
            th.from_numpy(rollout.values[t]),
            th.from_numpy(rollout.log_probs[t]),
        )
    buf.compute_returns_and_advantage(th.from_numpy(rollout.last_values), rollout.last_dones)
    adv, ret = ppo.gae(rollout, ours.cfg.gamma, ours.cfg.gae_lambda)
    np.testing.assert_allclose(np.asarray(adv), buf.advantages, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), buf.returns, rtol=1e-5, atol=1e-6)

    total = ours.cfg.n_steps * ours.n_envs
    np.random.seed(11)  # SB3's RolloutBuffer.get draws one permutation per epoch
    perms = np.stack([np.random.permutation(total) for _ in range(ours.cfg.n_epochs)])
    np.random.seed(11)
    sb3.train()
    update = ppo.make_ordered_update(ours.cfg)
    params, _, stats = update(ours.params_tree, ours.opt_state, perms.astype(np.int32), rollout)
    want = _sb3_weights(sb3, ours.n_hidden)
    assert sorted(want) == sorted(params)
    for k, v in want.items():
        np.testing.assert_allclose(np.asarray(params[k]), v, atol=2e-6, err_msg=k)
        assert not np.allclose(v, ours._host[k]) or k.endswith("bias"), f"{k} did not move"
    logged = sb3.logger.name_to_value
    for k in ("value_loss", "policy_gradient_loss", "entropy_loss", "clip_fraction"):
        np.testing.assert_allclose(float(stats[k]), logged[f"train/{k}"], rtol=1e-4, atol=1e-6)


def test_truncated_episodes_bootstrap_from_their_terminal_value():
    ours = learner(True, n_steps=64, batch_size=16)
    ours.begin_phase(0)
    ours._reset()
    venv = ours.venv
    steps: list[tuple[np.ndarray, list[dict[str, Any]]]] = []
    step = venv.step

    def record(actions):
        obs, rewards, dones, infos = step(actions)
        steps.append((rewards.copy(), [dict(i) for i in infos]))
        return obs, rewards, dones, infos

    venv.step = record  # type: ignore[method-assign]
    rollout = ours._collect(LearnCallbacks())
    cut = 0
    for t, (rewards, infos) in enumerate(steps):
        for i, info in enumerate(infos):
            want = rewards[i]
            if info.get("TimeLimit.truncated") and "terminal_observation" in info:
                final = np.asarray(info["terminal_observation"], np.float32)[None]
                want = want + ours.cfg.gamma * ours._value_np(final)[0]
                cut += 1
            np.testing.assert_allclose(rollout.rewards[t, i], want, rtol=1e-6)
    assert cut, "some of 2 x 64 steps of toy's 20-cycle episodes should reach the time limit"


# --- the backend check, versions --------------------------------------------------------
def test_ppo_jax_passes_check_backend():
    check_backend(PPO_JAX, TINY)


@pytest.mark.slow
def test_ppo_jax_passes_check_backend_with_normalisation():
    check_backend(PPO_JAX, TINY | {"normalize_obs": True, "normalize_reward": True})


@pytest.mark.parametrize(
    "continuous, normalize_obs",
    [
        pytest.param(True, False, id="raw-box"),
        pytest.param(False, True, id="obs_norm-discrete"),
        pytest.param(False, False, id="raw-discrete", marks=pytest.mark.slow),
        pytest.param(True, True, id="obs_norm-box", marks=pytest.mark.slow),
    ],
)
def test_exported_version_acts_as_the_learners_deterministic_policy(continuous, normalize_obs):
    ours = learner(continuous, normalize_obs=normalize_obs)
    ours.begin_phase(0)
    ours.learn(64)
    policy = FrozenPolicy(*ours.export())
    obs = np.random.default_rng(1).uniform(-3, 3, (500, *ours.obs_shape)).astype(np.float32)
    ours_actions = ours.predict(obs)
    frozen_actions = policy.act(obs, deterministic=True)
    if continuous:
        np.testing.assert_allclose(frozen_actions, ours_actions, atol=1e-5)
        rows = ours._observe_frozen(obs)
        mean_np, _ = ours._forward_np(rows)
        np.testing.assert_allclose(policy.forward(obs), mean_np, atol=1e-5)
    else:
        assert (frozen_actions == ours_actions).all()
    assert policy.arch["algo"] == "ppo_jax" and policy.arch.get("obs_norm", False) == normalize_obs


def _save(ours: Any, tmp_path: Path) -> tuple[Path, dict[str, str]]:
    path = tmp_path / "learners" / "prey-p0-s00001.safetensors"
    return path, ours.save(path, tmp_path)


def test_a_checkpoint_of_another_config_or_tampered_is_refused_in_one_line(tmp_path):
    from spwrap_jax import learner as L

    ours = learner(False)
    ours.begin_phase(0)
    ours.learn(32)
    path, hashes = _save(ours, tmp_path)
    venv = toy_venv(False)

    def load(params: PPOJaxParams, h: dict[str, str]) -> Any:
        return L.load_learner(path, venv, params, 0, 64, h)

    back = load(ours.params, hashes)
    assert back.num_timesteps == ours.num_timesteps and back.n_updates == ours.n_updates
    cases = [
        (ours.params.model_copy(update={"n_steps": 32}), hashes, "sizes"),
        (ours.params.model_copy(update={"net_arch": [8]}), hashes, "params.pi.0.weight"),
        (ours.params.model_copy(update={"normalize_obs": True}), hashes, "normalize"),
        (ours.params, {}, "no recorded sha256"),
        (ours.params, {k: "0" * 64 for k in hashes}, "sha256 mismatch"),
    ]
    for params, h, fragment in cases:
        with pytest.raises(RunStateError) as exc:
            load(params, h)
        assert "\n" not in str(exc.value) and fragment in str(exc.value), str(exc.value)
    doc = path.with_suffix(".json")
    data = json.loads(doc.read_text())
    data["counters"]["num_timesteps"] = -1
    doc.write_text(json.dumps(data))
    import hashlib

    h = dict(hashes)
    h["learners/prey-p0-s00001.json"] = hashlib.sha256(doc.read_bytes()).hexdigest()
    with pytest.raises(RunStateError, match="not a valid ppo_jax learner document"):
        load(ours.params, h)
    state = path.read_bytes()  # safetensors: its header's length, then the JSON header
    assert state[8:9] == b"{" and json.loads(state[8 : 8 + int.from_bytes(state[:8], "little")])


# --- runs -----------------------------------------------------------------------------------
class _CrashAfter:
    """A reporter that stops the run after ``n`` committed phases (as a kill would)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, steps: int, description: str) -> None:
        pass

    def stop(self) -> None:
        pass

    def phase_done(self, metrics: Any) -> None:
        self.n -= 1
        if self.n == 0:
            raise KeyboardInterrupt


MIXED = [
    "teams.predator.algo=ppo_jax",
    "teams.predator.algo.n_epochs=2",
    "teams.prey.algo=ppo",
    "teams.prey.algo.n_epochs=2",
]


# Box actions in the slow suite (CI runs it): the default suite keeps the discrete case.
@pytest.mark.parametrize(
    "continuous",
    [False, pytest.param(True, marks=pytest.mark.slow)],
    ids=["discrete", "box"],
)
def test_mixed_toy_run_resumes_bit_for_bit_and_evaluates(tmp_path, continuous):
    base = ["env=toy", f"env.continuous={str(continuous).lower()}", "steps_per_round=64", "seed=2"]
    base += MIXED
    whole = tmp_path / "whole"
    summary = api.run([*base, "rounds=3", f"run_dir={whole}"])
    assert summary["teams"]["predator"]["versions"] == summary["teams"]["prey"]["versions"] == 4
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        api.run([*base, "rounds=3", f"run_dir={part}"], reporter=_CrashAfter(3))
    api.resume(part)
    assert version_hashes(part) == version_hashes(whole)
    assert len({h for _, h in version_hashes(whole)}) == len(
        version_hashes(whole)
    )  # all trained apart
    result = api.tournament(whole, ["every=1", "episodes=1"])
    (matrix,) = result.matrices
    assert matrix.perf.shape == (4, 4)
    models = api.export(whole, ["team=predator"])
    import onnxruntime as ort

    from spwrap.evaluation.engine import EvalRun

    with EvalRun(whole) as r:
        pol = r.archive.policy(models[0].version)
    assert pol.arch["algo"] == "ppo_jax"
    sess = ort.InferenceSession(str(models[0].path), providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(0).uniform(0, 1, (16, *pol.obs_shape)).astype(np.float32)
    name = sess.get_inputs()[0].name
    got = sess.run(None, {name: obs})[0]
    want = pol.act(obs, deterministic=True)
    if continuous:
        np.testing.assert_allclose(got.reshape(want.shape), want, atol=1e-5)
    else:
        assert (got.reshape(-1) == want).all()


@pytest.mark.slow
def test_arena_mixed_run_trains_resumes_and_plays_the_gauntlet(tmp_path):
    registry = build_registry()
    base = [
        "env=arena",
        "env.max_cycles=100",
        "n_envs=4",
        "steps_per_round=512",
        "seed=0",
        *MIXED,
    ]
    whole = tmp_path / "whole"
    summary = api.run([*base, "rounds=2", f"run_dir={whole}"], registry=registry)
    assert summary["episodes"] > 0
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        api.run([*base, "rounds=2", f"run_dir={part}"], reporter=_CrashAfter(2), registry=registry)
    api.resume(part, registry=registry)
    assert version_hashes(part) == version_hashes(whole)
    result = api.tournament(whole, ["every=1", "episodes=1"], registry=registry)
    assert result.matrices[0].perf.shape == (3, 3)
    gauntlet = api.gauntlet(whole, ["episodes=2"], registry=registry)
    assert gauntlet is not None


PACKS = {
    "toy": ["env.continuous=true"],
    "arena": ["env.max_cycles=50"],
    "drones": ["env.max_cycles=50"],
    "mpe_tag": ["env.max_cycles=50"],
    "pettingzoo": [
        "env.module=mpe2.simple_tag_v4",
        "env.kwargs.max_cycles=50",
        "env.kwargs.num_adversaries=1",
        "teams.predator=adversary_*",
        "teams.prey=agent_*",
    ],
}


@pytest.mark.slow
@pytest.mark.parametrize("pack", list(PACKS))
def test_every_pack_trains_with_ppo_jax(tmp_path, pack):
    args = ["algo=ppo_jax", "algo.n_epochs=1", "rounds=1", "steps_per_round=128", "n_envs=2"]
    summary = api.run([f"env={pack}", *PACKS[pack], *args, f"run_dir={tmp_path / 'r'}"])
    assert all(t["versions"] == 2 for t in summary["teams"].values())
    assert all(algo == "ppo_jax" for algo in _version_algos(tmp_path / "r"))


def _version_algos(run_dir: Path) -> list[str]:
    from spwrap.evaluation.engine import EvalRun

    with EvalRun(run_dir) as r:
        return [r.archive.policy(vid).arch["algo"] for vid, _ in version_hashes(run_dir)]


@pytest.mark.slow
def test_a_population_on_worker_processes_learns_the_bits_of_one_process(tmp_path):
    """Each worker sets XLA's threads from the run before it imports JAX: the same bits."""
    base = ["env=toy", "algo=ppo_jax", "algo.n_epochs=1", "rounds=2", "steps_per_round=64"]
    base += ["population_size=2", "seed=0"]
    api.run([*base, "executor=null", f"run_dir={tmp_path / 'here'}"])
    api.run([*base, "executor=local", "max_parallel=2", f"run_dir={tmp_path / 'workers'}"])
    assert version_hashes(tmp_path / "workers") == version_hashes(tmp_path / "here")


@pytest.mark.slow
def test_cli_run_with_ppo_jax_everywhere(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "spwrap.cli",
            "run",
            "-q",
            "env=toy",
            "algo=ppo_jax",
            "rounds=1",
            "steps_per_round=64",
            f"run_dir={tmp_path / 'r'}",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    assert len(version_hashes(tmp_path / "r")) == 4


@pytest.mark.slow
def test_bench_learner_runs_at_a_tiny_size():
    out = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "bench_learner.py"), "--tiny"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    for word in ("update", "end to end", "compile"):
        assert word in out.stdout, out.stdout


def test_gym_spaces_other_than_box_observations_are_refused():
    class DictObs:
        num_envs = 1
        observation_space = gym.spaces.Dict({"x": gym.spaces.Box(0, 1, (2,))})
        action_space = gym.spaces.Discrete(2)

    with pytest.raises(ConfigError, match="needs Box observations"):
        PPO_JAX.make_learner(DictObs(), PPOJaxParams(), 0)


def test_parity_sweep_file_plans_both_backends_on_both_packs(tmp_path):
    from spwrap.sweep.plan import plan_sweep

    plan = plan_sweep(
        [f"sweep_dir={tmp_path / 'sw'}"], ROOT / "examples" / "ppo_jax" / "parity.yaml"
    )
    names = [c.name for c in plan.cells]
    assert len(names) == 12 and not (tmp_path / "sw").exists()
    for env in ("mpe_tag", "arena"):
        for algo in ("ppo", "ppo_jax"):
            assert sum(n.startswith(f"env-{env}_algo-{algo}_seed-") for n in names) == 3
