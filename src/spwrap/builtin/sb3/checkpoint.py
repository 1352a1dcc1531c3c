"""The checkpoint format of an :class:`~spwrap.builtin.sb3.learner.SB3Learner`, and reading it back.

A checkpoint is files sharing one stem (:func:`checkpoint_files`): ``<stem>.safetensors``
(the tensors), ``<stem>.json`` (sizes, counters, optimizer scalars) and, off-policy,
``<stem>.buffer.safetensors`` (the replay buffer); :meth:`SB3Learner.save
<spwrap.builtin.sb3.learner.SB3Learner.save>` writes them (each atomically, :func:`~spwrap.storage.archive.atomic_write`).
:func:`load_learner` reads them back without pickle: each file checked against the sha256
the run recorded before it is parsed, the document and every tensor checked against the
model the run's config makes (keys, shapes, dtypes, types) before anything is loaded.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Any, Protocol, TypeVar

import safetensors.numpy
import safetensors.torch
import torch as th
from stable_baselines3.common.vec_env import VecEnv

from spwrap.errors import RunStateError
from spwrap.trust import read_regular


class Restorable(Protocol):
    """What :func:`load_learner` puts a checked state into: a freshly made learner
    (:class:`~spwrap.builtin.sb3.learner.SB3Learner`)."""

    def load_state(
        self,
        tensors: dict[str, th.Tensor],
        doc: dict[str, Any],
        buffer: dict[str, Any] | None,
        shown: dict[str, str],
    ) -> None: ...


L = TypeVar("L", bound=Restorable)

CHECKPOINT_FORMAT = "spwrap.learner/1"
#: tensor prefix of the ``VecNormalize`` state in a checkpoint (see :func:`vecnormalize_state`)
NORM = "norm"
#: the safetensors metadata of every checkpoint file (one key: the file hash stays reproducible)
FORMAT_META = {"format": CHECKPOINT_FORMAT}
#: Model sizes a checkpoint records, by ``off_policy``: on-policy rollouts shrink to fit.
SIZES: dict[bool, tuple[str, ...]] = {False: ("n_steps", "batch_size"), True: ()}
COUNTERS: dict[str, type] = {
    "num_timesteps": int,
    "_n_updates": int,
    "_n_calls": int,
    "_episode_num": int,
    "_current_progress_remaining": float,
}
ADAM_STATE = ("step", "exp_avg", "exp_avg_sq", "max_exp_avg_sq")
BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
STATE_SUFFIX = ".safetensors"


def checkpoint_files(path: str | Path, off_policy: bool) -> dict[str, Path]:
    """The files of the checkpoint whose state file is ``path`` (``<stem>.safetensors``):
    ``state``, ``doc`` (``<stem>.json``) and, off-policy (SAC, TQC), ``buffer``
    (``<stem>.buffer.safetensors``)."""
    path = Path(path)
    stem = path.name.removesuffix(STATE_SUFFIX)
    files = {"state": path.with_name(stem + STATE_SUFFIX), "doc": path.with_name(stem + ".json")}
    if off_policy:
        files["buffer"] = path.with_name(stem + ".buffer.safetensors")
    return files


def first_line(exc: BaseException) -> str:
    """The first line of ``exc``'s message (at most 200 characters), for a one-line error."""
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__


def checkpoint_error(shown: str, what: str) -> RunStateError:
    """The error of a checkpoint file ``shown`` (its run-relative name) that is ``what``."""
    return RunStateError(f"learner checkpoint {shown} {what}: the run cannot resume from it")


def take_tensor(
    tensors: dict[str, th.Tensor], key: str, shape: Any, dtype: th.dtype, shown: str
) -> th.Tensor:
    """Pop ``key`` from ``tensors``, checking it is there with ``shape`` and ``dtype``."""
    if key not in tensors:
        raise checkpoint_error(shown, f"does not fit this run's model (it has no tensor {key!r})")
    t = tensors.pop(key)
    if t.dtype != dtype or tuple(t.shape) != tuple(shape):
        raise checkpoint_error(
            shown,
            f"does not fit this run's model (tensor {key!r} is "
            f"{t.dtype}{list(t.shape)}, the model needs {dtype}{list(shape)})",
        )
    return t


def _same_type(saved: Any, fresh: Any) -> bool:
    if fresh is None or isinstance(fresh, bool):
        return type(saved) is type(fresh)
    if isinstance(fresh, (int, float)):
        return type(saved) in (int, float)
    if isinstance(fresh, str):
        return isinstance(saved, str)
    if isinstance(fresh, (tuple, list)):
        return (
            isinstance(saved, list)
            and len(saved) == len(fresh)
            and all(_same_type(s, f) for s, f in zip(saved, fresh))
        )
    return False


def param_group_from_json(saved: dict[str, Any], fresh: dict[str, Any]) -> dict[str, Any]:
    """An optimizer's param group as its ``load_state_dict`` wants it: the scalars saved in the
    document (tuples where the fresh group has tuples), the ``params`` of the fresh group."""
    out = {k: tuple(v) if isinstance(fresh[k], tuple) else v for k, v in saved.items()}
    out["params"] = fresh["params"]
    return out


def check_doc(
    doc: Any,
    shown: str,
    *,
    algo: str,
    sizes: dict[str, int],
    counters: dict[str, int | float],
    optimizers: dict[str, th.optim.Optimizer],
    buffer: bool,
) -> None:
    """The JSON document ``shown`` has exactly the keys and value types of the document of a
    learner of ``algo`` with these ``sizes``, ``counters``, ``optimizers`` and (``buffer``)
    a replay buffer; its counters are converted to their types in place."""

    def fail(what: str) -> RunStateError:
        return checkpoint_error(shown, f"is not a valid spwrap learner document ({what})")

    if not isinstance(doc, dict):
        raise fail("not an object")
    if doc.get("format") != CHECKPOINT_FORMAT:
        raise fail(f"format {doc.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    keys = {"format", "algo", "sizes", "counters", "optimizers"} | ({"buffer"} if buffer else set())
    if set(doc) != keys:
        raise fail(f"keys {sorted(doc)}, expected {sorted(keys)}")
    if doc["algo"] != algo:
        raise fail(f"algo {doc['algo']!r}, this run's team uses {algo!r}")
    if doc["sizes"] != sizes:
        raise checkpoint_error(
            shown,
            f"does not fit this run's config (sizes {doc['sizes']}, the config makes {sizes})",
        )
    if not isinstance(doc["counters"], dict) or set(doc["counters"]) != set(counters):
        raise fail(f"counters must be exactly {sorted(counters)}")
    for k, v in doc["counters"].items():
        if not (type(v) is COUNTERS[k] or (COUNTERS[k] is float and type(v) is int)) or (
            isinstance(v, int) and v < 0
        ):
            raise fail(f"counter {k} = {v!r}")
        doc["counters"][k] = COUNTERS[k](v)
    if not isinstance(doc["optimizers"], dict) or set(doc["optimizers"]) != set(optimizers):
        raise fail(f"optimizers must be exactly {sorted(optimizers)}")
    for name, opt in optimizers.items():
        fresh = opt.state_dict()["param_groups"]
        saved = doc["optimizers"][name]
        if not isinstance(saved, list) or len(saved) != len(fresh):
            raise fail(f"optimizer {name} needs {len(fresh)} param groups")
        for s, f in zip(saved, fresh):
            want = set(f) - {"params"}
            if not isinstance(s, dict) or set(s) != want:
                raise fail(f"optimizer {name} param group keys must be {sorted(want)}")
            for k, v in s.items():
                if not _same_type(v, f[k]):
                    raise fail(f"optimizer {name} {k} = {v!r}")
    if "buffer" in doc:
        b = doc["buffer"]
        if (
            not isinstance(b, dict)
            or set(b) != {"pos", "full"}
            or type(b["pos"]) is not int
            or type(b["full"]) is not bool
        ):
            raise fail("buffer must be {pos: int, full: bool}")


def _read_checked(
    files: dict[str, Path], hashes: Any, shown_default: dict[str, str]
) -> tuple[dict[str, bytes], dict[str, str]]:
    """Each file's bytes, read once and checked against the sha256 the run recorded."""
    if not isinstance(hashes, dict) or not all(isinstance(k, str) for k in hashes):
        raise checkpoint_error(shown_default["state"], "has no recorded sha256 in run.db")
    by_name = {PurePosixPath(k).name: k for k in hashes}
    wanted = {f.name for f in files.values()}
    extra = sorted(set(by_name) - wanted)
    if extra:
        raise checkpoint_error(shown_default["state"], f"lists unexpected files {extra} in run.db")
    blobs, shown = {}, {}
    for role, f in files.items():
        rel = by_name.get(f.name)
        shown[role] = rel or shown_default[role]
        if rel is None:
            raise checkpoint_error(shown[role], "has no recorded sha256 in run.db")
        try:
            data = read_regular(f)
        except FileNotFoundError:
            raise checkpoint_error(shown[role], "is missing") from None
        except OSError as exc:
            raise checkpoint_error(shown[role], f"cannot be read ({exc.strerror})") from None
        if hashlib.sha256(data).hexdigest() != hashes[rel]:
            raise checkpoint_error(shown[role], "is corrupt (sha256 mismatch)")
        blobs[role] = data
    return blobs, shown


def _safetensors(
    data: bytes, shown: str, parse: Callable[[bytes], dict[str, Any]]
) -> dict[str, Any]:
    try:
        tensors = parse(data)
        n = int.from_bytes(data[:8], "little")
        meta = json.loads(data[8 : 8 + n]).get("__metadata__") or {}
    except Exception as exc:
        raise checkpoint_error(
            shown, f"is not a valid safetensors file ({first_line(exc)})"
        ) from None
    if meta != FORMAT_META:
        raise checkpoint_error(
            shown, f"has format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    return tensors


def _no_constants(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def load_learner(
    make: Callable[..., L],
    off_policy: bool,
    path: str | Path,
    venv: VecEnv,
    params: Any,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> L:
    """A learner rebuilt by ``make`` (as the run made it) with the state saved at ``path``.

    Nothing is unpickled: the model comes from the run's own config (``make`` with the
    arguments the run made it with, so PPO's ``n_steps``/``batch_size`` shrink alike), the
    state from safetensors and JSON, and each file must match ``hashes`` (run-relative name
    -> sha256, as :meth:`SB3Learner.save` returned it) before it is parsed. ``config.yaml``
    keeps PPO's ``n_steps: null`` when it was left unset, so the rebuilt model has the sizes
    the run had; a checkpoint whose recorded sizes differ is refused.

    Raises:
        RunStateError: an old-format checkpoint, or a file missing, corrupt or not fitting.
    """
    path = Path(path)
    shown_state = f"{path.parent.name}/{path.name}"
    if not path.name.endswith(STATE_SUFFIX):
        raise RunStateError(
            f"learner checkpoint {shown_state} was made by an older spwrap (a "
            f"pickled SB3 zip, which spwrap no longer loads): the run cannot "
            f"resume; start it again with spwrap run"
        )
    files = checkpoint_files(path, off_policy)
    default = {r: f"{f.parent.name}/{f.name}" for r, f in files.items()}
    blobs, shown = _read_checked(files, hashes, default)
    tensors = _safetensors(blobs["state"], shown["state"], safetensors.torch.load)
    buffer = (
        _safetensors(blobs["buffer"], shown["buffer"], safetensors.numpy.load)
        if "buffer" in blobs
        else None
    )
    try:
        doc = json.loads(blobs["doc"].decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError) as exc:
        raise checkpoint_error(shown["doc"], f"is not valid JSON ({first_line(exc)})") from None
    learner = make(venv, params, seed, team=team, steps_hint=steps_hint)
    learner.load_state(tensors, doc, buffer, shown)
    return learner
