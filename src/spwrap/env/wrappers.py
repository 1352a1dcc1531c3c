"""Env wrappers from the config: SuperSuit wrappers by name, validated before anything starts.

``env.wrappers`` is a list of SuperSuit wrappers and their arguments, applied in order (the
first entry wraps the pack's env, the next wraps that) to every ParallelEnv a run makes::

    env:
      wrappers:
        - {name: frame_stack_v1, stack_size: 4}
        - {name: clip_actions_v0}

On the command line the same list is ``env.wrappers=frame_stack_v1:stack_size=4,clip_actions_v0``
(:func:`parse_wrappers_cli`). Only the wrappers of :data:`WRAPPERS` can be named: SuperSuit
wrappers that apply to a PettingZoo ParallelEnv, take plain values as arguments (no Python
functions, so a run directory's config can never make spwrap run code of its choosing) and
keep a run deterministic. :func:`parse_wrappers` checks names and arguments without an env;
:func:`apply_wrappers` applies the list to an env and turns SuperSuit's assertions about
spaces that do not fit (``normalize_obs_v0`` on unbounded observations) into one-line errors.

Example:
    >>> specs = parse_wrappers("frame_stack_v1:stack_size=3,clip_actions_v0")
    >>> canonical_json(specs)
    '[{"name":"frame_stack_v1","stack_dim":-1,"stack_size":3},{"name":"clip_actions_v0"}]'
"""

from __future__ import annotations

import inspect
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.errors import ConfigError, closest, cut, unknown_name_message

#: Each allowed wrapper and what it does (SuperSuit 3.11; every one applied to mpe2
#: simple_tag passes PettingZoo's ``parallel_api_test``, tests/test_env_wrappers.py). Those
#: marked "needs" apply only to envs whose spaces have that property.
WRAPPERS: dict[str, str] = {
    "frame_stack_v1": "stack the last stack_size observations (zeros before the first)",
    "frame_stack_v2": "stack the last stack_size observations (the first repeated at reset)",
    "delay_observations_v0": "observe what happened delay steps ago (zeros before)",
    "max_observation_v0": "elementwise maximum of the last memory observations",
    "frame_skip_v0": "repeat each action num_frames times, summing rewards",
    "clip_actions_v0": "clip Box actions to the action space (needs Box actions)",
    "scale_actions_v0": "multiply Box actions by scale (needs Box actions)",
    "clip_reward_v0": "clip each reward to [lower_bound, upper_bound]",
    "normalize_obs_v0": "map observations from their bounds to [env_min, env_max] (needs "
    "finite Box bounds)",
    "dtype_v0": "cast observations to dtype",
    "flatten_v0": "flatten observations to 1-D",
    "reshape_v0": "reshape observations to shape",
    "color_reduction_v0": "keep one colour channel of RGB image observations (needs images)",
    "resize_v1": "resize image observations to x_size by y_size (needs images)",
    "pad_observations_v0": "zero-pad every agent's observation to the largest shape",
    "pad_action_space_v0": "pad every agent's action space to the largest one",
    "agent_indicator_v0": "append which agent type observes (needs equal observation "
    "shapes: pad_observations_v0 first)",
    "black_death_v3": "dead agents stay in the env with zero observations",
    "nan_zeros_v0": "replace NaN actions by zeros",
    "nan_noop_v0": "replace NaN actions by no_op_action",
}

#: SuperSuit names that exist but cannot be named in a config, and why.
EXCLUDED: dict[str, str] = {
    "observation_lambda_v0": "it takes Python functions, which a config cannot hold",
    "action_lambda_v1": "it takes Python functions, which a config cannot hold",
    "reward_lambda_v0": "it takes Python functions, which a config cannot hold",
    "sticky_actions_v0": "it reseeds from the OS at every unseeded reset, so a run would "
    "not resume bit-exactly",
    "nan_random_v0": "its random actions come from an unseeded generator, so a run would "
    "not resume bit-exactly",
    "concat_vec_envs_v1": "it makes a vector env, not a ParallelEnv (spwrap vectorises itself)",
    "gym_vec_env_v0": "it makes a vector env, not a ParallelEnv (spwrap vectorises itself)",
    "pettingzoo_env_to_vec_env_v1": "it makes a vector env, not a ParallelEnv",
    "stable_baselines3_vec_env_v0": "it makes a vector env, not a ParallelEnv",
    "stable_baselines_vec_env_v0": "it makes a vector env, not a ParallelEnv",
    "vectorize_aec_env_v0": "it makes a vector env, not a ParallelEnv",
}

_Check = Callable[[Any], bool]


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _is_dtype(x: Any) -> bool:
    try:
        return isinstance(x, str) and np.dtype(x).kind in "biuf"
    except TypeError:
        return False


def _is_skip(x: Any) -> bool:
    if _is_int(x):
        return bool(x >= 1)
    return (
        isinstance(x, (list, tuple))
        and len(x) == 2
        and all(_is_int(v) for v in x)
        and 1 <= x[0] <= x[1]
    )


#: Per argument: (check, what would be accepted). Arguments not listed take any plain value.
ARG_CHECKS: dict[str, tuple[_Check, str]] = {
    "stack_size": (lambda x: _is_int(x) and x >= 1, "an int >= 1"),
    "stack_dim": (lambda x: x in (-1, 0) and not isinstance(x, bool), "-1 or 0"),
    "delay": (lambda x: _is_int(x) and x >= 0, "an int >= 0"),
    "memory": (lambda x: _is_int(x) and x >= 1, "an int >= 1"),
    "num_frames": (_is_skip, "an int >= 1 or [low, high] ints with 1 <= low <= high"),
    "lower_bound": (_is_number, "a finite number"),
    "upper_bound": (_is_number, "a finite number"),
    "env_min": (_is_number, "a finite number"),
    "env_max": (_is_number, "a finite number"),
    "scale": (_is_number, "a finite number"),
    "dtype": (_is_dtype, "a numpy number dtype name such as float32"),
    "shape": (
        lambda x: isinstance(x, (list, tuple)) and len(x) > 0 and all(_is_int(v) for v in x),
        "a list of ints",
    ),
    "x_size": (lambda x: _is_int(x) and x >= 1, "an int >= 1"),
    "y_size": (lambda x: _is_int(x) and x >= 1, "an int >= 1"),
    "linear_interp": (lambda x: isinstance(x, bool), "true or false"),
    "mode": (lambda x: x in ("full", "R", "G", "B"), "one of full, R, G, B"),
    "type_only": (lambda x: isinstance(x, bool), "true or false"),
}


@dataclass(frozen=True)
class WrapperSpec:
    """One validated entry of ``env.wrappers``: a wrapper name and all its arguments.

    ``args`` holds every argument of the wrapper, the defaults filled in, so two specs that
    build the same env compare (and hash, :func:`canonical_json`) equal.

    Attributes:
        name: a key of :data:`WRAPPERS`.
        args: argument name -> plain value (int, float, str, bool, None or a list of those).
    """

    name: str
    args: Mapping[str, Any] = field(default_factory=dict)

    def __hash__(self) -> int:
        return hash(json.dumps(self.as_dict(), sort_keys=True))

    def as_dict(self) -> dict[str, Any]:
        """The config form, ``{"name": ..., **args}`` (lists, not tuples)."""
        return {"name": self.name, **{k: _plain(v) for k, v in self.args.items()}}

    def call_args(self) -> dict[str, Any]:
        """The arguments as SuperSuit wants them (lists become tuples)."""
        return {k: tuple(v) if isinstance(v, list) else v for k, v in self.args.items()}


def wrapper_function(name: str) -> Callable[..., Any]:
    """The SuperSuit callable of an allowed wrapper name."""
    import supersuit

    fn: Callable[..., Any] = getattr(supersuit, name)
    return fn


def wrapper_signature(name: str) -> inspect.Signature:
    """The signature of a wrapper's arguments after the env, as SuperSuit defines them.

    ``frame_skip_v0`` and ``black_death_v3`` dispatch to a class per env kind
    (``WrapperChooser``); their signature is that of the ParallelEnv class.
    """
    fn = wrapper_function(name)
    target = getattr(fn, "parallel_wrapper", None) or getattr(fn, "aec_wrapper", None) or fn
    params = list(inspect.signature(target).parameters.values())[1:]  # drop env
    return inspect.Signature(params)


def format_signature(name: str) -> str:
    """``frame_stack_v1(stack_size=4, stack_dim=-1)``: how a wrapper is called in a config."""
    return f"{name}{wrapper_signature(name)}"


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, (list, tuple)) else value


def _check_plain(name: str, key: str, value: Any) -> None:
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_plain(name, key, v)
    elif value is not None and not isinstance(value, (bool, int, float, str)):
        raise ConfigError(
            f"{name}: argument {key} must be a plain value (number, string, bool, null or a"
            f" list of them), got {type(value).__name__}; signature: {format_signature(name)}"
        )
    elif isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(
            f"{name}: argument {key} must be a finite number, got {value!r}; "
            f"signature: {format_signature(name)}"
        )


def make_spec(name: Any, args: Mapping[str, Any] | None = None) -> WrapperSpec:
    """Validate one wrapper name and its arguments into a :class:`WrapperSpec`.

    Raises:
        ConfigError: an unknown or excluded name, an argument the wrapper does not take, a
            missing required argument, or a value of the wrong kind; one line each.
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(
            f"an env wrapper needs a name, got {name!r}; available: {', '.join(WRAPPERS)}"
        )
    if name in EXCLUDED:
        raise ConfigError(
            f"env wrapper {name!r} cannot be used from a config: {EXCLUDED[name]}; "
            f"available: {', '.join(WRAPPERS)}"
        )
    if name not in WRAPPERS:
        raise ConfigError(unknown_name_message("env wrapper", name, WRAPPERS))
    args = dict(args or {})
    sig = wrapper_signature(name)
    for key in args:
        if key not in sig.parameters:
            close = closest(str(key), sig.parameters, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"{name} has no argument {key!r}{hint}; signature: {format_signature(name)}"
            )
    try:
        bound = sig.bind(**args)
    except TypeError:
        missing = [
            p.name
            for p in sig.parameters.values()
            if p.default is inspect.Parameter.empty and p.name not in args
        ]
        raise ConfigError(
            f"{name} needs argument {', '.join(missing)}; signature: {format_signature(name)}"
        ) from None
    bound.apply_defaults()
    for key, value in bound.arguments.items():
        _check_plain(name, key, value)
        check = ARG_CHECKS.get(key)
        if check is not None and not check[0](value):
            raise ConfigError(
                f"{name}: {key} must be {check[1]}, got {value!r}; "
                f"signature: {format_signature(name)}"
            )
    got = bound.arguments
    for lo, hi in (("lower_bound", "upper_bound"), ("env_min", "env_max")):
        if lo in got and hi in got and got[lo] > got[hi]:
            raise ConfigError(
                f"{name}: {lo}={got[lo]} is above {hi}={got[hi]}; give {lo} <= {hi}; "
                f"signature: {format_signature(name)}"
            )
    return WrapperSpec(name, {k: _plain(v) for k, v in bound.arguments.items()})


def parse_wrappers(value: Any) -> list[WrapperSpec]:
    """Validate ``env.wrappers`` in any of its forms into a list of :class:`WrapperSpec`.

    Accepted: ``None`` or ``[]`` (no wrappers), the CLI string (:func:`parse_wrappers_cli`),
    or a list whose entries are ``{"name": ..., **args}`` maps, bare names, or
    :class:`WrapperSpec` objects.

    Raises:
        ConfigError: the value has another form, or an entry is invalid (:func:`make_spec`).
    """
    if value is None:
        return []
    if isinstance(value, str):
        return parse_wrappers_cli(value)
    if not isinstance(value, (list, tuple)):
        raise ConfigError(
            f"env.wrappers must be a list such as [{{name: frame_stack_v1, stack_size: 4}}]"
            f" or NAME:ARG=VALUE,NAME, got {type(value).__name__} {value!r}"
        )
    specs = []
    for entry in value:
        if isinstance(entry, WrapperSpec):
            specs.append(make_spec(entry.name, entry.args))
        elif isinstance(entry, str):
            specs.append(make_spec(entry))
        elif isinstance(entry, Mapping):
            args = dict(entry)
            specs.append(make_spec(args.pop("name", None), args))
        else:
            raise ConfigError(
                f"an env.wrappers entry must be a name or a map with a name key such as "
                f"{{name: frame_stack_v1, stack_size: 4}}, got {entry!r}"
            )
    return specs


def _split_top(text: str) -> list[str]:
    """Split at commas that are not inside brackets (``shape=[4,6]`` stays whole)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def _cli_value(text: str) -> Any:
    from spwrap.config.files import load_yaml_text

    try:
        return load_yaml_text(text, "the value") if text.strip() else ""
    except ConfigError as exc:
        if "refused" in str(exc):
            raise ConfigError(f"env.wrappers value {cut(text)}: {exc}") from None
        return text


def parse_wrappers_cli(text: str) -> list[WrapperSpec]:
    """The CLI form of ``env.wrappers``: ``NAME[:ARG=VALUE],ARG=VALUE,...,NAME,...``.

    Entries are separated by commas; ``NAME:ARG=VALUE`` starts a wrapper with its first
    argument, and a following ``ARG=VALUE`` (no colon) adds another argument to it. Values
    are read as YAML scalars or flow lists (``4``, ``0.5``, ``true``, ``float32``,
    ``[4,6]``). A list in YAML or JSON form (``[{name: ...}]``) is accepted too.

    Example:
        >>> specs = parse_wrappers_cli("clip_reward_v0:lower_bound=-2,upper_bound=2,flatten_v0")
        >>> [s.as_dict() for s in specs]
        [{'name': 'clip_reward_v0', 'lower_bound': -2, 'upper_bound': 2}, {'name': 'flatten_v0'}]

    Raises:
        ConfigError: a malformed entry, or an invalid wrapper (:func:`make_spec`).
    """
    text = text.strip()
    if not text:
        return []
    if text[0] in "[{":
        from spwrap.config.files import load_yaml_text

        data = load_yaml_text(text, f"env.wrappers {cut(text)}")
        return parse_wrappers([data] if isinstance(data, dict) else data)
    entries: list[tuple[str, dict[str, Any]]] = []
    for token in _split_top(text):
        head, colon, rest = token.partition(":")
        if not colon and "=" not in token:
            name, arg = token, ""
        elif colon and "=" not in head:
            name, arg = head.strip(), rest
        else:
            name, arg = "", token
        if name:
            entries.append((name, {}))
        elif not entries:
            raise ConfigError(
                f"env.wrappers {text!r} starts with an argument {token!r}; expected "
                f"NAME:ARG=VALUE,NAME (for example frame_stack_v1:stack_size=4,clip_actions_v0)"
            )
        if arg:
            key, eq, val = arg.partition("=")
            if not eq or not key.strip():
                raise ConfigError(
                    f"env.wrappers: expected ARG=VALUE after {entries[-1][0]}:, got {arg!r} "
                    f"(for example frame_stack_v1:stack_size=4)"
                )
            entries[-1][1][key.strip()] = _cli_value(val)
    return [make_spec(name, args) for name, args in entries]


def format_wrappers_cli(specs: Sequence[WrapperSpec]) -> str:
    """The CLI form of ``specs``; :func:`parse_wrappers_cli` reads it back to equal specs."""
    out = []
    for spec in specs:
        args = [f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in spec.as_dict().items()]
        args = args[1:]  # the name
        out.append(spec.name + (":" + ",".join(args) if args else ""))
    return ",".join(out)


def canonical_json(specs: Sequence[WrapperSpec]) -> str:
    """One stable string for a wrapper list, for run identity and match-cache keys.

    Keys are sorted inside each entry, the list keeps its order (the order of wrapping
    matters), and defaults are filled in (:func:`make_spec`), so ``frame_stack_v1`` and
    ``frame_stack_v1:stack_size=4`` give the same string. No wrappers gives ``[]``.
    """
    return json.dumps(
        [s.as_dict() for s in specs], sort_keys=True, separators=(",", ":"), allow_nan=False
    )


#: wrappers that work on Box actions only (clip_actions_v0 would fail at the first step)
_BOX_ACTIONS = ("clip_actions_v0", "scale_actions_v0")


def _need_box_actions(env: ParallelEnv, name: str) -> None:
    for agent in env.possible_agents:
        space = env.action_space(agent)
        if not isinstance(space, gym.spaces.Box):
            raise ConfigError(
                f"env wrapper {name} does not fit this env: it needs Box actions, but "
                f"{agent} has {space} ({WRAPPERS[name]})"
            )


#: Most bytes the frames one wrapper keeps (``frame_stack``'s ``stack_size``, ``delay``'s
#: queue, ``max_observation``'s ``memory``) may take in one env copy: checked from the
#: env's observation spaces before the wrapper allocates anything.
MAX_WINDOW_BYTES = 1 << 30
_WINDOWS = {"stack_size": 1, "delay": 1, "memory": 1}


def _check_window(env: ParallelEnv, spec: WrapperSpec) -> None:
    """Refuse a wrapper whose kept frames would not fit :data:`MAX_WINDOW_BYTES`."""
    k = max((int(v) for a, v in spec.args.items() if a in _WINDOWS and _is_int(v)), default=0)
    if k <= 1:
        return
    frame = 0
    for agent in env.possible_agents:
        space = env.observation_space(agent)
        shape = getattr(space, "shape", None) or ()
        itemsize = getattr(getattr(space, "dtype", None), "itemsize", 8) or 8
        frame += math.prod(int(d) for d in shape) * itemsize
    need = frame * (k + 1)  # the kept frames and the stacked observation
    if need > MAX_WINDOW_BYTES:
        raise ConfigError(
            f"env wrapper {spec.name} keeps {k} frames of {frame} bytes (every agent's "
            f"observation) in each env copy, about {need / (1 << 30):.1f} GiB, more than "
            f"{MAX_WINDOW_BYTES >> 20} MiB: lower "
            + ", ".join(a for a in spec.args if a in _WINDOWS)
        )


def _spaces_of(env: ParallelEnv) -> str:
    """SuperSuit's check failed without a message: say what the env has."""
    agent = next(iter(env.possible_agents), None)
    if agent is None:
        return "the env has no agents"
    return (
        f"its check of the spaces failed ({agent} observes {env.observation_space(agent)} "
        f"and acts in {env.action_space(agent)})"
    )


def apply_wrappers(env: ParallelEnv, specs: Sequence[WrapperSpec]) -> ParallelEnv:
    """Wrap ``env`` in each wrapper of ``specs``, in order; returns the outermost env.

    Raises:
        ConfigError: a wrapper does not fit the env's spaces (SuperSuit's reason, one line).
    """
    for spec in specs:
        fn = wrapper_function(spec.name)
        if spec.name in _BOX_ACTIONS:
            _need_box_actions(env, spec.name)
        _check_window(env, spec)
        try:
            wrapped = fn(env, **spec.call_args())
            for agent in getattr(wrapped, "possible_agents", []):  # spaces are built lazily
                wrapped.observation_space(agent)
                wrapped.action_space(agent)
        except (AssertionError, ValueError, TypeError, AttributeError) as exc:
            reason = " ".join(str(exc).split()) or _spaces_of(env)
            raise ConfigError(
                f"env wrapper {spec.name} does not fit this env: {reason} ({WRAPPERS[spec.name]})"
            ) from None
        if not isinstance(wrapped, ParallelEnv):
            raise ConfigError(f"env wrapper {spec.name} did not return a ParallelEnv")
        env = wrapped
    return env
