"""The sweep directory as the driver writes it: its lock, ``sweep.yaml``, ``status.json``.

The driver holds ``SWEEP/sweep.lock`` (a :class:`~spwrap.storage.lock.FolderLock`), so two drivers never drive one
sweep. :func:`prepare_dir` creates ``SWEEP`` (or adopts an empty folder, or one holding only
the sweep's runs), takes the lock and (re)writes ``sweep.yaml``, refusing a folder that
describes another sweep. :func:`write_status` keeps ``SWEEP/status.json`` (every run's
status, its one-line error, its progress), written atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

from spwrap.config.tree import dump_yaml
from spwrap.errors import RunStateError
from spwrap.storage.archive import atomic_write, utc_now
from spwrap.storage.lock import FolderLock
from spwrap.sweep.plan import check_same_sweep
from spwrap.sweep.runs import RunRow
from spwrap.sweep.spec import SWEEP_FILE, Sweep, is_sweep, load_sweep
from spwrap.trust import check_entry, check_file, check_new_folder, make_folder

STATUS_FILE = "status.json"
LOCK_FILE = "sweep.lock"
SWEEP_BUSY = "sweep {folder} is driven by {who} (another spwrap sweep)"


def write_status(spec: Sweep, rows: Sequence[RunRow]) -> None:
    data = {
        "sweep": str(spec.dir),
        "driver_pid": os.getpid(),
        "updated_at": utc_now(),
        "runs": {r.name: r.as_dict() for r in rows},
    }
    write_file(spec.dir / STATUS_FILE, (json.dumps(data, indent=1) + "\n").encode())


def write_file(path: Path, data: bytes) -> None:
    """One of the sweep's own files, written atomically; a file system that refuses (a full
    disk) is one line."""
    try:
        atomic_write(path, data)
    except OSError as exc:
        raise RunStateError(
            f"cannot write {path}: {exc.strerror or exc}; check the free disk space and "
            f"that it is a file (every run keeps its committed phases; run the sweep again "
            f"to continue it)"
        ) from None


def check_sweep_files(spec: Sweep) -> None:
    """Refuse a sweep whose own files (``sweep.yaml``, ``status.json``, ``sweep.lock``) or run
    folders are links, FIFOs or devices: the sweep writes only inside itself, never through a
    link."""
    d = spec.dir
    if d.is_dir():
        for name in (SWEEP_FILE, STATUS_FILE, LOCK_FILE):
            check_file(d / name, f"{d}/{name}")
        for name in (r.name for r in spec.runs):
            check_entry(d / name, f"{d}/{name}")


def prepare_dir(spec: Sweep) -> FolderLock:
    """Create ``SWEEP``, take its lock, (re)write ``sweep.yaml``."""
    d = spec.dir
    check_sweep_files(spec)
    if d.exists() and not is_sweep(d):
        # the sweep's own files and adopted runs aside, only a new or an empty folder
        check_new_folder(d, "sweep_dir=", {LOCK_FILE, STATUS_FILE, *(r.name for r in spec.runs)})
    make_folder(d, f"sweep_dir={d}")
    lock = FolderLock(d, LOCK_FILE, SWEEP_BUSY)
    lock.acquire()
    try:
        if is_sweep(d):  # again, under the lock
            check_same_sweep(load_sweep(d), spec)
        text = yaml_text(spec)
        path = d / SWEEP_FILE
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            write_file(path, text.encode())
    except BaseException:
        lock.release()
        raise
    return lock


def yaml_text(spec: Sweep) -> str:
    """``sweep.yaml`` of a sweep (plain YAML; ``load_sweep`` reads it back)."""
    return dump_yaml(spec.as_dict())
