"""Preprocessing end to end (issue 13): ``env.wrappers`` and ``algo.normalize_obs`` in runs
that train, are killed, resume bit-exactly and are evaluated on the env they were trained in."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
from runkit import Crash, CrashAfter, rows

from spwrap import api
from spwrap.env.batched import apply as batched_wrapping
from spwrap.env.wrappers import parse_wrappers
from spwrap.errors import ConfigError
from spwrap.evaluation import commands
from spwrap.evaluation.engine.evalrun import EnvContext, EvalRun
from spwrap.evaluation.scoring import IdenticalEpisodes
from spwrap.policies.frozen import FrozenPolicy

TAG = [
    "env=mpe_tag",
    "env.max_cycles=20",
    "rounds=1",
    "steps_per_round=64",
    "n_envs=2",
    "algo.n_epochs=1",
    "seed=0",
]
STACK = "env.wrappers=frame_stack_v1:stack_size=3"
TOY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]


def _versions(run: Path) -> list[tuple[str, str]]:
    return rows(run, "SELECT id, sha256 FROM versions ORDER BY id")


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdenticalEpisodes)
        return fn(*args, **kwargs)


def _killed_and_resumed(args: list[str], run: Path, phases: int = 1) -> None:
    with pytest.raises(Crash):
        api.run([*args, f"run_dir={run}"], reporter=CrashAfter(phases))
    api.resume(run)


@pytest.mark.slow  # three mpe_tag runs: about 5 s on a quiet machine
def test_mpe_tag_with_frame_stacking_trains_resumes_and_evaluates_stacked(tmp_path):
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    api.run([*TAG, STACK, f"run_dir={whole}"])
    _killed_and_resumed([*TAG, STACK], broken)
    assert _versions(broken) == _versions(whole)  # resume is bit-exact
    with EvalRun(broken) as run:
        env = run.env.make_env()
        try:
            agent = run.env.teams["prey"][0]
            stacked = env.observation_space(agent).shape
        finally:
            env.close()
        assert run.env.wrappers == tuple(parse_wrappers(STACK.partition("=")[2]))
        for team in run.teams:
            v = run.resolve_version(team, "latest")
            run.policy(v)  # checks the version against the env's spaces: stacked ones
            tensors, meta = run.archive.load(v.version)
            obs_shape = FrozenPolicy.from_metadata(tensors, meta).obs_shape
            assert obs_shape == run.spaces(team)[0].shape
    assert stacked == (3 * 6,)  # the prey of simple_tag sees 6 values, three frames of them
    result = _quiet(commands.tournament, broken, ["episodes=1"])
    assert result.played > 0  # matches on the stacked env (policies refuse other shapes)


def test_normalised_learners_resume_bit_exactly_and_their_versions_carry_statistics(tmp_path):
    norm = [*TOY, "algo.normalize_obs=true", "algo.normalize_reward=true"]
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    api.run([*norm, f"run_dir={whole}"])
    _killed_and_resumed(norm, broken, phases=3)
    assert _versions(broken) == _versions(whole)
    with EvalRun(broken) as run:
        for team in run.teams:
            v = run.resolve_version(team, "latest")
            tensors, meta = run.archive.load(v.version)
            assert json.loads(meta["spwrap.arch"])["obs_norm"] is True
            assert tensors["obs_rms.count"] > 64  # it saw the learner's observations
            pol = FrozenPolicy.from_metadata(tensors, meta)
            assert pol.obs_norm is not None
        first = run.resolve_version(run.teams[0], 0)  # the initial version saw nothing
        tensors, _ = run.archive.load(first.version)
        assert tensors["obs_rms.count"].item() < 1
    result = _quiet(commands.tournament, broken, ["episodes=1"])
    assert result.played > 0


def test_runs_that_differ_only_in_wrappers_never_share_cached_matches(tmp_path):
    # clip_reward_v0 with bounds the toy's rewards never reach: the same training, the same
    # version files (sha256), so only the env fingerprint can keep their matches apart
    clip = "env.wrappers=clip_reward_v0:lower_bound=-100,upper_bound=100"
    plain, wrapped = tmp_path / "plain", tmp_path / "wrapped"
    api.run([*TOY, "rounds=1", f"run_dir={plain}"])
    api.run([*TOY, "rounds=1", clip, f"run_dir={wrapped}"])
    assert [s for _, s in _versions(plain)] == [s for _, s in _versions(wrapped)]
    with EvalRun(plain) as a, EvalRun(wrapped) as b:
        assert a.env.fingerprint != b.env.fingerprint
        assert "wrappers" not in json.loads(a.env.fingerprint)  # older caches stay valid
        assert json.loads(b.env.fingerprint)["wrappers"] == [
            {"name": "clip_reward_v0", "lower_bound": -100, "upper_bound": 100}
        ]
    first = _quiet(commands.tournament, plain, ["episodes=2"])
    again = _quiet(commands.tournament, wrapped, ["episodes=2"])
    assert again.cached == 0 and again.played == first.played + first.cached
    keys = {run: {k for (k,) in rows(run, "SELECT key FROM matches")} for run in (plain, wrapped)}
    assert keys[plain] and not keys[plain] & keys[wrapped]
    with pytest.raises(ConfigError, match="env.wrappers=clip_reward_v0"):
        _quiet(commands.crosstest, [plain, wrapped], ["episodes=1"])


def test_the_fingerprint_follows_the_wrapper_arguments():
    from spwrap.builtin.toy import ToyPack

    pack = ToyPack()
    params = pack.Params()
    teams = {"predator": ["predator_0"], "prey": ["prey_0"]}
    fps = {
        EnvContext(pack, params, teams, wrappers=tuple(parse_wrappers(w))).fingerprint
        for w in ("", "frame_stack_v1", "frame_stack_v1:stack_size=3", "frame_stack_v1,flatten_v0")
    }
    assert len(fps) == 4
    same = EnvContext(pack, params, teams, wrappers=tuple(parse_wrappers("frame_stack_v1")))
    spelled = parse_wrappers([{"name": "frame_stack_v1", "stack_size": 4}])
    assert EnvContext(pack, params, teams, wrappers=tuple(spelled)).fingerprint == same.fingerprint


def test_a_batched_core_gets_batched_wrappers_or_falls_back_with_one_notice(tmp_path, capsys):
    from spwrap.config.schema import load_config
    from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
    from spwrap.env.vec.selfplay import SelfPlayVecEnv
    from spwrap.training import seats

    base = ["env=arena", "n_envs=2", f"run_dir={tmp_path}/r"]
    plain = seats.RunParts(load_config(base))
    stacked = seats.RunParts(load_config([*base, "env.wrappers=frame_stack_v1:stack_size=2"]))
    venvs = [p.make_venv("prey", None) for p in (plain, stacked)]
    assert all(isinstance(v, BatchedSelfPlayVecEnv) for v in venvs)
    (raw,) = venvs[0].observation_space.shape
    assert venvs[1].observation_space.shape == (2 * raw,)
    assert capsys.readouterr().err == ""
    batched_wrapping._NOTICED.clear()
    indicated = seats.RunParts(load_config([*base, "env.wrappers=agent_indicator_v0"]))
    more = [indicated.make_venv(t, None) for t in ("prey", "predator")]
    assert all(isinstance(v, SelfPlayVecEnv) for v in more)
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "env.wrappers: agent_indicator_v0 has no batched equivalent, so spwrap steps "
        "per-copy envs instead of the pack's batched core"
    ]
    for v in venvs + more:
        v.close()
