"""How a run directory names an env made by a user's Python function.

Training takes any callable that returns a :class:`pettingzoo.ParallelEnv`
(``SelfPlayWrapper(env_fn, ...)``, ``api.run(env_fn=...)``): a lambda, a function of the
script, ``functools.partial``, a class. In the process that trains, that callable makes every
env. The run's ``config.yaml`` also records a *reference* to it,
``env=pettingzoo env.module=MODULE:NAME env.kwargs={...}``, so that another process
(``spwrap tournament``, ``gauntlet``, ``report``, ``play``) can rebuild the env by name. A
run directory is data, so the ``pettingzoo`` pack calls a recorded name only when it passes
:func:`factory_problem`, checked before anything is called:

- **an env factory by PettingZoo's conventions** anywhere: a Python function named
  ``parallel_env`` or ``env`` (``mpe2.simple_tag_v4:parallel_env``), or a ``ParallelEnv``
  subclass (``my_pkg.envs:PursuitEnv``);
- **or a function of the user's own module under any name** (``myenvs:make_env``): a plain
  Python function (never a builtin such as ``os.system`` or ``eval``) defined at the top level
  of that very module (its ``__module__`` and ``__qualname__`` are the recorded ones, so a
  re-export such as ``from subprocess import run`` is refused), in a module that is neither
  part of Python's standard library nor of any installed distribution (so
  ``subprocess:run``, ``shutil:rmtree`` or a function of an installed package are refused,
  whatever their name): a file of the user's, importable from ``PYTHONPATH`` or the current
  folder. What it returns is checked to be a ParallelEnv before it is used.

``functools.partial`` of either is recorded with its keyword arguments (JSON values). A
factory with no such name (a lambda, a nested function, a function of a script run by path,
``python train.py``, which another process cannot import; an installed package's function
under another name) is not recorded: ``env.unnamed`` in ``config.yaml`` says why (and a
:class:`UnnamedEnvWarning` when the run is made), and the evaluation commands on that run
refuse in one line that names the fix (``env_fn=`` to the ``spwrap.api`` function, or
``env.module=MODULE:NAME`` on the command line). A script run as ``python -m train`` records
its functions as ``train:NAME``.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import inspect
import json
import os
import sys
import sysconfig
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from pettingzoo import ParallelEnv

from spwrap.errors import ConfigError, EnvError
from spwrap.plugins.envpack import EnvPack, ScriptedFactory

if TYPE_CHECKING:
    from spwrap.config.schema import ResolvedConfig
    from spwrap.env.teams import EpisodeResult, TeamSpec

#: Function names the ``pettingzoo`` pack calls wherever they are (PettingZoo's conventions).
FACTORY_NAMES = ("parallel_env", "env")


class UnnamedEnvWarning(UserWarning):
    """A run was made with an env factory it cannot record by name (see :mod:`.envref`)."""


@dataclass(frozen=True)
class EnvRef:
    """An env factory as a run's config records it.

    Attributes:
        module: ``MODULE:NAME``, the value of ``env.module`` (``""`` when unnamed).
        kwargs: the factory's keyword arguments, the value of ``env.kwargs``.
        unnamed: why the factory has no reference (``""`` when it has one).
    """

    module: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    unnamed: str = ""

    def config(self) -> dict[str, Any]:
        """The ``env`` section of a run's config."""
        out = {"name": "pettingzoo", "module": self.module, "kwargs": dict(self.kwargs)}
        if self.unnamed:
            out["unnamed"] = self.unnamed
        return out


def unnamed_message(why: str) -> str:
    """The one-line refusal of a command that must rebuild an unrecorded env."""
    return (
        f"this run's env factory has no importable name ({why}), so spwrap cannot rebuild "
        f"its env: pass env_fn= to the spwrap.api function of this command (e.g. "
        f"spwrap.api.tournament(RUN, env_fn=make_env); SelfPlayWrapper.open(RUN, "
        f"env_fn=make_env)) or give env.module=MODULE:NAME on the command line"
    )


# --- the rule: what a recorded name may lead to -----------------------------------------
def _install_dirs() -> list[Path]:
    keys = ("stdlib", "platstdlib", "purelib", "platlib")
    paths = sysconfig.get_paths()
    return [Path(paths[k]).resolve() for k in keys if k in paths]


def _installed(top: str) -> str | None:
    """The distribution (or ``"the standard library"``) a top-level module belongs to."""
    if top in sys.stdlib_module_names or top in sys.builtin_module_names:
        return "the standard library"
    dists = importlib.metadata.packages_distributions().get(top)
    return f"the installed package {dists[0]}" if dists else None


def own_module_problem(modname: str, origin: str | None) -> str | None:
    """Why ``modname`` (its source file ``origin``) is not a user's own module, or ``None``.

    A user's own module is a Python source file outside the interpreter's install folders
    that belongs to no installed distribution: what a crafted run cannot expect to find.
    """
    where = _installed(modname.partition(".")[0])
    if where is not None:
        return f"{modname} is part of {where}"
    if not origin or not origin.endswith(".py"):
        return f"{modname} is not a Python source file"
    path = Path(origin).resolve()
    for d in _install_dirs():
        if path.is_relative_to(d):
            return f"{modname} is installed under {d}"
    return None


def factory_problem(
    modname: str, attr: str, obj: Any, origin: str | None, running_as: str | None = None
) -> str | None:
    """Why ``modname:attr`` (the object ``obj``, its module's file ``origin``) may not be
    called as an env factory, or ``None`` when it may (the two rules of :mod:`.envref`).
    ``running_as`` is the module's name in this process when it differs (``__main__`` for
    the script run as ``python -m modname``)."""
    if isinstance(obj, type):
        if issubclass(obj, ParallelEnv):
            return None
        return f"{modname}.{attr} is a class but not a pettingzoo.ParallelEnv subclass"
    if not inspect.isfunction(obj):  # builtins (os.system, eval), objects, methods
        return f"{modname}.{attr} is not a Python function or a ParallelEnv subclass"
    if attr in FACTORY_NAMES:
        return None
    if obj.__module__ != (running_as or modname) or obj.__qualname__ != attr:
        return (
            f"{modname}.{attr} is {obj.__module__}.{obj.__qualname__}, defined elsewhere: "
            f"only a function defined at the top level of its own module is called"
        )
    why = own_module_problem(modname, origin)
    if why is not None:
        return (
            f"{modname}.{attr} is not named parallel_env or env and {why}: a function under "
            f"another name is called only from a module of your own"
        )
    return None


def resolve_factory(spec: str) -> Callable[..., Any]:
    """The env factory ``spec`` (``MODULE`` for its ``parallel_env``, or ``MODULE:NAME``)
    names, checked by :func:`factory_problem` before anything is called.

    Raises:
        ConfigError: one line: not a module path, not importable, or not an env factory
            (``os:system``, ``builtins:eval``, ``subprocess:run``, a re-export).
    """
    modname, sep, attr = spec.partition(":")
    if not modname or (sep and not attr) or not all(p.isidentifier() for p in modname.split(".")):
        raise ConfigError(
            f"env.module={spec!r} is not a module path: give MODULE or "
            f"MODULE:NAME (for example mpe2.simple_tag_v4 or myenvs:make_env)"
        )
    if sep and not attr.isidentifier():
        raise ConfigError(f"env.module={spec!r}: {attr!r} is not a name in {modname}")
    try:
        module = importlib.import_module(modname)
    except ImportError as exc:
        raise ConfigError(f"env.module={spec!r} cannot be imported: {exc}") from None
    name = attr or "parallel_env"
    factory = getattr(module, name, None)
    if factory is None:
        raise ConfigError(
            f"env.module={spec!r}: {modname} has no {name!r}; give {modname}:NAME with a "
            f"ParallelEnv subclass or an env factory function"
        )
    why = factory_problem(modname, name, factory, getattr(module, "__file__", None))
    if why is not None:
        raise ConfigError(f"env.module={spec!r} is not an env factory spwrap may call: {why}")
    return factory


def checked_env(env: Any, what: str) -> ParallelEnv:
    """``env`` if it is a PettingZoo ParallelEnv, else a one-line :class:`ConfigError`."""
    if not isinstance(env, ParallelEnv) and not hasattr(env, "possible_agents"):
        raise ConfigError(f"{what} returned {type(env).__name__}, not a PettingZoo ParallelEnv")
    return env


# --- recording: the reference of a factory, if it has one --------------------------------
def _unwrap(env_fn: Any) -> tuple[Any, dict[str, Any], tuple[Any, ...]]:
    kwargs: dict[str, Any] = {}
    args: tuple[Any, ...] = ()
    fn = env_fn
    while isinstance(fn, functools.partial):
        args = (*fn.args, *args)
        kwargs = {**fn.keywords, **kwargs}
        fn = fn.func
    return fn, kwargs, args


def _main_name() -> str | None:
    """The importable name of the script being run (``python -m pkg.mod``), if it has one."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = getattr(spec, "name", None)
    return str(name) if name and name != "__main__" else None


def _places(fn: Any) -> list[tuple[str, str]]:
    """Every ``(module, attribute)`` of an imported module under which ``fn`` is an env
    factory by PettingZoo's conventions, the shortest public module name first."""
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


def _own_place(fn: Any) -> tuple[str | None, str]:
    """``(MODULE:NAME, "")`` for a function at the top level of the user's own module, else
    ``(None, why not)``."""
    name = getattr(fn, "__name__", "")
    qual = getattr(fn, "__qualname__", name)
    modname = getattr(fn, "__module__", None)
    if name == "<lambda>":
        return None, f"env_fn is a lambda of {modname}"
    if "<locals>" in qual:
        return None, f"env_fn {qual!r} is defined inside a function"
    module = sys.modules.get(modname or "")
    running_as = modname
    if modname == "__main__":
        modname = _main_name()
        if modname is None:
            script = getattr(module, "__file__", None) or "the script being run"
            return None, (
                f"env_fn {qual!r} is defined in {Path(script).name} run by path (__main__), "
                f"which another process cannot import; move it into a module of its own or "
                f"run the script with python -m MODULE"
            )
    if module is None or modname is None or getattr(module, qual, None) is not fn:
        return None, f"env_fn {qual!r} is not found under its name in module {modname}"
    why = factory_problem(modname, qual, fn, getattr(module, "__file__", None), running_as)
    return (None, f"env_fn: {why}") if why else (f"{modname}:{qual}", "")


def _recordable(kwargs: dict[str, Any]) -> str:
    try:
        text = json.dumps(kwargs, sort_keys=True)
    except (TypeError, ValueError) as exc:
        return f"env_fn's keyword arguments are not JSON ({exc})"
    if json.loads(text) != kwargs:
        return "env_fn's keyword arguments change when written as JSON (tuples, non-string keys)"
    return ""


def env_ref(env_fn: Callable[..., Any]) -> EnvRef:
    """The :class:`EnvRef` of ``env_fn``: the name another process rebuilds its env by, or,
    when it has none, ``unnamed`` saying why (the run still trains with ``env_fn``).

    Raises:
        ConfigError: ``env_fn`` is not callable.

    Example:
        >>> env_ref(partial(simple_tag_v4.parallel_env, num_obstacles=0))  # doctest: +SKIP
        EnvRef(module='mpe2.simple_tag_v4:parallel_env', kwargs={'num_obstacles': 0})
        >>> env_ref(lambda: simple_tag_v4.parallel_env()).unnamed  # doctest: +SKIP
        'env_fn is a lambda of __main__'
    """
    if not callable(env_fn):
        raise ConfigError(
            f"env_fn must be a callable that returns a PettingZoo ParallelEnv; got "
            f"{type(env_fn).__name__}"
        )
    fn, kwargs, args = _unwrap(env_fn)
    if args:
        return EnvRef("", unnamed="env_fn is functools.partial with positional arguments")
    bad = _recordable(kwargs)
    if bad:
        return EnvRef("", unnamed=bad)
    if (isinstance(fn, type) and issubclass(fn, ParallelEnv)) or inspect.isfunction(fn):
        places = _places(fn)
        if places:
            modname, attr = places[0]
            return EnvRef(f"{modname}:{attr}", kwargs)
    if not inspect.isfunction(fn):
        what = fn.__qualname__ if isinstance(fn, type) else repr(fn)
        return EnvRef(
            "", unnamed=f"env_fn {what} is not a Python function or a ParallelEnv subclass"
        )
    ref, why = _own_place(fn)
    return EnvRef(ref, kwargs) if ref else EnvRef("", unnamed=why)


def record(env_fn: Callable[..., Any]) -> EnvRef:
    """:func:`env_ref`, with a :class:`UnnamedEnvWarning` when ``env_fn`` has no name."""
    ref = env_ref(env_fn)
    if ref.unnamed:
        warnings.warn(
            f"{ref.unnamed}: the run records no env reference (env.unnamed in config.yaml); "
            f"it trains here, but spwrap tournament, gauntlet, report and play on it need "
            f"env_fn= (spwrap.api) or env.module=MODULE:NAME",
            UnnamedEnvWarning,
            stacklevel=3,
        )
    return ref


# --- this process: the env_fn that makes a run's envs -----------------------------------
class FactoryPack(EnvPack):
    """The ``pettingzoo`` pack of a run whose envs this process makes with the user's
    ``env_fn`` (the run's ``env.module`` is not imported, ``env.kwargs`` are ``env_fn``'s)."""

    name: ClassVar[str] = "pettingzoo"

    def __init__(self, base: EnvPack, env_fn: Callable[..., Any]) -> None:
        self.base = base
        self.env_fn = env_fn

    def make_env(self, params: Any, render_mode: str | None = None) -> ParallelEnv:
        what = f"env_fn {getattr(self.env_fn, '__qualname__', repr(self.env_fn))}"
        if render_mode is None:
            return checked_env(self.env_fn(), what)
        try:
            env = self.env_fn(render_mode=render_mode)
        except TypeError as exc:
            raise EnvError(
                f"{what} takes no render_mode keyword ({exc}): give it one "
                f"(def make_env(render_mode=None): ...) to render the env"
            ) from None
        return checked_env(env, what)

    def team_spec(self, params: Any) -> TeamSpec:
        return self.base.team_spec(params)

    def outcome(self, result: EpisodeResult) -> str | None:
        return self.base.outcome(result)

    def scripted_opponents(self, params: Any) -> dict[str, ScriptedFactory]:
        return {}


def with_factory(cfg: ResolvedConfig, env_fn: Callable[..., Any] | None) -> ResolvedConfig:
    """``cfg`` whose env pack makes every env with ``env_fn`` (``cfg`` when it is ``None``)."""
    if env_fn is None:
        return cfg
    if cfg.env.name != "pettingzoo":
        raise ConfigError(
            f"env_fn makes an env=pettingzoo run's envs; this run's env is {cfg.env.name!r}"
        )
    base = cfg.env.item.base if isinstance(cfg.env.item, FactoryPack) else cfg.env.item
    env = dataclasses.replace(cfg.env, item=FactoryPack(base, env_fn))
    return dataclasses.replace(cfg, env=env)


_SUPPLIED: dict[str, Callable[..., Any]] = {}


def _key(run_dir: str | Path) -> str:
    return os.path.realpath(run_dir)


@contextmanager
def supplied(run_dirs: Iterable[str | Path], env_fn: Callable[..., Any] | None) -> Iterator[None]:
    """While inside, every run of ``run_dirs`` opened in this process
    (:func:`~spwrap.storage.run_reader.open_run_config`) makes its envs with ``env_fn``."""
    if env_fn is None:
        yield
        return
    if not callable(env_fn):
        raise ConfigError(f"env_fn must be callable; got {type(env_fn).__name__}")
    keys = [_key(d) for d in run_dirs]
    old = {k: _SUPPLIED.get(k) for k in keys}
    _SUPPLIED.update(dict.fromkeys(keys, env_fn))
    try:
        yield
    finally:
        for k, fn in old.items():
            if fn is None:
                _SUPPLIED.pop(k, None)
            else:
                _SUPPLIED[k] = fn


def supply(run_dir: str | Path, env_fn: Callable[..., Any] | None) -> None:
    """:func:`supplied` without an end (until :func:`withdraw`): a wrapper's run."""
    if env_fn is not None:
        _SUPPLIED[_key(run_dir)] = env_fn


def withdraw(run_dir: str | Path) -> None:
    _SUPPLIED.pop(_key(run_dir), None)


def apply_supplied(cfg: ResolvedConfig) -> ResolvedConfig:
    """``cfg`` with the env_fn supplied for its run in this process, if any."""
    env_fn = _SUPPLIED.get(_key(cfg.run_dir))
    return with_factory(cfg, env_fn) if env_fn is not None else cfg
