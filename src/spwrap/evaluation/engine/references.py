"""Fixed references of the gauntlet: a random policy and the scripted bots of the env pack.

A reference plays like any version in a match (a :class:`~spwrap.evaluation.engine.cache.Player`
with ``reference`` set), so the gauntlet goes through the same cached match engine. Its
``sha256`` is the hash of what decides how it acts: its name, the pack, and the version of
the package that holds its code, so a new release of a pack's bots never reuses the matches
of the old ones.

Randomness is seeded per episode (the episode's reset seed): the random policy is made anew
for every episode, and so is a bot that acts with noise (``deterministic=false``); an
episode's outcome then depends only on its match and index, however the runner batched it.

Example:
    >>> import gymnasium as gym
    >>> RandomPolicy(gym.spaces.Discrete(3), seed=0).act(np.zeros((2, 4))).shape
    (2,)
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from functools import cache
from importlib import metadata

import gymnasium as gym
import numpy as np

from spwrap.errors import ConfigError, nearest
from spwrap.plugins.envpack import EnvPack, Opponent, ScriptedFactory

#: The reference that acts uniformly at random.
RANDOM = "random"
#: In ``references=``: every scripted bot of the pack.
BOTS = "bots"
#: The version label of a reference in matches and outputs: ``ref:random``, ``ref:evasion``.
PREFIX = "ref:"


class RandomPolicy:
    """Uniformly random actions of ``action_space`` from its own seeded generator; acts the
    same way whether asked for deterministic actions or not (a random policy that always
    took its mean action would be a bot that stands still)."""

    def __init__(self, action_space: gym.Space, seed: int) -> None:
        self.space = action_space
        self.rng = np.random.default_rng(seed)
        if isinstance(action_space, gym.spaces.Box):  # unbounded sides: [-1, 1]
            self.low = np.where(np.isfinite(action_space.low), action_space.low, -1.0)
            self.high = np.where(np.isfinite(action_space.high), action_space.high, 1.0)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        n = len(obs)
        sp = self.space
        if isinstance(sp, gym.spaces.Discrete):
            return self.rng.integers(sp.n, size=n) + int(sp.start)
        if isinstance(sp, gym.spaces.MultiDiscrete):
            return self.rng.integers(sp.nvec, size=(n, *sp.nvec.shape))
        if isinstance(sp, gym.spaces.MultiBinary):
            return self.rng.integers(2, size=(n, *np.atleast_1d(sp.n)))
        if isinstance(sp, gym.spaces.Box):
            return self.rng.uniform(self.low, self.high, size=(n, *sp.shape)).astype(sp.dtype)
        raise ConfigError(
            f"the random reference cannot act in a {type(sp).__name__} action space; "
            f"use references=bots"
        )


def resolve_references(names: Sequence[str], pack: EnvPack, params: object) -> list[str]:
    """``["random", "bots"]`` -> the reference names, ``bots`` expanded to every scripted
    bot of ``pack`` (in its order), duplicates dropped.

    Raises:
        ConfigError: one line: an unknown name (with the nearest ones), or none left.
    """
    bots = list(pack.scripted_opponents(params))
    known = [RANDOM, BOTS, *bots]
    out: list[str] = []
    for name in names:
        if name == BOTS:
            out += bots
        elif name == RANDOM or name in bots:
            out.append(name)
        else:
            raise ConfigError(
                f"references: unknown reference {name!r}; env pack {pack.name!r} has: "
                + ", ".join(nearest(name, known))
            )
    out = list(dict.fromkeys(out))
    if not out:
        raise ConfigError(
            f"references={','.join(names)}: no reference left (env pack {pack.name!r} ships "
            f"no scripted bot); use references=random"
        )
    return out


def reference_sha256(name: str, pack: EnvPack, params: object) -> str:
    """The identity hash of reference ``name``: name, pack and the version of its code."""
    if name == RANDOM:
        code = _package_version(RandomPolicy.__module__)
    else:
        factory = pack.scripted_opponents(params)[name]
        fn = getattr(factory, "func", factory)  # a functools.partial names its function
        code = _package_version(getattr(fn, "__module__", None) or type(pack).__module__)
    data = {"reference": name, "pack": pack.name, "code": code}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def make_reference(
    name: str,
    pack: EnvPack,
    params: object,
    team: str,
    spaces: tuple[gym.Space, gym.Space],
    seed: int,
) -> Opponent:
    """Reference ``name`` acting for ``team`` with the team's (observation, action) spaces,
    its randomness seeded with ``seed``."""
    if name == RANDOM:
        return RandomPolicy(spaces[1], seed)
    factory: ScriptedFactory = pack.scripted_opponents(params)[name]
    return factory(team, spaces[0], spaces[1], seed)


@cache
def _package_version(module: str) -> str:
    """``dist==version`` of the installed distribution that holds ``module`` (``module``
    itself when none is known)."""
    top = module.split(".")[0]
    dists = metadata.packages_distributions().get(top, [])
    for dist in dists:
        try:
            return f"{dist}=={metadata.version(dist)}"
        except metadata.PackageNotFoundError:
            continue
    return top
