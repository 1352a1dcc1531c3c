"""The checkpoint format of a ``ppo_jax`` learner: its files, writing them, reading them back
checked. No pickle, no JAX: plain arrays and JSON.

A checkpoint is two files sharing one stem: ``<stem>.safetensors`` (every array of the
learner's state, by name, as :meth:`~spwrap_jax.learner.JaxPPOLearner.state` makes them) and
``<stem>.json`` (the format, the algorithm, the sizes the config made, the counters, which
normalisation is on). Each is replaced atomically (:func:`~spwrap.storage.archive.atomic_write`)
and listed with its sha256. :func:`read_checkpoint` checks each file against the sha256 the
run recorded before it parses it, and :func:`check_state` checks the parsed state against
the learner the run's config makes (every key, shape, dtype and type) before anything is
loaded; any mismatch is a one-line :class:`~spwrap.errors.RunStateError`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import safetensors.numpy

from spwrap.errors import RunStateError
from spwrap.storage.archive import atomic_write

CHECKPOINT_FORMAT = "spwrap_jax.ppo/1"
#: One metadata key: several would come out in another order per process (the hash moves).
_META = {"format": CHECKPOINT_FORMAT}
STATE_SUFFIX = ".safetensors"


def checkpoint_files(path: str | Path) -> dict[str, Path]:
    """``{"state": <stem>.safetensors, "doc": <stem>.json}`` of the checkpoint at ``path``."""
    path = Path(path)
    stem = path.name.removesuffix(STATE_SUFFIX)
    return {"state": path.with_name(stem + STATE_SUFFIX), "doc": path.with_name(stem + ".json")}


def bad(shown: str, what: str) -> RunStateError:
    """The one-line error of a checkpoint the run cannot resume from."""
    return RunStateError(f"learner checkpoint {shown} {what}: the run cannot resume from it")


def _line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__


def write_checkpoint(
    path: str | Path, root: str | Path | None, tensors: dict[str, np.ndarray], doc: dict[str, Any]
) -> dict[str, str]:
    """Write ``tensors`` and ``doc`` as the checkpoint at ``path``; return ``{posix name
    relative to root (default: path's folder): sha256}`` of both files."""
    files = checkpoint_files(path)
    base = Path(root) if root is not None else files["state"].parent
    arrays = {k: np.ascontiguousarray(v) for k, v in tensors.items()}
    blobs = {
        files["state"]: safetensors.numpy.save(arrays, metadata=_META),
        files["doc"]: (json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n").encode(),
    }
    hashes = {}
    for f, data in blobs.items():
        atomic_write(f, data)
        hashes[f.relative_to(base).as_posix()] = hashlib.sha256(data).hexdigest()
    return hashes


def _no_constants(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def read_checkpoint(
    path: str | Path, hashes: Any
) -> tuple[dict[str, np.ndarray], dict[str, Any], dict[str, str]]:
    """The tensors and document of the checkpoint at ``path``, each file checked against
    ``hashes`` (run-relative name -> sha256) before it is parsed; and how each file is named
    in messages.

    Raises:
        RunStateError: a file unlisted, missing, unreadable, corrupt or not in the format.
    """
    files = checkpoint_files(path)
    shown = {r: f"{f.parent.name}/{f.name}" for r, f in files.items()}
    if not isinstance(hashes, dict) or not all(isinstance(k, str) for k in hashes):
        raise bad(shown["state"], "has no recorded sha256 in run.db")
    by_name = {PurePosixPath(k).name: k for k in hashes}
    extra = sorted(set(by_name) - {f.name for f in files.values()})
    if extra:
        raise bad(shown["state"], f"lists unexpected files {extra} in run.db")
    blobs: dict[str, bytes] = {}
    for role, f in files.items():
        rel = by_name.get(f.name)
        if rel is None:
            raise bad(shown[role], "has no recorded sha256 in run.db")
        shown[role] = rel
        try:
            data = f.read_bytes()
        except FileNotFoundError:
            raise bad(rel, "is missing") from None
        except OSError as exc:
            raise bad(rel, f"cannot be read ({exc.strerror})") from None
        if hashlib.sha256(data).hexdigest() != hashes[rel]:
            raise bad(rel, "is corrupt (sha256 mismatch)")
        blobs[role] = data
    try:
        tensors = safetensors.numpy.load(blobs["state"])
        n = int.from_bytes(blobs["state"][:8], "little")
        meta = json.loads(blobs["state"][8 : 8 + n]).get("__metadata__") or {}
    except Exception as exc:
        raise bad(shown["state"], f"is not a valid safetensors file ({_line(exc)})") from None
    if meta != _META:
        raise bad(
            shown["state"], f"has format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    try:
        doc = json.loads(blobs["doc"].decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError) as exc:
        raise bad(shown["doc"], f"is not valid JSON ({_line(exc)})") from None
    return tensors, doc, shown


def _same_shape(saved: Any, fresh: Any) -> bool:
    """``saved`` (JSON) has the keys and value types of ``fresh`` (a learner's document)."""
    if isinstance(fresh, dict):
        return (
            isinstance(saved, dict)
            and set(saved) == set(fresh)
            and all(_same_shape(saved[k], fresh[k]) for k in fresh)
        )
    if isinstance(fresh, bool) or isinstance(saved, bool):
        return type(saved) is type(fresh)
    if isinstance(fresh, int):
        return type(saved) is int and saved >= 0
    return type(saved) is type(fresh)


def check_state(
    tensors: dict[str, np.ndarray],
    doc: Any,
    fresh: tuple[dict[str, np.ndarray], dict[str, Any]],
    shown: dict[str, str],
) -> None:
    """``tensors`` and ``doc`` (read back) fit the learner whose own state is ``fresh``:
    the same document keys and types, the same sizes, the same arrays by name, shape and
    dtype (a scalar read back as one-element 1-d array is made a scalar again, in place).

    Raises:
        RunStateError: they do not (the message names the first difference).
    """
    fresh_tensors, fresh_doc = fresh
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise bad(shown["doc"], f"is not a ppo_jax learner document (format {got!r})")
    if doc.get("algo") != fresh_doc["algo"]:
        raise bad(
            shown["doc"], f"is for algo {doc.get('algo')!r}, this team uses {fresh_doc['algo']!r}"
        )
    if not _same_shape(doc, fresh_doc):
        raise bad(shown["doc"], f"is not a valid ppo_jax learner document (keys {sorted(doc)})")
    for part in ("sizes", "normalize"):
        if doc[part] != fresh_doc[part]:
            raise bad(
                shown["state"],
                f"does not fit this run's config ({part} {doc[part]}, the config makes "
                f"{fresh_doc[part]})",
            )
    missing = sorted(set(fresh_tensors) - set(tensors))
    if missing:
        raise bad(
            shown["state"], f"does not fit this run's model (it has no tensor {missing[0]!r})"
        )
    extra = sorted(set(tensors) - set(fresh_tensors))
    if extra:
        raise bad(shown["state"], f"has unexpected tensors {extra[:3]}")
    for k, ref in fresh_tensors.items():
        t = tensors[k]
        if ref.shape == () and t.shape == (1,):  # safetensors keeps a scalar as 1-d
            t = tensors[k] = t.reshape(())
        if t.dtype != ref.dtype or t.shape != ref.shape:
            raise bad(
                shown["state"],
                f"does not fit this run's model (tensor {k!r} is {t.dtype}{list(t.shape)}, "
                f"the model needs {ref.dtype}{list(ref.shape)})",
            )
        if t.dtype.kind == "f" and not np.isfinite(t).all():
            raise bad(shown["state"], f"holds NaN or infinite values in tensor {k!r}")
