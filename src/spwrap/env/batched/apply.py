"""The config's ``env.wrappers`` on a pack's batched core: which have a batched equivalent,
and wrapping the core in them.

:data:`BATCHED` maps each SuperSuit wrapper name of :mod:`spwrap.env.wrappers` that has a
numpy equivalent (:mod:`spwrap.env.batched.wrappers`) to the function that wraps a batched env in
it. What a caller does with a spec list (the per-copy path is the fallback)::

    reasons = batched_unsupported(
        specs, core.observation_space, core.action_space, getattr(core, "observation_spaces", None)
    )
    if reasons:
        notice(fallback_notice(reasons))  # one line, then train on per-copy envs
    else:
        core = apply_batched_wrappers(core, specs)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.env.batched.wrappers import (
    BatchedWrapper,
    CastObs,
    ClipActions,
    ClipReward,
    DelayObservations,
    FrameSkip,
    FrameStack,
    MaxObservation,
    NanZeros,
    NormalizeObs,
    ReshapeObs,
    ScaleActions,
    Unsupported,
)
from spwrap.env.wrappers import WrapperSpec
from spwrap.errors import ConfigError
from spwrap.plugins.envpack import BatchedEnv, agent_observation_spaces

#: ``(env, args) -> wrapped env`` for every wrapper that has a batched equivalent. The two
#: padding wrappers are the identity here: every agent of a batched core shares its spaces.
BATCHED: dict[str, Callable[[BatchedEnv, Mapping[str, Any]], BatchedEnv]] = {
    "frame_stack_v1": lambda env, a: FrameStack(env, **a),
    "frame_stack_v2": lambda env, a: FrameStack(env, **a, repeat_first=True),
    "delay_observations_v0": lambda env, a: DelayObservations(env, **a),
    "max_observation_v0": lambda env, a: MaxObservation(env, **a),
    "frame_skip_v0": lambda env, a: FrameSkip(env, **a),
    "clip_actions_v0": lambda env, a: ClipActions(env),
    "scale_actions_v0": lambda env, a: ScaleActions(env, **a),
    "nan_zeros_v0": lambda env, a: NanZeros(env),
    "clip_reward_v0": lambda env, a: ClipReward(env, **a),
    "normalize_obs_v0": lambda env, a: NormalizeObs(env, **a),
    "dtype_v0": lambda env, a: CastObs(env, **a),
    "reshape_v0": lambda env, a: ReshapeObs(env, **a),
    "flatten_v0": lambda env, a: ReshapeObs(
        env, (int(np.prod(env.observation_space.shape or ())),)
    ),
    "pad_observations_v0": lambda env, a: env,
    "pad_action_space_v0": lambda env, a: env,
}


#: The wrappers that leave observations alone: the only ones that run on a core whose agents'
#: rows are padded to one length (``observation_spaces``, spwrap.plugins.envpack.BatchedEnv)
#: before a ``pad_observations_v0`` makes every agent observe the padded rows.
KEEP_OBSERVATIONS = frozenset(
    {
        "frame_skip_v0",
        "clip_actions_v0",
        "scale_actions_v0",
        "nan_zeros_v0",
        "clip_reward_v0",
        "pad_action_space_v0",
    }
)


class _Spaces:
    """Just the spaces of a batched env: what :func:`batched_unsupported` checks against."""

    n_copies = 1
    winner_names: tuple[str | None, ...] = (None,)

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        observation_spaces: Mapping[str, gym.Space] | None = None,
    ) -> None:
        self.observation_space, self.action_space = observation_space, action_space
        self.agents = list(observation_spaces) if observation_spaces else ["agent"]
        if observation_spaces is not None:
            self.observation_spaces = dict(observation_spaces)


def _padded(env: Any) -> dict[str, gym.Space] | None:
    """The per-agent spaces of a core whose rows are padded (some agent observes less)."""
    own = agent_observation_spaces(env)
    if all(space == env.observation_space for space in own):
        return None
    return dict(zip(env.agents, own))


def _wrap(env: Any, spec: WrapperSpec) -> Any:
    if spec.name not in BATCHED:
        raise Unsupported(f"{spec.name} has no batched equivalent")
    own = _padded(env)
    if own is None:
        return BATCHED[spec.name](env, spec.call_args())
    if spec.name == "pad_observations_v0":
        return BatchedWrapper(env)  # every agent now gets the padded rows, SuperSuit's layout
    if spec.name not in KEEP_OBSERVATIONS:
        raise Unsupported(
            f"{spec.name} has no batched equivalent on a core whose agents observe different "
            f"lengths (pad_observations_v0 before it would give one)"
        )
    wrapped: Any = BATCHED[spec.name](env, spec.call_args())
    wrapped.observation_spaces = own  # they leave the rows as they are
    return wrapped


def batched_unsupported(
    specs: Sequence[WrapperSpec],
    observation_space: gym.Space,
    action_space: gym.Space,
    observation_spaces: Mapping[str, gym.Space] | None = None,
) -> list[str]:
    """Why ``specs`` cannot run on a batched core with these spaces; ``[]`` when they can.

    Each entry is checked against the spaces the entries before it produce. A wrapper that
    does not fit the spaces at all raises, as :func:`~spwrap.env.wrappers.apply_wrappers` would.
    ``observation_spaces`` are the core's per-agent spaces where it has them: on rows padded
    per agent only :data:`KEEP_OBSERVATIONS` run, until a ``pad_observations_v0``.

    Raises:
        ConfigError: a wrapper does not fit the spaces (``normalize_obs_v0`` on unbounded
            observations, ``reshape_v0`` to the wrong size).
    """
    env: Any = _Spaces(observation_space, action_space, observation_spaces)
    reasons = []
    for spec in specs:
        try:
            env = _wrap(env, spec)
        except Unsupported as exc:
            reasons.append(str(exc))
    return reasons


def fallback_notice(reasons: Sequence[str]) -> str:
    """The one-line notice for training on per-copy envs instead of the batched core."""
    return (
        "env.wrappers: " + "; ".join(reasons) + ", so spwrap steps per-copy envs instead of "
        "the pack's batched core"
    )


def apply_batched_wrappers(env: BatchedEnv, specs: Sequence[WrapperSpec]) -> BatchedEnv:
    """Wrap a batched core in the batched equivalent of each spec, in order.

    Raises:
        ConfigError: an entry has no batched equivalent (check with
            :func:`batched_unsupported` first and fall back), or does not fit the spaces.
    """
    for spec in specs:
        try:
            env = _wrap(env, spec)
        except Unsupported as exc:
            raise ConfigError(f"env.wrappers cannot run on the batched core: {exc}") from None
    return env


_NOTICED: set[str] = set()


def wrapped_core(
    pack: Any, params: Any, n: int, specs: Sequence[WrapperSpec], notice: bool = True
) -> BatchedEnv | None:
    """The pack's batched core of ``n`` copies wrapped in ``specs``; ``None`` when the pack
    has none, or when a wrapper has no batched equivalent (then, with ``notice``, the
    one-line :func:`fallback_notice` on stderr, once per process: the caller goes on with
    per-copy envs). A core that cannot be made is one :class:`~spwrap.errors.EnvError`."""
    import sys

    from spwrap.env.copies import describe_exception
    from spwrap.errors import EnvError, SpwrapError

    try:
        core = pack.make_batched_env(params, n)
    except SpwrapError:
        raise
    except Exception as exc:
        raise EnvError(
            f"env pack {pack.name!r} could not make its batched core of {n} copies: "
            f"it raised {describe_exception(exc)}"
        ) from exc
    if core is None or not specs:
        return core
    reasons = batched_unsupported(
        specs, core.observation_space, core.action_space, getattr(core, "observation_spaces", None)
    )
    if reasons:
        close = getattr(core, "close", None)
        if callable(close):
            close()
        text = fallback_notice(reasons)
        if notice and text not in _NOTICED:  # once per process, not once per learner
            _NOTICED.add(text)
            print(text, file=sys.stderr, flush=True)
        return None
    return apply_batched_wrappers(core, specs)
