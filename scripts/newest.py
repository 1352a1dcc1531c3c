"""The smoke tests on the newest releases that the pyproject files allow, beside the lock.

``.ci/run`` tests on ``requirements/dev.lock``, which a new release elsewhere cannot break. This
catches the next breaking release before a user does: it makes a virtual environment of its
own, installs spwrap and every pack into it with pip resolving the newest releases their
ranges allow (torch excepted: the CPU build 2.13.0 from the local wheel directory, as the
lock has), and runs the smoke subset (:data:`SMOKE`). When a test fails it names the release
that broke it: it puts each package whose version differs from the lock back to the lock's
version, one at a time, and reruns the failing tests; the first one that makes them pass is
the culprit::

    error: mpe2 1.2.0 breaks spwrap (requirements/dev.lock has 1.1.1): 5 smoke test files fail
    with it and pass with 1.1.1; add an upper bound (mpe2<1.2) or fix spwrap, then bash scripts/lock.sh

Run as ``python3 scripts/newest.py [--pin PKG==VERSION ...] [--keep DIR]``; ``--pin`` installs
that release instead of the newest (to see the check fail on a known-bad one).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements" / "dev.lock"
#: One or two test files per dependency: torch, SB3, gymnasium and PettingZoo (trainer, the
#: packs), mpe2, pybullet, SuperSuit (wrappers), pydantic and PyYAML (config), typer and
#: rich (CLI), scipy, openskill and matplotlib (evaluation), onnx and onnxruntime (export),
#: safetensors (archive), sb3-contrib.
SMOKE = [
    "tests/config/test_config.py",
    "tests/training/test_trainer.py",
    "tests/env/test_envpacks.py",
    "tests/env/test_env_wrappers.py",
    "tests/cli/test_cli.py",
    "tests/evaluation/test_evaluation_tournament.py",
    "tests/evaluation/test_evaluation_ratings.py",
    "tests/policies/test_export.py",
    "tests/wrapper/test_wrapper.py",
    "tests/storage/test_archive.py",
    "plugins/spwrap_mpe/tests",
    "plugins/spwrap_arena/tests/test_arena_env.py",
    "plugins/spwrap_drones/tests/test_drones_env.py",
    "plugins/spwrap_sb3_contrib/tests",
]
EXTRAS = "[dev,onnx]"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked() -> dict[str, str]:
    """Package -> version, as the lock has them."""
    pins = re.findall(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^ \\\n]+)", LOCK.read_text(), re.M)
    return {_norm(n): v for n, v in pins}


def installed(py: Path) -> dict[str, str]:
    out = subprocess.run(
        [str(py), "-m", "pip", "list", "--format=json", "--exclude-editable"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {_norm(p["name"]): p["version"] for p in json.loads(out)}


def pip(py: Path, *args: str) -> None:
    cmd = [str(py), "-m", "pip", "--disable-pip-version-check", "-q", "install", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-5:])
        sys.exit(f"error: pip install {' '.join(args)} failed:\n{tail}")


def pytest(py: Path, tests: list[str], xml: Path) -> list[str]:
    """Run ``tests``; the files of those that failed or errored (empty: all passed)."""
    cmd = [str(py), "-m", "pytest", "-q", "-n", "2", "-m", "not slow", "-p", "no:cacheprovider"]
    done = subprocess.run([*cmd, f"--junitxml={xml}", *tests], cwd=ROOT, check=False)
    if done.returncode == 0:
        return []
    if not xml.is_file():
        return tests
    failed: list[str] = []
    for case in ET.parse(xml).iter("testcase"):
        if case.find("failure") is None and case.find("error") is None:
            continue
        # the test's file: the longest dotted prefix of its class (or, for a collection
        # error, of its name) that is a file here
        parts = (case.get("classname") or case.get("name") or "").split(".")
        for k in range(len(parts), 0, -1):
            path = "/".join(parts[:k]) + ".py"
            if (ROOT / path).is_file():
                if path not in failed:
                    failed.append(path)
                break
    return failed or tests


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pin", action="append", default=[], help="PKG==VERSION instead")
    parser.add_argument("--keep", help="make the environment here and keep it")
    args = parser.parse_args()
    start = time.monotonic()
    where = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="spwrap-newest-"))
    try:
        subprocess.run([sys.executable, "-m", "venv", str(where / "venv")], check=True)
        py = where / "venv" / "bin" / "python"
        pip(py, "--upgrade", "pip")
        pip(py, "torch==2.13.0")  # the CPU build first: anything else would pull CUDA's
        plugins = [f"-e{p}" for p in sorted(str(p) for p in (ROOT / "plugins").glob("*/"))]
        pip(py, "--upgrade", f"-e{ROOT}{EXTRAS}", "pytest-xdist", *plugins, *args.pin)
        lock, now = locked(), installed(py)
        drift = {n: (v, lock[n]) for n, v in sorted(now.items()) if n in lock and lock[n] != v}
        print(
            "newer or other than the lock: "
            + (", ".join(f"{n} {v} (lock {was})" for n, (v, was) in drift.items()) or "nothing")
        )
        failed = pytest(py, SMOKE, where / "smoke.xml")
        took = time.monotonic() - start
        if not failed:
            print(f"the newest releases pass the smoke tests ({took:.0f} s)")
            return 0
        print(
            f"{len(failed)} smoke test files fail on the newest releases; looking for the release"
        )
        for name, (new, old) in drift.items():
            if name in ("pip", "setuptools", "wheel"):
                continue
            pip(py, "--no-deps", f"{name}=={old}")
            still = pytest(py, failed, where / "retry.xml")
            pip(py, "--no-deps", f"{name}=={new}")
            if not still:
                bound = ".".join(new.split(".")[:2])
                print(
                    f"error: {name} {new} breaks spwrap (requirements/dev.lock has {old}): "
                    f"{len(failed)} smoke test files fail with it and pass with {old}; add an upper "
                    f"bound ({name}<{bound}) or fix spwrap, then bash scripts/lock.sh"
                )
                return 1
        if not drift:
            print("error: the smoke tests fail with the lock's own versions: spwrap broke them")
            return 1
        print(
            "error: the newest releases break spwrap and no single one of these alone: "
            + ", ".join(f"{n} {v} (lock {was})" for n, (v, was) in drift.items())
        )
        return 1
    finally:
        if not args.keep:
            shutil.rmtree(where, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
