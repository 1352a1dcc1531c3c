"""How a run directory names an env made by a user's Python function.

A run directory is data: evaluation commands rebuild its env from ``config.yaml`` and may
import only the module it names and call only an env factory in it (the ``pettingzoo`` env
pack's contract: a :class:`pettingzoo.ParallelEnv` subclass, or a function named
``parallel_env`` or ``env``). So ``SelfPlayWrapper(env_fn)`` and ``api.run(env_fn=...)``
record ``env_fn`` as ``env=pettingzoo env.module=MODULE:NAME env.kwargs={...}``, and accept
only an ``env_fn`` that this names exactly:

- a module-level function named ``parallel_env`` or ``env``, or a ``ParallelEnv`` subclass,
  found under its own name in an importable module (``mpe2.simple_tag_v4.parallel_env``,
  ``my_pkg.envs.PursuitEnv``);
- ``functools.partial`` of one of those with keyword arguments that JSON can hold
  (``partial(simple_tag_v4.parallel_env, num_obstacles=0, continuous_actions=True)``).

A lambda, a nested function or any other name is refused at construction with one line
saying what would be accepted. A factory defined in the script being run (``__main__``) is
recorded under the module name it was run as with ``python -m pkg.mod``; a script run by
path (``python train.py``) has no name another process can import, so it is refused with a
message saying to move the factory into a module or run the script with ``python -m``.
"""

from __future__ import annotations

import functools
import inspect
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pettingzoo import ParallelEnv

from spwrap.errors import ConfigError

#: Function names the ``pettingzoo`` pack calls (PettingZoo's conventions).
FACTORY_NAMES = ("parallel_env", "env")

_ACCEPTED = (
    "pass a module-level function named parallel_env or env, a pettingzoo.ParallelEnv "
    "subclass, or functools.partial of one with keyword arguments (for example "
    "partial(mpe2.simple_tag_v4.parallel_env, num_obstacles=0))"
)


@dataclass(frozen=True)
class EnvRef:
    """An env factory as a run's config records it.

    Attributes:
        module: ``MODULE:NAME``, the value of ``env.module``.
        kwargs: the factory's keyword arguments, the value of ``env.kwargs``.
    """

    module: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def config(self) -> dict[str, Any]:
        """The ``env`` section of a run's config."""
        return {"name": "pettingzoo", "module": self.module, "kwargs": dict(self.kwargs)}


def _unwrap(env_fn: Any) -> tuple[Any, dict[str, Any]]:
    kwargs: dict[str, Any] = {}
    fn = env_fn
    while isinstance(fn, functools.partial):
        if fn.args:
            raise ConfigError(
                f"env_fn is functools.partial with positional arguments {fn.args!r}: give "
                f"them as keyword arguments, so the run's config can record them"
            )
        kwargs = {**fn.keywords, **kwargs}
        fn = fn.func
    return fn, kwargs


def _main_name() -> str | None:
    """The importable name of the script being run (``python -m pkg.mod``), if it has one."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = getattr(spec, "name", None)
    return str(name) if name and name != "__main__" else None


def _places(fn: Any) -> list[tuple[str, str]]:
    """Every ``(module, attribute)`` of an imported module under which ``fn`` is an env
    factory the ``pettingzoo`` pack would call, the shortest public module name first."""
    names = FACTORY_NAMES if inspect.isfunction(fn) else (fn.__name__, *FACTORY_NAMES)
    found = set()
    main = sys.modules.get("__main__")
    for modname, module in list(sys.modules.items()):
        space = getattr(module, "__dict__", None)
        if not isinstance(space, dict):
            continue
        for attr in names:
            if space.get(attr) is fn:
                if module is main:  # also under aliases such as multiprocessing's __mp_main__
                    name = _main_name()
                    if name is None:
                        continue
                    modname = name
                found.add((modname, attr))
    private = lambda m: any(p.startswith("_") for p in m.split("."))  # noqa: E731
    return sorted(found, key=lambda p: (private(p[0]), len(p[0]), p))


def _why_not(fn: Any) -> str:
    name = getattr(fn, "__name__", "")
    qual = getattr(fn, "__qualname__", name)
    if name == "<lambda>":
        return f"env_fn is a lambda, which a run's config cannot name; {_ACCEPTED}"
    if getattr(fn, "__module__", None) == "__main__" and _main_name() is None:
        return (
            f"env_fn {qual!r} is defined in the script being run (__main__), which the "
            f"evaluation commands cannot import to rebuild the env: move it into a module "
            f"(named parallel_env or env), or run the script with python -m MODULE"
        )
    if "<locals>" in qual:
        return f"env_fn {qual!r} is defined inside a function; {_ACCEPTED}"
    if inspect.isfunction(fn) and name not in FACTORY_NAMES:
        return (
            f"env_fn {qual!r} is not named parallel_env or env: a run directory may lead "
            f"only to an env factory (the pettingzoo pack's contract); rename it, or "
            f"{_ACCEPTED}"
        )
    return f"env_fn {qual!r} is not found at the top level of an imported module; {_ACCEPTED}"


def env_ref(env_fn: Callable[..., Any]) -> EnvRef:
    """The :class:`EnvRef` that rebuilds ``env_fn``'s env in any process, or a
    :class:`~spwrap.errors.ConfigError` saying why ``env_fn`` cannot be recorded.

    Example:
        >>> env_ref(partial(simple_tag_v4.parallel_env, num_obstacles=0))  # doctest: +SKIP
        EnvRef(module='mpe2.simple_tag_v4:parallel_env', kwargs={'num_obstacles': 0})
    """
    fn, kwargs = _unwrap(env_fn)
    if isinstance(fn, type):
        if not issubclass(fn, ParallelEnv):
            raise ConfigError(
                f"env_fn {fn.__qualname__} is not a ParallelEnv subclass; {_ACCEPTED}"
            )
    elif not inspect.isfunction(fn):
        raise ConfigError(f"env_fn {fn!r} is not a function or a class; {_ACCEPTED}")
    places = _places(fn)
    if not places:
        raise ConfigError(_why_not(fn))
    modname, attr = places[0]
    try:
        text = json.dumps(kwargs, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"env_fn's keyword arguments cannot be recorded in the run's config ({exc}): "
            f"give numbers, strings, booleans, lists or mappings"
        ) from None
    if json.loads(text) != kwargs:
        raise ConfigError(
            f"env_fn's keyword arguments {kwargs!r} change when written as JSON (tuples, "
            f"non-string keys): give lists and string keys"
        )
    return EnvRef(f"{modname}:{attr}", kwargs)
