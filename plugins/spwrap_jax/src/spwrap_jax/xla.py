"""JAX's process settings for ``ppo_jax``: XLA's CPU threads and the platform, set before
the process starts its first XLA backend, and JAX imported with them.

XLA reads ``XLA_FLAGS`` once, when the process starts its first backend; after that its
threads cannot change. XLA's CPU results are deterministic for a fixed setting, so the
setting is the run's ``threads`` key (as torch's threads are for SB3's learners):

- ``threads=1`` (the default): ``--xla_cpu_multi_thread_eigen=false
  intra_op_parallelism_threads=1``, every XLA op on the calling thread;
- ``threads>1``: XLA's own pool (it has no flag for a count: it uses the cores the process
  may run on, so the bits may differ between machines with different cores).

``JAX_PLATFORMS=cpu`` unless the user set it (JAX does not probe for accelerators), and
float32 throughout (``jax_enable_x64`` off). A later run in the same process that asks
for another thread count gets a one-line :class:`~spwrap.errors.ConfigError`: it needs a
process of its own (``spwrap run`` starts one).

This module is light: it never imports JAX (:mod:`spwrap_jax.runtime` does, after it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

from spwrap.errors import ConfigError

#: XLA threads of a process whose learner is made without a run (``check_backend``, a
#: user's own loop): the run config's default ``threads``.
DEFAULT_THREADS = 1
#: The ``XLA_FLAGS`` tokens that this module sets (any earlier value of them is replaced).
_OURS = ("--xla_cpu_multi_thread_eigen", "intra_op_parallelism_threads")

_threads: int | None = None  # what this process's XLA runs (or will run) with


def xla_flags(current: str, threads: int) -> str:
    """``current`` (the user's ``XLA_FLAGS``) with the thread tokens for ``threads``.

    Example:
        >>> xla_flags("--xla_dump_to=/tmp/x", 1)
        '--xla_dump_to=/tmp/x --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1'
        >>> xla_flags("--xla_cpu_multi_thread_eigen=false", 2)
        ''
    """
    tokens = [t for t in current.split() if not t.startswith(_OURS)]
    if threads == 1:
        tokens += ["--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1"]
    return " ".join(tokens)


def _started() -> bool:
    """Whether this process has started an XLA backend (its flags are fixed from then)."""
    jax = sys.modules.get("jax")
    if jax is None:
        return False
    from jax._src import xla_bridge

    return bool(xla_bridge.backends_are_initialized())


def _keep() -> None:
    """XLA's threads cannot be put back once set: nothing to restore."""


def set_threads(n: int) -> Callable[[], None]:
    """The ``ppo_jax`` :attr:`~spwrap.plugins.backend.BackendSpec.set_threads`: XLA's CPU threads
    of this process (see the module docstring).

    Raises:
        ConfigError: XLA already runs in this process with another thread count.
    """
    global _threads
    if _started():
        if _threads is None:  # JAX started by someone else: its XLA_FLAGS govern
            _threads = n
        if _threads != n:
            raise ConfigError(
                f"threads={n}: this process already runs JAX's XLA with {_threads} thread(s), "
                f"which cannot change; run algo=ppo_jax with threads={n} in a new process "
                f"(spwrap run starts one)"
            )
        return _keep
    _threads = n
    os.environ["XLA_FLAGS"] = xla_flags(os.environ.get("XLA_FLAGS", ""), n)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    return _keep


def prepare() -> None:
    """Before JAX's first import (:mod:`spwrap_jax.runtime`): the default settings if no
    run set them (:data:`DEFAULT_THREADS`)."""
    if _threads is None:
        set_threads(DEFAULT_THREADS)


def started() -> bool:
    """Whether this process has started an XLA backend (its flags are fixed from then)."""
    return _started()
