"""Golden trajectories: the arena's outputs stay the same to the last bit.

Runs resume and reproduce bit for bit, so a change to the core (or to the batched VecEnv over
it) must not move a single bit of any observation, reward, done flag, info or physics state.
Each scenario plays seeded random actions (some outside ``[-1, 1]``, some float32) with
per-copy resets (some reseeded, some of running copies, some a step late so that finished
copies stay frozen) and hashes every array of every step into one SHA-256; the digests below
were recorded with the code that trained the runs under ``results/``.

The transcendental functions (``sin``, ``cos``, ``arctan2``, ``arcsin``) round as the
machine's numpy build does, so the digests hold where a probe of those functions gives the
recorded bits (x86_64 without AVX-512, numpy 2.4 from the lock); elsewhere the test is
skipped. To record them anew (only with the reference code!)::

    .venv/bin/python plugins/spwrap_arena/tests/test_arena_golden.py
"""

from __future__ import annotations

import hashlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.policies import FrozenPolicy, RandomOpponent, make_arch
from spwrap_arena import ArenaEnv, BatchedArena
from spwrap_arena.bots import pursuit
from spwrap_arena.sensors import N_OBS

TEAMS = {"predator": ["predator_*"], "prey": ["prey_*"]}

#: digest of the transcendental functions on a fixed probe, where the digests were recorded
PROBE = "fa1c3affce2fb042"

#: name -> (copies, seed, steps, params); fast ones run in the default suite
CORE: dict[str, tuple[int, int, int, dict[str, Any]]] = {
    "1v1-fixed-B8": (8, 0, 300, {"max_cycles": 70}),
    "1v1-random-B8": (8, 1, 300, {"randomize": True, "min_separation": 200.0, "max_cycles": 90}),
    "1v1-random-B1": (1, 2, 300, {"randomize": True, "min_separation": 180.0, "max_cycles": 40}),
    "2v3-random-B5": (
        5,
        3,
        300,
        {"n_predators": 2, "n_prey": 3, "randomize": True, "min_separation": 200.0},
    ),
    "2v2-native-B8": (
        8,
        4,
        300,
        {"n_predators": 2, "n_prey": 2, "randomize": True, "reward": "native", "max_cycles": 60},
    ),
    "3v1-fixed-native-B3": (
        3,
        5,
        300,
        {"n_predators": 3, "n_prey": 1, "reward": "native", "max_cycles": 50},
    ),
    "1v1-chase-B8": (8, 7, 300, {"randomize": True, "chase": True, "max_cycles": 200}),
    "2v3-chase-B6": (
        6,
        8,
        300,
        {"n_predators": 2, "n_prey": 3, "randomize": True, "chase": True, "max_cycles": 150},
    ),
    "1v1-random-B128": (
        128,
        6,
        150,
        {"randomize": True, "min_separation": 200.0, "max_cycles": 100},
    ),
}
#: the long ones (``-m slow``): 3 seeds x B 8 and 128 x randomize off and on, 2000 steps
SLOW_CORE = {
    f"long-{'random' if r else 'fixed'}-B{b}-s{s}": (
        b,
        s,
        2000,
        {"randomize": r, "max_cycles": 250, "chase": s == 2},
    )
    for s in (0, 1, 2)
    for b in (8, 128)
    for r in (False, True)
}
#: name -> (copies, seed, steps, learner, opponent, params)
VENV: dict[str, tuple[int, int, int, str, str, dict[str, Any]]] = {
    "prey-vs-frozen-B8": (
        8,
        0,
        300,
        "prey",
        "frozen",
        {"randomize": True, "min_separation": 200.0, "max_cycles": 80},
    ),
    "prey-vs-frozen-det-B8": (8, 1, 300, "prey", "frozen-det", {"max_cycles": 60}),
    "prey-vs-pursuit-B8": (8, 3, 300, "prey", "pursuit", {"randomize": True}),
    "predator-vs-random-2v2-B4": (
        4,
        2,
        300,
        "predator",
        "random",
        {"n_predators": 2, "n_prey": 2, "randomize": True, "max_cycles": 50},
    ),
}
SLOW_VENV = {
    f"long-prey-vs-frozen-B{b}-s{s}": (b, s, 2000, "prey", "frozen", {"randomize": True})
    for s in (0, 1)
    for b in (8, 128)
}
ENV = {"env-2v1-random": (7, 400, {"n_predators": 2, "randomize": True, "max_cycles": 45})}

GOLDEN: dict[str, str] = {
    "1v1-fixed-B8": "19cd0e7094d93dd67159a184ec2e37c63fbacc3c2650293e6fa11851909153c6",
    "1v1-random-B8": "06edc7e2f401d8ee4d3482a87491878e555e456cd284fa652f950b379535cf62",
    "1v1-random-B1": "e2e8ce03e86d55cbedd00261a2b484c12c17c23fc4947f9c3779baa959ed7942",
    "2v3-random-B5": "b02f5b3aa04a27c02dc4c5776eb01c860e2eb7d35626830e202f1a56200e837c",
    "2v2-native-B8": "a48becd31d9192284b1cd528142e4dd62b9e8c84054d8e7449a80d75f98afe36",
    "3v1-fixed-native-B3": "333c1c1942f18b08b7304243722c0ab330968cd3201a87086fd7039b89aa3a70",
    "1v1-chase-B8": "df43a8d3415e534fefd931b4d3c0870cd6b173edadbb85087490c187aa3aa4ae",
    "2v3-chase-B6": "cd0a740a7d992023971dca83f98f6d71f102cc9e3f0bd82fe9d07ae01f1fffa9",
    "1v1-random-B128": "07ea25a48aa2d2f5f577ca27774221dfa01c9f00d043ee325cf2d134697e7751",
    "prey-vs-frozen-B8": "3de26405f3a81626d3f309d0d806849cab7fd523843124fb942130e6ebb834d4",
    "prey-vs-frozen-det-B8": "6f4424d7c192680336e278228d58f569cdef78dfc0fb84a28ddc1a92e4cbfa23",
    "prey-vs-pursuit-B8": "8693fdb3161e8ef5e4725c97d5b61136fadc1b9b04afb53ebfacadae73770457",
    "predator-vs-random-2v2-B4": "e150ce90f34b555148dbad3e1bb7658ee5e3f2909c4d9b2f59f85839143eacd7",
    "env-2v1-random": "89f59616ad62843c24f69e5c83ebd437e3a465a14f89e71035768a64a107f518",
    "long-fixed-B8-s0": "0dc54f1d70e0c6f001d6778a11c6edc0d94ad4572592f94f9e343eef4ab6c251",
    "long-random-B8-s0": "0fd366777be23017e5c67fc3b5b739093f19f476d23adbdb35dfa9a58aeae375",
    "long-fixed-B128-s0": "27dfa90bdb40ce53066fadb5013532dad44a41c340a21221c1418648617de8f6",
    "long-random-B128-s0": "dea2e14cea16fedd88a201d0676dafe8362557c3a4682839935fe75b68f8288c",
    "long-fixed-B8-s1": "b6ba642b81dcb6b42e6bd2e7abdb95a288b748938de44be5b63b6826188f532d",
    "long-random-B8-s1": "9c76a35146221a4e741520f5113dc8742c6bf6a80767ecff3c17321dace6e326",
    "long-fixed-B128-s1": "06929b0f6d2dd7724be3af54627aadf598bcafc381754fa830885c46e16e20a9",
    "long-random-B128-s1": "9dbf088e3ab460c496741bee3f62424980145ed83d381d7d393dde7197495066",
    "long-fixed-B8-s2": "736701d0d5ad494b2fcbe5deec1f1db1879c6ead1d2f7ec1b85d4fd59fec694f",
    "long-random-B8-s2": "c5af9f1c896b39dd195cbacc0b51b8909ec3d3bf5a5641a836400f8c9ca55192",
    "long-fixed-B128-s2": "4b506dac4898f6e3bdf504ffff0cf93e5cf4e0d41a8646d6a87473fe7330a78d",
    "long-random-B128-s2": "5d091e0ad0fc54f672f709022dfefb3760af7882e7cadba3c07106852edb59b7",
    "long-prey-vs-frozen-B8-s0": "066f27dfd376c0b5669cf7796c2e8b9b3cee4674880193787f77f1624ba0defc",
    "long-prey-vs-frozen-B128-s0": "a2efea43333dc0ec5978430ccbc4e6c26ba881439b522fc622510dbc8b69f7ab",
    "long-prey-vs-frozen-B8-s1": "0c1efd72d0a86fc9083df4c23b42bd1b74136775c1e3698e9d5b739f27b6cbcd",
    "long-prey-vs-frozen-B128-s1": "e5a3dd2329f458cab49f5a6fad46954b3c144aa241fb280e2ff2e2016fd329e4",
}


def _add(h: Any, *arrays: Any) -> None:
    for a in arrays:
        a = np.asarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())


def probe_digest() -> str:
    """Digest of ``sin, cos, arctan2, arcsin`` on fixed values (the machine's rounding)."""
    x = np.random.default_rng(0).uniform(-4.0, 4.0, 4096)
    h = hashlib.sha256()
    _add(h, np.sin(x), np.cos(x), np.arctan2(x[::-1], x), np.arcsin(x / 4.0))
    return h.hexdigest()[:16]


def core_digest(copies: int, seed: int, steps: int, params: dict[str, Any]) -> str:
    """Every array of a seeded random trajectory of a :class:`BatchedArena`, hashed.

    With ``chase=True`` among ``params`` the predators play the noisy pursuit bot (catches).
    """
    params = dict(params)
    chase = params.pop("chase", False)
    arena = BatchedArena(copies, **params)
    h = hashlib.sha256()
    obs = arena.reset(seed=seed)
    _add(h, obs, arena.pose)
    rng = np.random.default_rng(seed + 1000)
    shape = (copies, arena.n_agents, 2)
    p = arena.n_predators
    bot = pursuit("predator", arena.observation_space, arena.action_space, seed, noise=0.3)
    for t in range(steps):
        actions = rng.uniform(-1.25, 1.25, shape)
        if chase:
            actions[:, :p] = bot.act(obs[:, :p].reshape(-1, N_OBS)).reshape(copies, p, 2)
        out = arena.step(actions if t % 3 else actions.astype(np.float32))
        _add(h, *out, arena.pos, arena.heading, arena.steps, arena.done, arena.caught)
        obs = out.obs
        # some finished copies wait a step or two, frozen; now and then a running one resets
        mask = (out.winner > 0) & ((np.arange(copies) + t) % 3 != 0)
        if t % 7 == 0:
            mask |= rng.random(copies) < 0.05
        if mask.any():
            obs = arena.reset_copies(mask, seed=t if t % 5 == 0 else None)
            _add(h, obs, arena.pose)
    return h.hexdigest()


def _frozen(seed: int) -> FrozenPolicy:
    rng = np.random.default_rng(seed)
    space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    arch = make_arch(gym.spaces.Box(0.0, 1.0, (24,), np.float32), space, "gaussian", 2, "tanh")
    tensors = {
        "hidden.0.weight": rng.normal(0.0, 0.4, (32, 24)),
        "hidden.0.bias": rng.normal(0.0, 0.1, 32),
        "hidden.1.weight": rng.normal(0.0, 0.3, (32, 32)),
        "hidden.1.bias": rng.normal(0.0, 0.1, 32),
        "head.weight": rng.normal(0.0, 0.5, (2, 32)),
        "head.bias": np.array([0.3, 0.2]),
        "log_std": np.array([-0.7, -0.7]),
    }
    return FrozenPolicy(tensors, arch, seed=seed)


def venv_digest(
    copies: int, seed: int, steps: int, learner: str, opponent: str, params: dict[str, Any]
) -> str:
    """Everything a :class:`BatchedSelfPlayVecEnv` over the arena returns, hashed."""
    core = BatchedArena(copies, **params)
    other = next(t for t in TEAMS if t != learner)
    opp: Any = _frozen(seed)
    if opponent == "random":
        opp = RandomOpponent(core.action_space, seed=seed)
    elif opponent == "pursuit":
        opp = pursuit(other, core.observation_space, core.action_space, seed, noise=0.2)
    venv = BatchedSelfPlayVecEnv(
        core,
        TEAMS,
        learner,
        FixedOpponents({other: opp}),
        deterministic_opponents=opponent == "frozen-det",
    )
    venv.seed(seed)
    h = hashlib.sha256()
    _add(h, venv.reset())
    rng = np.random.default_rng(seed + 2000)
    for _ in range(steps):
        obs, rewards, dones, infos = venv.step(
            rng.uniform(-1.1, 1.1, (venv.num_envs, 2)).astype(np.float32)
        )
        _add(h, obs, rewards, dones)
        for info in infos:
            if info:
                info = dict(info)
                _add(h, info.pop("terminal_observation"))
                info["episode"] = {k: v for k, v in info["episode"].items() if k != "t"}
                h.update(repr(sorted(info.items())).encode())
    return h.hexdigest()


def env_digest(seed: int, steps: int, params: dict[str, Any]) -> str:
    """A one-copy :class:`ArenaEnv`'s dicts, trajectory and state, hashed."""
    env = ArenaEnv(**params)
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256()
    _add(h, *obs.values())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            _add(h, *env.trajectory.values())
            obs, _ = env.reset()
            _add(h, *obs.values())
        obs, rew, term, trunc, infos = env.step(
            {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}
        )
        _add(h, *obs.values(), env.state())
        h.update(repr((rew, term, trunc, infos)).encode())
    return h.hexdigest()


def digest(name: str) -> str:
    if name in CORE or name in SLOW_CORE:
        return core_digest(*{**CORE, **SLOW_CORE}[name])
    if name in VENV or name in SLOW_VENV:
        return venv_digest(*{**VENV, **SLOW_VENV}[name])
    return env_digest(*ENV[name])


def _check(name: str) -> None:
    if probe_digest() != PROBE:
        pytest.skip(f"this numpy rounds sin/cos/arctan2/arcsin unlike where {name} was recorded")
    assert digest(name) == GOLDEN[name], f"{name}: the trajectory is not bit-identical"


@pytest.mark.parametrize("name", [*CORE, *VENV, *ENV])
def test_trajectory_is_bit_identical(name: str) -> None:
    _check(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", [*SLOW_CORE, *SLOW_VENV])
def test_long_trajectory_is_bit_identical(name: str) -> None:
    _check(name)


if __name__ == "__main__":
    print(f'PROBE = "{probe_digest()}"')
    for key in [*CORE, *VENV, *ENV, *SLOW_CORE, *SLOW_VENV]:
        print(f'    "{key}": "{digest(key)}",')
