"""What a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper` run records of a user's
model when it adds a version: its algorithm class and its hyperparameters as SB3 keeps them.

SB3 keeps every constructor argument of an algorithm as an attribute of the same name
(``model.gamma``, ``model.n_steps``, ``model.clip_range``, ...). :func:`model_record` reads
those of the model's class and its bases, less the ones that are not hyperparameters (the
env, the policy object, logging, the device), as plain JSON: a schedule (``clip_range``, a
callable ``learning_rate``) at its value at the model's current progress, a class by its
dotted name, anything else not JSON-able by its ``repr``. It lands in the version's metrics
in ``run.db`` (``metrics.model``), and the report shows it per team.

Example:
    >>> model_record(PPO("MlpPolicy", venv, n_steps=64))  # doctest: +SKIP
    {'class': 'stable_baselines3.ppo.ppo.PPO', 'policy': 'ActorCriticPolicy',
     'hyperparameters': {'learning_rate': 0.0003, 'n_steps': 64, 'batch_size': 64, ...}}
"""

from __future__ import annotations

import inspect
import math
from typing import Any

#: Constructor arguments that are not hyperparameters of the learning: what the model acts
#: in, how it logs, where it runs.
NOT_HYPERPARAMETERS = frozenset(
    {
        "self",
        "policy",
        "env",
        "tensorboard_log",
        "verbose",
        "device",
        "_init_setup_model",
        "supported_action_spaces",
        "support_multi_env",
        "monitor_wrapper",
    }
)


def _dotted(obj: Any) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def _plain(value: Any, progress: float) -> Any:
    """``value`` as JSON data (see the module)."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, type):
        return _dotted(value)
    if isinstance(value, dict):
        return {str(k): _plain(v, progress) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, progress) for v in value]
    if callable(value):  # an SB3 schedule: its value now
        try:
            return _plain(value(progress), progress)
        except Exception:  # not a schedule after all (a function of other arguments)
            name = getattr(value, "__qualname__", None)
            return name if isinstance(name, str) else repr(value)
    item = getattr(value, "item", None)  # a numpy or torch scalar
    if callable(item):
        try:
            return _plain(item(), progress)
        except Exception:
            pass
    return repr(value)


def hyperparameters(model: Any) -> dict[str, Any]:
    """The model's hyperparameters: each constructor argument of its class and of its
    bases, in signature order, that the model keeps as an attribute (see the module)."""
    progress = float(getattr(model, "_current_progress_remaining", 1.0))
    names: list[str] = []
    for cls in type(model).__mro__:
        init = cls.__dict__.get("__init__")
        if init is None or cls is object:
            continue
        try:
            params = inspect.signature(init).parameters
        except (TypeError, ValueError):
            continue
        for name, p in params.items():
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) or name in NOT_HYPERPARAMETERS:
                continue
            if name not in names:
                names.append(name)
    return {n: _plain(getattr(model, n), progress) for n in names if hasattr(model, n)}


def model_record(model: Any) -> dict[str, Any]:
    """What a wrapper run records of ``model`` with each version it adds: ``class`` (the
    dotted name of the algorithm), ``policy`` (the policy class' name) and
    ``hyperparameters`` (:func:`hyperparameters`)."""
    policy = getattr(model, "policy_class", None) or type(getattr(model, "policy", None))
    return {
        "class": _dotted(type(model)),
        "policy": getattr(policy, "__name__", repr(policy)),
        "hyperparameters": hyperparameters(model),
    }
