"""The archive: immutable, hashed policy versions of every team of a run.

Weights live in ``RUN/archive/<team>/<version-id>.safetensors`` (no pickle: loading a version
can never run code); the index lives in the ``versions`` table of ``run.db``. A version is
written atomically (temp file, fsync, rename, fsync of the folder) and only then gets its row,
in a transaction. Reading verifies the file's sha256 against the row.

A slim copy of a run (:meth:`Archive.prune`, ``python scripts/results.py --slim``) keeps
every row but only the files its results page reads; the store records which files were
removed and the sweep command that rebuilds them, so that loading one of them is one line
that names that command (:func:`pruned_message`), not a missing-file fault.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import struct
from collections import OrderedDict
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy

from spwrap.errors import ArchiveError
from spwrap.policies.frozen import FrozenPolicy, arch_metadata
from spwrap.storage.store import RunStore, VersionInfo
from spwrap.trust import inside, read_regular


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves either the old file or the new one
    (and a failed write no temp file). A link at ``path`` is replaced, never written
    through."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir() and not path.is_symlink():  # os.replace would fail after the write
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed write leaves no temp file behind
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _safetensors_metadata(data: bytes) -> dict[str, str]:
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    return dict(header.get("__metadata__") or {})


def pruned_message(vid: str, root: Path, command: str) -> str:
    """The one line of a command that needs version ``vid``'s weights in a slim copy."""
    return (
        f"version {vid}'s weights are not in this slim copy ({root} keeps only what its "
        f"results page reads); rerun the sweep: {command}"
    )


def version_id(team: str, population: int, idx: int) -> str:
    return f"{team}-p{population}-v{idx:04d}"


#: Tensor-name prefix of the normalisation statistics a version carries (kept float64).
STATS = "obs_rms."


class Archive:
    """All versions of all teams of one run.

    Args:
        root: the run directory (files go under ``root/archive``).
        store: the run's store (the ``versions`` table).
        cache_size: how many loaded policies to keep in memory (LRU).
    """

    def __init__(self, root: str | Path, store: RunStore, cache_size: int = 64) -> None:
        self.root = Path(root)
        self.store = store
        self.cache_size = cache_size
        self._cache: OrderedDict[str, FrozenPolicy] = OrderedDict()
        self._index: dict[str, list[VersionInfo]] = {}
        for v in store.versions():
            self._index.setdefault(v.team, []).append(v)
        #: what a slim copy removed on purpose (``None``: a full run)
        self.slim = store.slim()

    def versions(self, team: str, population: int | None = None) -> list[VersionInfo]:
        """The versions of ``team`` (of one population if given), oldest first."""
        vs = self._index.get(team, [])
        return [v for v in vs if population is None or v.population == population]

    def latest(self, team: str, population: int | None = None) -> VersionInfo | None:
        vs = self.versions(team, population)
        return max(vs, key=lambda v: (v.round, v.idx)) if vs else None

    def get(self, vid: str) -> VersionInfo:
        for vs in self._index.values():
            for v in vs:
                if v.id == vid:
                    return v
        raise ArchiveError(f"no version {vid!r} in the archive of {self.root}")

    def write(
        self,
        team: str,
        population: int,
        round: int,
        timesteps: int,
        tensors: Mapping[str, np.ndarray],
        arch: Mapping[str, Any],
        metrics: Mapping[str, Any] | None = None,
        *,
        idx: int | None = None,
    ) -> VersionInfo:
        """Write the file of a new version of ``(team, population)`` and return its metadata,
        without a row: ``archive.register(archive.write(...))`` stores a version. A worker
        writes files with explicit ``idx`` (default: the next one of the archive's index);
        the run's one writer :meth:`register`s them. The file depends only on the tensors,
        the architecture and the id, so the same training writes the same bytes in any
        process."""
        if idx is None:
            idx = len(self.versions(team, population))
        vid = version_id(team, population, idx)
        rel = Path("archive") / team / f"{vid}.safetensors"
        # Weights as float32 (what inference uses); a version's normalisation statistics
        # (``obs_rms.*``, spwrap.policies.normalize) stay float64, as the learner kept them.
        arrays = {
            k: np.ascontiguousarray(v, dtype=np.float64 if k.startswith(STATS) else np.float32)
            for k, v in tensors.items()
        }
        # One metadata key: safetensors stores metadata in a hash map, so several keys would
        # come out in a different order in each process and change the file's hash.
        meta = arch_metadata({**arch, "version": vid, "team": team})
        data = safetensors.numpy.save(arrays, metadata=meta)
        atomic_write(self.root / rel, data)
        return VersionInfo(
            id=vid,
            team=team,
            population=population,
            idx=idx,
            round=round,
            timesteps=timesteps,
            sha256=hashlib.sha256(data).hexdigest(),
            path=rel.as_posix(),
            created_at=utc_now(),
            metrics=dict(metrics or {}),
        )

    def register(self, info: VersionInfo) -> VersionInfo:
        """Give a written version its row (in a transaction of its own), index it and
        return it."""
        with self.store.transaction() as conn:
            self.store.insert_version(info, conn)
        self._index.setdefault(info.team, []).append(info)
        return info

    def load(self, vid: str) -> tuple[dict[str, np.ndarray], dict[str, str]]:
        """Tensors and metadata of a version, after checking its hash."""
        info = self.get(vid)
        path = self.file(info)
        if self.slim is not None and vid in self.slim.pruned:
            raise ArchiveError(pruned_message(vid, self.root, self.slim.command))
        try:
            data = read_regular(path)
        except OSError as exc:
            raise ArchiveError(f"cannot read version {vid} at {path}: {exc.strerror}") from None
        digest = hashlib.sha256(data).hexdigest()
        if digest != info.sha256:
            raise ArchiveError(
                f"hash mismatch for {path}: expected sha256 {info.sha256[:12]}..., "
                f"file has {digest[:12]}... (the file was changed or corrupted)"
            )
        try:
            return safetensors.numpy.load(data), _safetensors_metadata(data)
        except Exception as exc:
            raise ArchiveError(f"{path} is not a valid safetensors file: {exc}") from None

    def file(self, info: VersionInfo) -> Path:
        """The weights file of a version; its row must point inside ``RUN/archive/``."""
        return inside(self.root, info.path, ("archive",), f"version {info.id}")

    def policy(self, vid: str, seed: int | None = None) -> FrozenPolicy:
        """The frozen policy of a version, from a bounded LRU cache."""
        pol = self._cache.get(vid)
        if pol is None:
            tensors, meta = self.load(vid)
            pol = FrozenPolicy.from_metadata(tensors, meta, seed=seed)
            self._cache[vid] = pol
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(vid)
        return pol

    def verify(self, ids: set[str] | None = None) -> None:
        """Check every version (or those in ``ids``) before a run relies on them: its path
        lies inside the archive, its file matches its hash and its architecture is one
        spwrap can run. Raises the same one-line errors as :meth:`load` and :meth:`policy`."""
        for vs in self._index.values():
            for v in vs:
                if ids is None or v.id in ids:
                    tensors, meta = self.load(v.id)
                    FrozenPolicy.from_metadata(tensors, meta)

    def prune(self, keep: set[str], command: str) -> list[VersionInfo]:
        """Make this run a slim copy: delete the weight files of every version not in
        ``keep`` (their rows, hashes and cached matches stay) and record them, with the
        sweep ``command`` that rebuilds them, in the store; return the versions pruned.
        The record is written before any file goes, so an interrupted prune leaves a
        copy whose every missing file is one that the record names."""
        gone = [v for vs in self._index.values() for v in vs if v.id not in keep]
        files = [self.file(v) for v in gone]  # every path checked before anything is deleted
        before = self.slim.pruned if self.slim is not None else frozenset()
        self.store.mark_slim(command, before | {v.id for v in gone})
        self.slim = self.store.slim()
        for v, f in zip(gone, files):
            f.unlink(missing_ok=True)
            self._cache.pop(v.id, None)
        return gone

    def discard_after(self, keep: set[str]) -> list[VersionInfo]:
        """Delete versions not in ``keep`` (those of an interrupted phase); return them."""
        gone = [v for vs in self._index.values() for v in vs if v.id not in keep]
        if not gone:
            return []
        files = [self.file(v) for v in gone]  # every path checked before anything is deleted
        with self.store.transaction() as conn:
            self.store.delete_versions([v.id for v in gone], conn)
        for v, f in zip(gone, files):
            f.unlink(missing_ok=True)
            self._cache.pop(v.id, None)
        for team in self._index:
            self._index[team] = [v for v in self._index[team] if v.id in keep]
        return gone

    def discard_orphans(self) -> list[Path]:
        """Delete version files no row points to (written by a phase that was never
        committed: a killed run, a failed worker) and leftover temp files; return them.
        Only ``RUN/archive/<team>/*.safetensors`` and their temp files are touched."""
        folder = self.root / "archive"
        if not folder.is_dir():
            return []
        known = {Path(v.path).as_posix() for vs in self._index.values() for v in vs}
        gone = []
        for team_dir in folder.iterdir():
            if not team_dir.is_dir() or team_dir.is_symlink():
                continue
            for f in team_dir.iterdir():
                rel = f"archive/{team_dir.name}/{f.name}"
                ours = f.name.endswith(".safetensors") or ".safetensors.tmp-" in f.name
                if ours and rel not in known and f.is_file() and not f.is_symlink():
                    f.unlink(missing_ok=True)
                    gone.append(f)
        return gone
