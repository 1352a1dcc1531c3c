"""scripts/newest.py (the newest-releases check of .ci/run): its smoke subset names test
files that exist, and it reads every package of the lock."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _newest():
    spec = importlib.util.spec_from_file_location("newest", ROOT / "scripts" / "newest.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_smoke_path_exists() -> None:
    missing = [p for p in _newest().SMOKE if not (ROOT / p).exists()]
    assert not missing, f"scripts/newest.py's SMOKE names files that moved: {missing}"


def test_the_lock_is_read_whole() -> None:
    lock = _newest().locked()
    pins = [
        line
        for line in (ROOT / "requirements" / "dev.lock").read_text().splitlines()
        if "==" in line and not line.startswith((" ", "#"))
    ]
    assert len(lock) == len(pins) and lock["torch"] == "2.13.0+cpu" and "mpe2" in lock
