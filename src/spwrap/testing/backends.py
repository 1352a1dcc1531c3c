"""The backend check: a backend's learner through everything spwrap needs of it, on the
``toy`` env's prey (learning with callbacks, export, save and load, a bit-exact resume)."""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import RunStateError
from spwrap.params import PluginParams
from spwrap.plugins.backend import BackendSpec, LearnCallbacks, Learner
from spwrap.policies.frozen import FrozenPolicy, RandomOpponent
from spwrap.testing.envpacks import space_shape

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


def _pickle_or_zip(data: bytes) -> bool:
    """Whether ``data`` is a pickle or a zip (``torch.save``, SB3's ``.zip``); a safetensors
    file (8 bytes of header length, then its JSON header) whose length happens to start
    with pickle's ``0x80`` is neither."""
    n = int.from_bytes(data[:8], "little")
    if data[8:9] == b"{" and 8 + n <= len(data):
        return False
    return data.startswith((b"\x80", b"PK\x03\x04"))


def check_backend(
    spec: BackendSpec,
    params: PluginParams | Mapping[str, Any] | None = None,
    steps: int = 64,
    seed: int = 0,
) -> None:
    """Check a backend through everything spwrap needs of it, on the ``toy`` env's prey
    (two env copies, a random predator), for each action space it learns (Discrete, Box).

    A learner made by ``spec.make_learner`` satisfies :class:`~spwrap.plugins.backend.Learner`;
    it learns ``steps`` timesteps calling its callbacks in order; its export is a copy (not
    the live weights) that :class:`~spwrap.policies.frozen.FrozenPolicy` loads and acts with, one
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
        .uniform(-1, 1, (5, *space_shape(venv.observation_space)))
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
        assert not _pickle_or_zip(data), f"{where}: {rel} is pickle/zip"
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


def version_hashes(run_dir: str | Path) -> list[tuple[str, str]]:
    """``(version id, sha256)`` of every version of the run in ``run_dir``, in id order: two
    runs that trained the same bits have the same list (a resumed run and an uninterrupted
    one, a run on workers and one in this process)."""
    from spwrap.storage.store import RunStore

    store = RunStore.reader(Path(run_dir) / "run.db")
    try:
        return sorted((v.id, v.sha256) for v in store.versions())
    finally:
        store.close()
