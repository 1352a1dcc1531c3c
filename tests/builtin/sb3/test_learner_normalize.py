"""A learner under ``algo.normalize_obs``/``normalize_reward``: its versions carry the
statistics, the frozen policy and the ONNX export apply them, and its checkpoint keeps the
VecNormalize state so that resume is bit-exact."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import safetensors.numpy
import torch as th
from stable_baselines3.common.vec_env import VecNormalize

from spwrap.builtin.sb3.register import PPOParams, SACParams, load_ppo, load_sac, make_ppo, make_sac
from spwrap.builtin.toy import ToyTag
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import ArchiveError, RunStateError
from spwrap.policies.frozen import FrozenPolicy, RandomOpponent
from spwrap.storage.archive import Archive
from spwrap.storage.store import RunStore

TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}
SAC_PARAMS = dict(learning_starts=8, buffer_size=500, batch_size=16, net_arch=[32, 32])


OPPONENTS: dict[int, RandomOpponent] = {}


def _venv(continuous: bool) -> SelfPlayVecEnv:
    env = ToyTag(continuous=continuous)
    bot = RandomOpponent(env.action_space("predator_0"), 0)
    venv = SelfPlayVecEnv(
        [lambda: ToyTag(continuous=continuous)] * 2,
        TEAMS,
        "prey",
        FixedOpponents({"predator": bot}),
    )
    OPPONENTS[id(venv)] = bot
    return venv


def _learner(algo: str, continuous: bool, venv: SelfPlayVecEnv, **norm: bool):
    if algo == "ppo":
        return make_ppo(venv, PPOParams(n_epochs=1, **norm), seed=0, steps_hint=64)
    return make_sac(venv, SACParams(**SAC_PARAMS, **norm), seed=0)


CASES = [("ppo", False), ("ppo", True), ("sac", True)]


@pytest.mark.parametrize(
    "algo, continuous",
    [*CASES[:2], pytest.param(*CASES[2], marks=pytest.mark.slow)],
    ids=["ppo-discrete", "ppo-box", "sac"],
)
def test_frozen_policy_acts_as_sb3_on_normalised_observations(algo, continuous):
    venv = _venv(continuous)
    learner = _learner(algo, continuous, venv, normalize_obs=True)
    learner.learn(64)
    vn = learner.vecnormalize
    assert isinstance(vn, VecNormalize) and vn.obs_rms.count > 64  # it saw the rollout
    tensors, arch = learner.export()
    assert arch["obs_norm"] is True
    np.testing.assert_array_equal(tensors["obs_rms.mean"], vn.obs_rms.mean)
    np.testing.assert_array_equal(tensors["obs_rms.var"], vn.obs_rms.var)
    frozen = FrozenPolicy(tensors, arch, seed=0)
    obs = np.random.default_rng(1).normal(2.0, 3.0, (64, *venv.observation_space.shape))
    obs = obs.astype(np.float32)
    expected, _ = learner.model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(frozen.act(obs, deterministic=True), expected, atol=1e-6)
    # on raw observations the network would act otherwise: the statistics matter here
    raw, _ = learner.model.predict(obs, deterministic=True)
    assert not np.allclose(raw, expected, atol=1e-3)
    venv.close()


def test_the_archived_version_keeps_its_statistics(tmp_path):
    """Through the archive: weights float32, the statistics kept float64, so the version
    still acts within 1e-6 of SB3's policy on VecNormalize's observations."""
    venv = _venv(True)
    learner = _learner("ppo", True, venv, normalize_obs=True)
    learner.learn(64)
    tensors, arch = learner.export()
    archive = Archive(tmp_path, RunStore(tmp_path / "run.db"))
    info = archive.register(archive.write("prey", 0, 0, 64, tensors, arch))
    stored = safetensors.numpy.load_file(str(tmp_path / info.path))
    assert stored["obs_rms.mean"].dtype == np.float64
    assert all(v.dtype == np.float32 for k, v in stored.items() if not k.startswith("obs_rms."))
    frozen = archive.policy(info.id)
    obs = np.random.default_rng(3).normal(0.0, 2.0, (64, 3)).astype(np.float32)
    expected, _ = learner.model.predict(learner.vecnormalize.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(frozen.act(obs, deterministic=True), expected, atol=1e-6)
    venv.close()


def test_without_normalisation_nothing_changes():
    venv = _venv(False)
    learner = _learner("ppo", False, venv)
    assert learner.vecnormalize is None
    tensors, arch = learner.export()
    assert "obs_norm" not in arch and not any(k.startswith("obs_rms.") for k in tensors)
    assert not any(k.startswith("norm.") for k in learner.state()[0])
    venv.close()


def test_reward_normalisation_only_exports_no_statistics():
    venv = _venv(False)
    learner = _learner("ppo", False, venv, normalize_reward=True)
    learner.learn(64)
    assert learner.vecnormalize is not None and learner.vecnormalize.ret_rms.count > 1
    tensors, arch = learner.export()
    assert "obs_norm" not in arch and "obs_rms.mean" not in tensors
    venv.close()


def test_a_frozen_policy_refuses_inconsistent_statistics():
    venv = _venv(False)
    learner = _learner("ppo", False, venv, normalize_obs=True)
    tensors, arch = learner.export()
    venv.close()
    missing = {k: v for k, v in tensors.items() if not k.startswith("obs_rms.")}
    with pytest.raises(ArchiveError, match="obs_norm but the file has no obs_rms"):
        FrozenPolicy(missing, arch)
    with pytest.raises(ArchiveError, match="lacks obs_norm"):
        FrozenPolicy(tensors, {k: v for k, v in arch.items() if k != "obs_norm"})
    wrong = dict(tensors, **{"obs_rms.mean": np.zeros(4), "obs_rms.var": np.ones(4)})
    with pytest.raises(ArchiveError, match="obs_rms.mean has shape"):
        FrozenPolicy(wrong, arch)
    partial = {k: v for k, v in tensors.items() if k != "obs_rms.var"}
    with pytest.raises(ArchiveError, match="lack tensor"):
        FrozenPolicy(partial, arch)


def _continue(learner, venv, steps: int = 64) -> None:
    """A phase of the trainer: seeds (the opponent's too), fresh episodes, learn."""
    learner.begin_phase(7)
    venv.seed(7)
    OPPONENTS[id(venv)].seed(7)
    learner.learn(steps)


def _same_state(a, b) -> None:
    ta, da = a.state()
    tb, db = b.state()
    assert sorted(ta) == sorted(tb)
    for k in ta:
        assert ta[k].dtype == tb[k].dtype and th.equal(ta[k], tb[k]), k
    assert da == db


@pytest.mark.parametrize(
    "algo, continuous",
    [
        CASES[0],
        pytest.param(*CASES[1], marks=pytest.mark.slow),
        pytest.param(*CASES[2], marks=pytest.mark.slow),
    ],
    ids=["ppo-discrete", "ppo-box", "sac"],
)
def test_resume_with_normalisation_is_bit_exact(tmp_path, algo, continuous):
    norm = {"normalize_obs": True, "normalize_reward": True}
    venv = _venv(continuous)
    learner = _learner(algo, continuous, venv, **norm)
    _continue(learner, venv)
    hashes = learner.save(tmp_path / "l.safetensors", root=tmp_path)
    state = learner.state()[0]
    assert state["norm.obs_rms.mean"].dtype == th.float64 and "norm.ret_rms.returns" in state
    _continue(learner, venv)  # the uninterrupted run

    venv2 = _venv(continuous)
    load, params = (
        (load_ppo, PPOParams(n_epochs=1, **norm))
        if algo == "ppo"
        else (load_sac, SACParams(**SAC_PARAMS, **norm))
    )
    resumed = load(tmp_path / "l.safetensors", venv2, params, 0, steps_hint=64, hashes=hashes)
    _continue(resumed, venv2)
    _same_state(learner, resumed)
    a, b = learner.vecnormalize, resumed.vecnormalize
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.obs_rms.var, b.obs_rms.var)
    assert a.ret_rms.count == b.ret_rms.count
    venv.close()
    venv2.close()


def test_a_checkpoint_must_match_the_normalisation(tmp_path):
    venv = _venv(False)
    plain = _learner("ppo", False, venv)
    hashes = plain.save(tmp_path / "p.safetensors", root=tmp_path)
    params = PPOParams(n_epochs=1, normalize_obs=True)
    with pytest.raises(RunStateError, match="no normalisation state"):
        load_ppo(tmp_path / "p.safetensors", venv, params, 0, steps_hint=64, hashes=hashes)
    normed = _learner("ppo", False, venv, normalize_obs=True)
    hashes = normed.save(tmp_path / "n.safetensors", root=tmp_path)
    with pytest.raises(RunStateError, match="unexpected tensors"):
        load_ppo(
            tmp_path / "n.safetensors", venv, PPOParams(n_epochs=1), 0, steps_hint=64, hashes=hashes
        )
    venv.close()


def test_state_files_are_plain(tmp_path: Path):
    """The normalisation state is safetensors and JSON like the rest (no pickle file)."""
    venv = _venv(False)
    learner = _learner("ppo", False, venv, normalize_obs=True)
    hashes = learner.save(tmp_path / "l.safetensors", root=tmp_path)
    assert sorted(hashes) == ["l.json", "l.safetensors"]
    venv.close()


def test_the_learners_vecnormalize_gives_sb3s_numbers_bit_for_bit():
    from spwrap.builtin.sb3.algos import LearnerNormalize

    kw = dict(norm_obs=True, norm_reward=True, gamma=0.9, clip_obs=2.0, clip_reward=3.0)
    ours, theirs = LearnerNormalize(_venv(True), **kw), VecNormalize(_venv(True), **kw)
    for vn in (ours, theirs):
        vn.seed(3)
    outs = [ours.reset(), theirs.reset()]
    np.testing.assert_array_equal(*outs)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-1, 1, (2, *ours.action_space.shape)).astype(np.float32)
        got, want = ours.step(a), theirs.step(a)
        for x, y in zip(got[:3], want[:3]):
            np.testing.assert_array_equal(x, y)
    for name in ("obs_rms", "ret_rms"):
        a, b = getattr(ours, name), getattr(theirs, name)
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
        assert a.count == b.count
    assert (np.abs(outs[0]) <= 2.0).all()
    ours.close()
    theirs.close()
