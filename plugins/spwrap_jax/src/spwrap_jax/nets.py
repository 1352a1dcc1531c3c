"""The actor-critic MLP of ``ppo_jax``: its parameters as a flat dict of arrays, their
initialisation, one forward pass for numpy and for JAX, and the export as ``spwrap.mlp/1``.

The network is SB3's ``MlpPolicy`` for PPO: a policy MLP and a separate value MLP with the
same hidden sizes (``net_arch``) and activation, a linear action head (the Gaussian's mean
or the categorical logits), a linear value head and, for Box actions, a state-independent
``log_std`` (SB3's ``DiagGaussianDistribution``, initialised at 0). Initialisation as SB3's
``ortho_init``: orthogonal weights with gain sqrt(2) in the hidden layers, 0.01 in the
action head, 1 in the value head, zero biases.

Parameters (float32) are named ``pi.<i>.weight``/``.bias`` (hidden layer ``i`` of the
policy), ``pi.head.*``, ``vf.<i>.*``, ``vf.head.*`` and ``log_std``; weights are kept
``(inputs, outputs)``, so one pass is ``x @ w + b`` in numpy and in JAX alike
(:func:`forward`), and are transposed to torch's ``(outputs, inputs)`` only in
:func:`export_tensors`, the tensors :class:`~spwrap.policies.FrozenPolicy` reads.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

Params = dict[str, Any]  # name -> array (numpy or JAX)

#: SB3's ``ortho_init`` gains: hidden layers, action head, value head.
HIDDEN_GAIN, ACTION_GAIN, VALUE_GAIN = math.sqrt(2), 0.01, 1.0


def activation(name: str, xp: Any) -> Callable[[Any], Any]:
    """The activation ``name`` (``tanh``, ``relu``, ``elu``) for array module ``xp``
    (``numpy`` or ``jax.numpy``), as :mod:`spwrap.policies` computes it."""
    if name == "tanh":
        return xp.tanh
    if name == "relu":
        return lambda x: xp.maximum(x, 0.0)
    if name == "elu":
        return lambda x: xp.where(x > 0, x, xp.expm1(xp.minimum(x, 0.0)))
    raise ValueError(f"unknown activation {name!r}")


def init_params(
    rng: np.random.Generator, n_in: int, hidden: list[int], n_out: int, gaussian: bool
) -> dict[str, np.ndarray]:
    """New parameters (numpy float32): ``n_in`` inputs, hidden sizes ``hidden``, ``n_out``
    action outputs (the Gaussian's mean or the logits); ``log_std`` when ``gaussian``."""
    params: dict[str, np.ndarray] = {}
    for net, head, gain in (("pi", n_out, ACTION_GAIN), ("vf", 1, VALUE_GAIN)):
        width = n_in
        for i, size in enumerate(hidden):
            params[f"{net}.{i}.weight"] = orthogonal(rng, width, size, HIDDEN_GAIN)
            params[f"{net}.{i}.bias"] = np.zeros(size, np.float32)
            width = size
        params[f"{net}.head.weight"] = orthogonal(rng, width, head, gain)
        params[f"{net}.head.bias"] = np.zeros(head, np.float32)
    if gaussian:
        params["log_std"] = np.zeros(n_out, np.float32)
    return params


def orthogonal(rng: np.random.Generator, n_in: int, n_out: int, gain: float) -> np.ndarray:
    """An ``(n_in, n_out)`` weight as ``torch.nn.init.orthogonal_`` makes the ``(n_out,
    n_in)`` one (QR of a normal matrix, signs fixed by R's diagonal), times ``gain``."""
    rows, cols = n_out, n_in
    a = rng.standard_normal((rows, cols))
    if rows < cols:
        a = a.T
    q, r = np.linalg.qr(a)
    q *= np.sign(np.diag(r))
    if rows < cols:
        q = q.T
    return np.ascontiguousarray((gain * q).T, dtype=np.float32)


def mlp(
    params: Mapping[str, Any], net: str, n_hidden: int, act: Callable[[Any], Any], x: Any
) -> Any:
    """The output of MLP ``net`` (``pi`` or ``vf``) for rows ``x``."""
    for i in range(n_hidden):
        x = act(x @ params[f"{net}.{i}.weight"] + params[f"{net}.{i}.bias"])
    return x @ params[f"{net}.head.weight"] + params[f"{net}.head.bias"]


def forward(
    params: Mapping[str, Any], x: Any, n_hidden: int, activation_name: str, xp: Any
) -> tuple[Any, Any]:
    """``(action outputs, values)`` for rows ``x``: the Gaussian's mean or the logits,
    ``(n, n_out)``, and the value, ``(n,)``; in numpy or JAX (``xp``)."""
    act = activation(activation_name, xp)
    out = mlp(params, "pi", n_hidden, act, x)
    return out, mlp(params, "vf", n_hidden, act, x)[:, 0]


def value(params: Mapping[str, Any], x: Any, n_hidden: int, activation_name: str, xp: Any) -> Any:
    """The value of rows ``x``, ``(n,)``."""
    return mlp(params, "vf", n_hidden, activation(activation_name, xp), x)[:, 0]


def to_numpy(params: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Host copies of the parameters (float32, C-contiguous), for the rollout's numpy pass."""
    return {k: np.array(v, dtype=np.float32, copy=True) for k, v in params.items()}


def export_tensors(params: Mapping[str, Any], n_hidden: int) -> dict[str, np.ndarray]:
    """The acting policy as :class:`~spwrap.policies.FrozenPolicy` tensors (copies):
    ``hidden.<i>.*``, ``head.*`` in torch's ``(outputs, inputs)`` layout, ``log_std``."""
    out: dict[str, np.ndarray] = {}
    for i in range(n_hidden):
        out[f"hidden.{i}.weight"] = np.array(params[f"pi.{i}.weight"], np.float32).T.copy()
        out[f"hidden.{i}.bias"] = np.array(params[f"pi.{i}.bias"], np.float32)
    out["head.weight"] = np.array(params["pi.head.weight"], np.float32).T.copy()
    out["head.bias"] = np.array(params["pi.head.bias"], np.float32)
    if "log_std" in params:
        out["log_std"] = np.array(params["log_std"], np.float32)
    return out
