"""A test kit for plugin authors, as PettingZoo ships ``pettingzoo.test``.

Run your env pack, sampler or backend through the same checks spwrap runs on its own::

    from spwrap.testing import check_backend, check_batched_core, check_env_pack, check_sampler

    def test_my_pack():
        check_env_pack(MyPack())

    def test_my_batched_core():  # a pack with make_batched_env
        check_batched_core(MyPack())

    def test_my_backend():
        check_backend(MY_BACKEND_SPEC, {"n_steps": 16})
"""

from __future__ import annotations

import hashlib
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from spwrap.backends import BackendSpec, LearnCallbacks, Learner
from spwrap.batched import BatchedSelfPlayVecEnv
from spwrap.envcopy import FixedOpponents
from spwrap.envpack import EnvPack, Opponent
from spwrap.errors import RunStateError
from spwrap.gym_view import SelfPlayEnv
from spwrap.params import PluginParams
from spwrap.policies import FrozenPolicy, RandomOpponent
from spwrap.samplers import SamplerSpec
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.storage.store import VersionInfo


def check_env_pack(
    pack: EnvPack,
    params: Any = None,
    steps: int = 200,
    num_cycles: int = 100,
    warnings_as_errors: bool = True,
) -> None:
    """Check an env pack: the PettingZoo API, its teams, a self-play rollout per team, and
    gymnasium's and SB3's env checkers on the one-copy view of each one-agent team.

    Args:
        pack: the env pack instance.
        params: its parameters (the defaults if omitted); a dict or a ``pack.Params``.
        steps: vectorised steps of the self-play rollout (2 copies, random opponents).
        num_cycles: cycles of PettingZoo's ``parallel_api_test``.
        warnings_as_errors: turn warnings into errors during the API test.
    """
    if params is None or isinstance(params, dict):
        params = pack.params(params)
    assert pack.name, "an env pack needs a name"
    with warnings.catch_warnings():
        if warnings_as_errors:
            warnings.simplefilter("error")
        parallel_api_test(pack.make_env(params), num_cycles=num_cycles)
    probe = pack.make_env(params)
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    for team in teams:
        opponents: dict[str, Opponent] = {
            t: RandomOpponent(probe.action_space(agents[0]), seed=0)
            for t, agents in teams.items()
            if t != team
        }
        venv = SelfPlayVecEnv(
            [lambda: pack.make_env(params)] * 2,
            teams,
            team,
            FixedOpponents(opponents),
            outcome=pack.outcome,
        )
        venv.seed(0)
        obs = np.asarray(venv.reset())
        assert obs.shape == (venv.num_envs, *_shape(venv.observation_space))
        for _ in range(steps):
            actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
            _, rewards, dones, infos = venv.step(actions)
            assert np.all(np.isfinite(rewards)), "rewards must be finite"
            for done, info in zip(dones, infos):
                if done:
                    assert "terminal_observation" in info and "outcome" in info
                    winner = info["outcome"]["winner"]
                    assert winner is None or winner in teams, f"unknown winner {winner!r}"
        venv.close()
        if len(teams[team]) == 1:  # the one-copy gymnasium view, for one-agent teams
            view = SelfPlayEnv(
                pack.make_env(params), teams, team, FixedOpponents(opponents), outcome=pack.outcome
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # checker advice (unbounded Box...), not errors
                gym_check_env(view, skip_render_check=True)
                sb3_check_env(view, warn=False)
            view.close()
    probe.close()
    for name, factory in pack.scripted_opponents(params).items():
        env = pack.make_env(params)
        obs, _ = env.reset(seed=0)
        for team, agents in teams.items():
            bot = factory(team, env.observation_space(agents[0]), env.action_space(agents[0]), 0)
            acts = bot.act(np.stack([obs[a] for a in agents]))
            assert len(acts) == len(agents), f"scripted bot {name!r} must act for every row"
            for a, act in zip(agents, acts):
                space = env.action_space(a)
                value = np.asarray(act, dtype=space.dtype)
                value = value.item() if value.ndim == 0 else value
                assert space.contains(value), f"bot {name!r}: action {act} not in {space}"
        env.close()


def check_batched_core(
    pack: EnvPack,
    params: Any = None,
    copies: int = 4,
    steps: int = 300,
    seed: int = 0,
    atol: float = 1e-5,
) -> None:
    """Check an env pack's batched core against its ParallelEnv, step by step.

    First, two cores seeded alike must start alike (a core is seeded, as a run's resume
    needs). Then,
    with each team as the learner, spwrap's batched path (``make_batched_env`` of ``copies``
    copies) and its per-copy path (``copies`` envs from ``make_env``, the pack's ``outcome``)
    get the same seed, the same learner actions and the same seeded random opponents; their
    observations, rewards and dones must agree at every step, and so must each finished
    episode's final observation, truncation flag and outcome (winner, length, returns). At
    least one episode must end. The core's agents and spaces must be the env's.

    Opponents draw their random actions in row order, so the check assumes that agents stay
    in a copy until its episode ends (as the batched-env protocol lays them out).

    Args:
        pack: the env pack instance.
        params: its parameters (the defaults if omitted); a dict or a ``pack.Params``.
        copies: env copies of each path.
        steps: vectorised steps per learner team.
        seed: seed of the envs, the learner actions and the opponents.
        atol: tolerance on observations and rewards (the two paths may round differently).
    """
    if params is None or isinstance(params, dict):
        params = pack.params(params)
    probe = pack.make_env(params)
    core = pack.make_batched_env(params, copies)
    assert core is not None, f"env pack {pack.name!r} has no batched core (make_batched_env)"
    assert core.n_copies == copies, f"the core has {core.n_copies} copies, not {copies}"
    assert list(core.agents) == list(probe.possible_agents), (
        f"the core's agents {list(core.agents)} are not the env's {probe.possible_agents}"
    )
    for a in probe.possible_agents:
        assert probe.observation_space(a) == core.observation_space, (
            f"observation space of {a}: env {probe.observation_space(a)}, "
            f"core {core.observation_space}"
        )
        assert probe.action_space(a) == core.action_space, (
            f"action space of {a}: env {probe.action_space(a)}, core {core.action_space}"
        )
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    probe.close()
    space = core.action_space
    _check_core_seeding(pack, params, teams, copies, seed, atol)
    finished = 0
    for learner in teams:

        def pool(learner: str = learner, space: gym.Space[Any] = space) -> FixedOpponents:
            opponents: dict[str, Opponent] = {
                t: RandomOpponent(space, seed=seed + 1 + i)
                for i, t in enumerate(teams)
                if t != learner
            }
            return FixedOpponents(opponents)

        single = SelfPlayVecEnv(
            [lambda: pack.make_env(params)] * copies, teams, learner, pool(), outcome=pack.outcome
        )
        assert core is not None
        batched = BatchedSelfPlayVecEnv(core, teams, learner, pool())
        single.seed(seed)
        batched.seed(seed)
        np.testing.assert_allclose(
            single.reset(),
            batched.reset(),
            atol=atol,
            err_msg=f"learner {learner!r}: observations after reset()",
        )
        actor = RandomOpponent(single.action_space, seed=seed)
        for step in range(steps):
            actions = actor.act(np.zeros(single.num_envs))
            o1, r1, d1, i1 = single.step(actions)
            o2, r2, d2, i2 = batched.step(actions)
            at = f"learner {learner!r}, step {step}"
            np.testing.assert_allclose(
                np.asarray(o1), np.asarray(o2), atol=atol, err_msg=f"{at}: observations"
            )
            np.testing.assert_allclose(r1, r2, atol=atol, err_msg=f"{at}: rewards")
            np.testing.assert_array_equal(d1, d2, err_msg=f"{at}: dones")
            for slot in np.flatnonzero(d1):
                finished += 1
                a, b = i1[slot], i2[slot]
                where = f"{at}, slot {slot}"
                np.testing.assert_allclose(
                    a["terminal_observation"],
                    b["terminal_observation"],
                    atol=atol,
                    err_msg=f"{where}: final observation",
                )
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"], (
                    f"{where}: truncated {a['TimeLimit.truncated']} (env) != "
                    f"{b['TimeLimit.truncated']} (core)"
                )
                for key in ("winner", "length"):
                    assert a["outcome"][key] == b["outcome"][key], (
                        f"{where}: {key} {a['outcome'][key]!r} (env, pack.outcome) != "
                        f"{b['outcome'][key]!r} (core, winner_names)"
                    )
                for key in ("agent_return", "returns"):
                    np.testing.assert_allclose(
                        np.asarray(_numbers(a["outcome"][key])),
                        np.asarray(_numbers(b["outcome"][key])),
                        atol=atol * max(1, steps),
                        err_msg=f"{where}: {key}",
                    )
        single.close()
        batched.close()
        core = pack.make_batched_env(params, copies)
    assert finished, f"no episode ended in {steps} steps: raise steps or lower the episode length"


#: The former name of :func:`check_batched_core` (plugin packages' tests call it).
check_batched_env = check_batched_core


def _check_core_seeding(
    pack: EnvPack,
    params: Any,
    teams: dict[str, list[str]],
    copies: int,
    seed: int,
    atol: float,
) -> None:
    """Two cores of ``copies`` copies seeded with ``seed`` reset to the same observations."""
    learner = next(iter(teams))
    first = []
    for _ in range(2):
        core = pack.make_batched_env(params, copies)
        assert core is not None, f"env pack {pack.name!r} has no batched core (make_batched_env)"
        opponents: dict[str, Opponent] = {
            t: RandomOpponent(core.action_space, seed=seed) for t in teams if t != learner
        }
        venv = BatchedSelfPlayVecEnv(core, teams, learner, FixedOpponents(opponents))
        venv.seed(seed)
        first.append(np.asarray(venv.reset()))
        venv.close()
    np.testing.assert_allclose(
        first[0], first[1], atol=atol, err_msg="two cores seeded alike reset differently"
    )


def _shape(space: gym.Space[Any]) -> tuple[int, ...]:
    assert space.shape is not None, f"{space} has no shape"
    return tuple(space.shape)


def _numbers(x: Any) -> list[float]:
    """The numbers of a return or a team -> return dict, in key order."""
    return [float(x[k]) for k in sorted(x)] if isinstance(x, dict) else [float(x)]


def synthetic_versions(n: int, team: str = "prey", populations: int = 1) -> list[VersionInfo]:
    """``n`` rounds of fake version metadata per population, oldest first (for sampler tests)."""
    out = []
    for r in range(n):
        for p in range(populations):
            out.append(
                VersionInfo(
                    id=f"{team}-p{p}-v{r:04d}",
                    team=team,
                    population=p,
                    idx=r,
                    round=r - 1,
                    timesteps=r * 100,
                    sha256="0" * 64,
                    path=f"archive/{team}/{team}-p{p}-v{r:04d}.safetensors",
                    created_at="",
                    metrics={},
                )
            )
    return out


def check_sampler(
    spec: SamplerSpec,
    sizes: Sequence[int] = (1, 2, 10),
    picks: int = 200,
    params: dict[str, Any] | None = None,
) -> None:
    """Check a sampler: picks come from the archive, its state round-trips, it is seeded."""
    for n in sizes:
        versions = synthetic_versions(n)
        ids = {v.id for v in versions}
        a, b = spec.make(params), spec.make(params)
        ra, rb = np.random.default_rng(0), np.random.default_rng(0)
        for _ in range(picks):
            pa, pb = a.pick(versions, ra), b.pick(versions, rb)
            assert pa and all(v.id in ids for v in pa), f"{spec.name} picked outside the archive"
            assert [v.id for v in pa] == [v.id for v in pb], f"{spec.name} is not seeded"
        c = spec.make(params)
        c.load_state_dict(a.state_dict())
        assert c.state_dict() == a.state_dict(), f"{spec.name}: state does not round-trip"


# --- backends ----------------------------------------------------------------------------
_TOY_TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}


class _Recorder(LearnCallbacks):
    """Checks the order and the arguments of a learner's callbacks."""

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self.rollouts = self.steps = self.ends = self.episodes = 0
        self.last = -1

    def on_rollout_start(self) -> None:
        self.rollouts += 1

    def on_step(
        self, num_timesteps: int, dones: np.ndarray, infos: Sequence[dict[str, Any]]
    ) -> None:
        assert self.rollouts, "on_step came before any on_rollout_start"
        assert num_timesteps > self.last, f"num_timesteps went from {self.last} to {num_timesteps}"
        assert len(dones) == len(infos) == self.num_envs, (
            f"on_step got {len(dones)} dones and {len(infos)} infos for {self.num_envs} slots"
        )
        for done, info in zip(dones, infos):
            if done:
                assert "outcome" in info, "an episode's end must pass the VecEnv's infos on"
                self.episodes += 1
        self.last = num_timesteps
        self.steps += 1

    def on_learn_end(self, num_timesteps: int) -> None:
        assert num_timesteps == self.last, "on_learn_end must get the last step's timesteps"
        self.ends += 1


class _ToyPhase:
    """The prey of ``toy`` in two env copies against a random predator, begun as the
    trainer begins a phase: the learner, the env copies and the opponent seeded anew."""

    def __init__(self, continuous: bool) -> None:
        from spwrap.builtin.toy import ToyTag

        space = ToyTag(continuous=continuous).action_space("predator_0")
        self.opponent = RandomOpponent(space)
        self.venv = SelfPlayVecEnv(
            [lambda: ToyTag(continuous=continuous)] * 2,
            _TOY_TEAMS,
            "prey",
            FixedOpponents({"predator": self.opponent}),
        )

    def begin(self, learner: Learner, seed: int) -> None:
        learner.begin_phase(seed)
        self.venv.seed(seed)
        self.opponent.seed(seed)


def _same_export(a: Learner, b: Learner, what: str) -> None:
    (ta, aa), (tb, ab) = a.export(), b.export()
    assert aa == ab, f"{what}: the architectures differ ({aa} != {ab})"
    assert sorted(ta) == sorted(tb), f"{what}: tensors {sorted(ta)} != {sorted(tb)}"
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=f"{what}: tensor {k!r}")


def check_backend(
    spec: BackendSpec,
    params: PluginParams | Mapping[str, Any] | None = None,
    steps: int = 64,
    seed: int = 0,
) -> None:
    """Check a backend through everything spwrap needs of it, on the ``toy`` env's prey
    (two env copies, a random predator), for each action space it learns (Discrete, Box).

    A learner made by ``spec.make_learner`` satisfies :class:`~spwrap.backends.Learner`;
    it learns ``steps`` timesteps calling its callbacks in order; its export is a copy (not
    the live weights) that :class:`~spwrap.policies.FrozenPolicy` loads and acts with, one
    action per row inside the action space; its metrics are numbers; ``save`` writes files
    under the root (none of them pickle or zip) and returns their true sha256;
    ``spec.load_learner`` refuses with a
    :class:`~spwrap.errors.RunStateError` for a file whose recorded sha256 differs, and loads
    the same policy; and resume is bit-exact:
    learning ``steps`` more after the save and load gives the same weights and the same saved
    files as learning them uninterrupted.

    Args:
        spec: the registered backend.
        params: its parameters (the defaults if omitted); a dict or a ``spec.Params``. Keep
            them tiny (a small rollout, an early start of learning) so that ``steps``
            timesteps include updates.
        steps: timesteps of each learn.
        seed: seed of the learners, the envs and the opponent.
    """
    if params is None or isinstance(params, Mapping):
        params = spec.params(dict(params or {}))
    kinds = [(gym.spaces.Discrete, False), (gym.spaces.Box, True)]
    checked = 0
    for kind, continuous in kinds:
        if issubclass(kind, spec.action_spaces):
            with tempfile.TemporaryDirectory(prefix="spwrap-check-backend-") as tmp:
                _check_backend_on(spec, params, continuous, steps, seed, Path(tmp))
            checked += 1
    assert checked, f"backend {spec.name!r} learns neither Discrete nor Box actions"


def _check_backend_on(
    spec: BackendSpec,
    params: PluginParams,
    continuous: bool,
    steps: int,
    seed: int,
    root: Path,
) -> None:
    where = f"backend {spec.name!r} ({'Box' if continuous else 'Discrete'} actions)"
    phase = _ToyPhase(continuous)
    venv = phase.venv
    spec.check_spaces(venv.action_space, "prey")
    learner = spec.make_learner(venv, params, seed, team="prey", steps_hint=steps)
    assert isinstance(learner, Learner), f"{where}: make_learner must return a Learner"
    assert learner.algo == spec.name, f"{where}: learner.algo is {learner.algo!r}"
    learner.set_tensorboard(None)
    phase.begin(learner, seed)
    rec = _Recorder(venv.num_envs)
    learner.learn(steps, rec)
    assert learner.num_timesteps >= steps, f"{where}: learned {learner.num_timesteps} < {steps}"
    assert rec.steps and rec.ends == 1 and rec.last == learner.num_timesteps, (
        f"{where}: callbacks saw {rec.steps} steps, {rec.ends} ends, last at {rec.last}; "
        f"the learner is at {learner.num_timesteps}"
    )
    metrics = learner.metrics()
    assert all(isinstance(k, str) and isinstance(v, float) for k, v in metrics.items()), (
        f"{where}: metrics must map names to floats, got {metrics}"
    )

    # export: a frozen copy that acts in the space
    tensors, arch = learner.export()
    assert arch.get("algo") == spec.name, f"{where}: the architecture's algo is {arch.get('algo')}"
    kept = {k: np.array(v, copy=True) for k, v in tensors.items()}
    policy = FrozenPolicy(tensors, arch, seed=seed)
    obs = (
        np.random.default_rng(seed)
        .uniform(-1, 1, (5, *_shape(venv.observation_space)))
        .astype(np.float32)
    )
    for deterministic in (True, False):
        acts = policy.act(obs, deterministic=deterministic)
        assert len(acts) == len(obs), f"{where}: {len(acts)} actions for {len(obs)} rows"
        for a in acts:
            value = np.asarray(a, dtype=venv.action_space.dtype)
            value = value.item() if value.ndim == 0 else value
            assert venv.action_space.contains(value), f"{where}: action {a} not in the space"

    # save: files under root, hashed, no pickle
    path = root / "learners" / "prey-p0-s00001.safetensors"
    hashes = learner.save(path, root)
    assert f"learners/{path.name}" in hashes, f"{where}: save must list its state file {path}"
    for rel, digest in hashes.items():
        data = (root / rel).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, f"{where}: wrong sha256 of {rel}"
        assert not data.startswith((b"\x80", b"PK\x03\x04")), f"{where}: {rel} is pickle/zip"
        assert (root / rel).resolve().is_relative_to(root.resolve()), f"{where}: {rel} escapes"

    resumed_phase = _ToyPhase(continuous)

    def load(h: dict[str, str]) -> Learner:
        return spec.load_learner(
            path, resumed_phase.venv, params, seed, team="prey", steps_hint=steps, hashes=h
        )

    wrong = dict(hashes)
    wrong[f"learners/{path.name}"] = "0" * 64
    try:
        load(wrong)
    except RunStateError:
        pass
    else:
        raise AssertionError(f"{where}: load_learner accepted a wrong sha256")

    # resume: learn A, save, load, learn B == learn A + B
    resumed = load(hashes)
    assert resumed.num_timesteps == learner.num_timesteps, f"{where}: timesteps not restored"
    _same_export(learner, resumed, f"{where}, loaded")
    again = learner.export()[0]
    for k, v in kept.items():
        np.testing.assert_array_equal(again[k], v, err_msg=f"{where}: export changed {k!r}")
    for lrn, ph in ((learner, phase), (resumed, resumed_phase)):
        lrn.set_tensorboard(None)
        ph.begin(lrn, seed + 1)
        lrn.learn(steps, LearnCallbacks())
    for k, v in kept.items():  # the first export is a copy, not the live weights
        np.testing.assert_array_equal(tensors[k], v, err_msg=f"{where}: export aliases {k!r}")
    assert resumed.num_timesteps == learner.num_timesteps, f"{where}: timesteps differ on resume"
    _same_export(learner, resumed, f"{where}, resumed vs uninterrupted")
    a = learner.save(root / "a" / path.name, root / "a")
    b = resumed.save(root / "b" / path.name, root / "b")
    assert a == b, f"{where}: the resumed learner's saved state differs from the uninterrupted's"
    for lrn in (learner, resumed):
        lrn.close()
    venv.close()
    resumed_phase.venv.close()
