"""JAX as the learner's modules use it: imported once, after XLA's settings
(:mod:`spwrap_jax.xla`: the run's threads, ``JAX_PLATFORMS=cpu`` unless set), float32 only.

Every module of the package that computes with JAX imports it from here, never directly, so
that no import order can start XLA with other settings.
"""

from __future__ import annotations

import os

from spwrap_jax.xla import prepare, started

prepare()

import jax  # noqa: E402 - after prepare(): XLA reads its flags when its backend starts
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from jax import lax  # noqa: E402

if not started():  # JAX may have been imported before the settings (by another library)
    jax.config.update("jax_platforms", os.environ.get("JAX_PLATFORMS", "cpu"))
jax.config.update("jax_enable_x64", False)

__all__ = ["jax", "jnp", "lax", "optax"]
