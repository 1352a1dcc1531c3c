"""A config section checked against its pydantic model, the first error as a one-line
:class:`~spwrap.errors.ConfigError`: an unknown key with the nearest valid ones, a bad value
with what is accepted, and, when a config file set it, the file (and the plugin it was
written for, when another one is chosen).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ValidationError

from spwrap.errors import ConfigError, closest, cut

#: What each plugin section names, for the messages.
PLUGIN_KINDS = {"env": "pack", "sampler": "sampler", "algo": "backend"}


#: SB3's names for what spwrap calls otherwise (``model.learn(total_timesteps)``, a
#: ``make_vec_env(env_kwargs=...)``, ``PPO(policy_kwargs=...)``): the key a user means.
SB3_RENAMES = {
    "total_timesteps": "steps_per_round",
    "timesteps": "steps_per_round",
    "n_timesteps": "steps_per_round",
    "env_kwargs": "env.KEY",
    "policy_kwargs": "algo.net_arch",
    "num_envs": "n_envs",
}
#: SB3's PPO and SAC hyperparameters that spwrap's backends take as ``algo.<name>``.
SB3_HYPERPARAMETERS = frozenset(
    "learning_rate n_steps batch_size n_epochs gamma gae_lambda clip_range ent_coef vf_coef "
    "max_grad_norm buffer_size tau learning_starts train_freq gradient_steps device "
    "net_arch activation".split()
)
#: SB3 arguments spwrap's backends do not take (said so, rather than "unknown").
SB3_UNSUPPORTED = frozenset(
    "clip_range_vf normalize_advantage use_sde sde_sample_freq target_kl stats_window_size "
    "target_update_interval target_entropy use_sde_at_warmup optimize_memory_usage "
    "action_noise replay_buffer_class replay_buffer_kwargs rollout_buffer_class "
    "rollout_buffer_kwargs tensorboard_log verbose policy".split()
)


def sb3_hint(key: str, prefix: str) -> str:
    """``": did you mean steps_per_round? ..."`` when ``key`` (under section ``prefix``) is
    SB3's name of a spwrap key, else ``""``."""
    if key in SB3_RENAMES and (not prefix or key == "total_timesteps"):
        new = SB3_RENAMES[key]
        why = {
            "steps_per_round": " (SB3's learn(total_timesteps): here each team trains "
            "steps_per_round env steps a round, for rounds rounds)",
            "env.KEY": " (the env pack's parameters, e.g. env.max_cycles=50)",
            "algo.net_arch": " (and algo.activation: the policy's layers and activation)",
        }.get(new, "")
        return f" (an SB3 name): did you mean {new}?{why}"
    like = closest(key, SB3_HYPERPARAMETERS, n=1, cutoff=0.8)
    if not prefix and like:
        what = "an SB3 hyperparameter" if like[0] == key else f"like SB3's {like[0]}"
        return f" ({what}): did you mean algo.{like[0]}? (hyperparameters are set under algo.)"
    if prefix in ("", "algo") and key in SB3_UNSUPPORTED:
        return " (an SB3 argument spwrap's backends do not take);"
    return ""


def _model_keys(model: type[BaseModel]) -> list[str]:
    return list(model.model_fields)


Sources = Sequence[tuple[str, Mapping[str, Any]]]


def _lookup(tree: Any, parts: Sequence[str]) -> Any:
    for p in parts:
        if not isinstance(tree, Mapping) or p not in tree:
            return _MISSING
        tree = tree[p]
    return tree


_MISSING = object()


def _origin_note(key: str, prefix: str, sources: Sources | None, plugin: str | None) -> str:
    """`` (set in config file F ...)`` when the last source that set ``key`` is a file."""
    parts = key.split(".")
    label, tree = next(
        ((lb, t) for lb, t in reversed(sources or ()) if _lookup(t, parts) is not _MISSING),
        ("", None),
    )
    if not label.startswith("config file"):
        return ""
    note = f" (set in {label}"
    written_for = _lookup(tree, [*prefix.split("."), "name"]) if prefix else _MISSING
    if plugin and isinstance(written_for, str) and written_for != plugin:
        kind = PLUGIN_KINDS.get(prefix.split(".")[-1], "plugin")
        note += (
            f" for {kind} {written_for!r}, but {kind} {plugin!r} is chosen: remove it "
            f"from the file or choose {written_for!r}"
        )
    return note + ")"


def _accepted(fld: Any) -> str:
    """``0 to 4294967295`` from a field's bounds, or ``""``."""
    lo = hi = None
    for m in getattr(fld, "metadata", ()):
        lo = getattr(m, "ge", lo)
        hi = getattr(m, "le", hi)
        if getattr(m, "gt", None) is not None:
            lo = f"more than {m.gt}"
        if getattr(m, "lt", None) is not None:
            hi = f"less than {m.lt}"
    if lo is not None and hi is not None:
        return f"{lo} to {hi}" if not isinstance(lo, str) else f"{lo}, {hi}"
    if lo is not None:
        return f"{lo} or more" if not isinstance(lo, str) else lo
    if hi is not None:
        return f"at most {hi}" if not isinstance(hi, str) else hi
    return ""


def _format_error(
    err: Mapping[str, Any],
    prefix: str,
    model: type[BaseModel],
    sources: Sources | None = None,
    plugin: str | None = None,
) -> str:
    loc = [str(p) for p in err["loc"]]
    key = ".".join([prefix, *loc] if prefix else loc)
    note = _origin_note(key, prefix, sources, plugin)
    if err["type"] == "extra_forbidden":
        sub: type[BaseModel] | None = model
        for part in loc[:-1]:
            fld = sub.model_fields.get(part) if sub else None
            ann = getattr(fld, "annotation", None)
            sub = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        valid = _model_keys(sub) if sub else []
        if prefix and len(loc) == 1 and "name" not in valid:
            valid = ["name", *valid]
        base = ".".join([prefix, *loc[:-1]] if prefix else loc[:-1])
        near = [f"{base}.{v}" if base else v for v in closest(loc[-1], valid, n=5, cutoff=0.0)]
        close = closest(loc[-1], valid, n=1)
        hint = f"; did you mean {base + '.' if base else ''}{close[0]}?" if close else ";"
        sb3 = sb3_hint(loc[-1], prefix) if len(loc) == 1 else ""
        if sb3 and not sb3.endswith(";"):
            return f"unknown config key {key!r}{note}{sb3}"
        hint = sb3 or hint
        return f"unknown config key {key!r}{note}{hint} nearest valid keys here: {', '.join(near)}"
    value = err.get("input")
    msg = str(err["msg"]).removeprefix("Value error, ")
    if not loc:  # a check of the section as a whole: its message says it all
        return f"{prefix + ': ' if prefix else ''}{msg}{note}"
    if isinstance(value, float) and not math.isfinite(value):
        msg = f"{value} is not a number"
    expected = ""
    fld = model.model_fields.get(loc[0]) if loc else None
    if fld is not None and len(loc) == 1:
        ann = fld.annotation
        name = getattr(ann, "__name__", None) or str(ann).replace("typing.", "")
        accepted = _accepted(fld)
        expected = (
            f" (accepted: {accepted})"
            if accepted
            and err["type"]
            in ("greater_than_equal", "less_than_equal", "greater_than", "less_than")
            else f" (expected {name})"
        )
        if isinstance(value, dict) and value and err["type"] not in ("dict_type", "model_type"):
            sub = next(iter(value))
            return (
                f"cannot set {key}.{sub}{note}: {key} is a single value{expected[:-1]}), "
                f"not a section with keys"
            )
    return f"bad value for {key}: {cut(value)}{note}: {msg}{expected}"


def validate_model(
    model: type[BaseModel],
    values: Mapping[str, Any],
    prefix: str = "",
    sources: Sources | None = None,
    plugin: str | None = None,
) -> Any:
    """``model(**values)``, with the first error turned into a one-line ConfigError.

    ``sources`` (label -> tree, in merge order) lets the message say which config file set
    a bad key; ``plugin`` is the name chosen for the section ``prefix``.
    """
    try:
        return model(**values)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc.errors()[0], prefix, model, sources, plugin)) from None
    except TypeError as exc:
        raise ConfigError(f"bad config section {prefix or 'top level'}: {exc}") from None
