"""The example plugin package (examples/plugin-package) as a user gets it: a wheel in a fresh env.

The wheel is built from a copy of the package (so no build/ or egg-info lands in the repo),
with this interpreter's pip and setuptools (``--no-build-isolation``: no network).

The fresh environment is ``python -m venv --without-pip`` (about a second: no pip, nothing
installed) plus one ``.pth`` file in its site-packages whose ``import site; site.addsitedir(..)``
line adds the site-packages of the interpreter running these tests. ``addsitedir``, unlike a
plain path line, processes that directory's own ``.pth`` files too, so an editable spwrap (its
``__editable__`` ``.pth`` pointing at ``src/``) and its dependencies are importable as they are
here, and nothing is reinstalled (torch alone would take minutes). The fresh site-packages
comes first on ``sys.path``, and the wheel is installed there, not editable, ``--no-deps``: the
package is found only through what the wheel installed (its files, its dist-info, its
``spwrap`` entry point).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "examples" / "plugin-package"
META = tomllib.loads((PACKAGE / "pyproject.toml").read_text())["project"]


def sh(*cmd: str | Path, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "SPWRAP_DISABLE_PLUGIN_AUTOLOAD", "PIP_USER")
    }
    env.update(PYTHONDONTWRITEBYTECODE="1", PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    res = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert res.returncode == 0, f"{cmd} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}"
    return res


@pytest.fixture(scope="module")
def fresh_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A fresh venv with the package's wheel installed; its python, site-packages and a tmp."""
    tmp = tmp_path_factory.mktemp("plugin-package")
    src = tmp / "src-copy"
    shutil.copytree(
        PACKAGE,
        src,
        ignore=shutil.ignore_patterns(
            "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache"
        ),
    )
    sh(
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "--no-index",
        "--no-cache-dir",
        "-w",
        tmp / "dist",
        src,
        cwd=tmp,
    )
    wheels = list((tmp / "dist").glob("*.whl"))
    assert [w.name for w in wheels] == [f"spwrap_capture-{META['version']}-py3-none-any.whl"]
    venv = tmp / "venv"
    sh(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp)
    python = venv / "bin" / "python"
    site = Path(
        sh(
            python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))", cwd=tmp
        ).stdout.strip()
    )
    here = sysconfig.get_path("purelib")
    (site / "_spwrap_dev.pth").write_text(f"import site; site.addsitedir({here!r})\n")
    sh(
        python,
        "-m",
        "pip",
        "install",
        "--no-deps",
        "--no-index",
        "--no-cache-dir",
        wheels[0],
        cwd=tmp,
    )
    return {"python": python, "site": site, "tmp": tmp}


def test_the_wheel_registers_the_pack_and_the_sampler_in_a_fresh_env(fresh_env):
    python, site = fresh_env["python"], fresh_env["site"]
    where = sh(
        python,
        "-c",
        "import spwrap_capture, spwrap; print(spwrap_capture.__file__); print(spwrap.__file__)",
        cwd=fresh_env["tmp"],
    ).stdout.split()
    assert Path(where[0]).is_relative_to(site)  # the wheel's copy, not the source tree
    assert Path(where[1]).is_relative_to(ROOT / "src")  # spwrap seen, not reinstalled
    assert not list(site.glob("spwrap-*.dist-info")) and list(site.glob("spwrap_capture-*"))
    listed = json.loads(
        sh(python, "-m", "spwrap.cli", "plugins", "--json", cwd=fresh_env["tmp"]).stdout
    )
    row = {"package": META["name"], "version": META["version"]}
    assert {"name": "capture", **row} in listed["env_packs"]
    assert {"name": "recent_weighted", **row} in listed["samplers"]
    assert any(s["name"] == "uniform" and s["package"] == "spwrap" for s in listed["samplers"])


@pytest.mark.slow  # installs the plugin into a fresh environment
def test_spwrap_run_trains_on_the_plugin_in_a_fresh_env(fresh_env):
    run = fresh_env["tmp"] / "run"
    res = sh(
        fresh_env["python"],
        "-m",
        "spwrap.cli.root",
        "run",
        "env=capture",
        "sampler=recent_weighted",
        "rounds=1",
        "steps_per_round=64",
        "env.max_cycles=8",
        "n_envs=2",
        "algo.n_epochs=1",
        f"run_dir={run}",
        cwd=fresh_env["tmp"],
    )
    assert (run / "config.yaml").exists() and (run / "run.db").exists(), res.stdout
    assert len(list((run / "archive" / "red").glob("*.safetensors"))) == 2
    assert len(list((run / "archive" / "blue").glob("*.safetensors"))) == 2


@pytest.mark.slow
def test_the_package_tests_pass_in_the_fresh_env(fresh_env):
    res = sh(
        fresh_env["python"],
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        PACKAGE / "tests",
        cwd=fresh_env["tmp"],
    )
    summary = res.stdout.strip().splitlines()[-1]
    assert re.search(r"\b\d{2,} passed", summary) and "failed" not in summary, res.stdout


def test_the_main_suite_does_not_collect_the_package_tests():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
    testpaths = config["ini_options"]["testpaths"]
    assert not any(PACKAGE.is_relative_to(ROOT / path) for path in testpaths)
    assert not (ROOT / "conftest.py").exists() and not (ROOT / "examples" / "conftest.py").exists()
    # pytest run on the package's path takes the package's own config, not spwrap's
    own = tomllib.loads((PACKAGE / "pyproject.toml").read_text())["tool"]["pytest"]
    assert own["ini_options"]["testpaths"] == ["tests"]


def test_check_batched_env_passes_a_faithful_core_and_catches_a_drifting_one(registry):
    from spwrap.testing import check_batched_env

    arena = registry.env_pack("arena")
    check_batched_env(arena, {"max_cycles": 20, "randomize": True}, copies=2, steps=50)

    class Drifting(type(arena)):  # the core's episodes are one step shorter
        def make_batched_env(self, params, n):
            return super().make_batched_env(
                params.model_copy(update={"max_cycles": params.max_cycles - 1}), n
            )

    # the arena observes the elapsed time: the first step already differs
    with pytest.raises(AssertionError, match="learner 'predator', step 0: observations"):
        check_batched_env(Drifting(), {"max_cycles": 20}, copies=2, steps=50)
