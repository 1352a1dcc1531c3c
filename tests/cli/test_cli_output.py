"""What the command line prints around the commands: its version, its help, and output that
a pipe or a file gets whole (no line broken at 80 columns)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

import spwrap
from spwrap.cli.root import app

runner = CliRunner()


def test_version_prints_the_package_version_and_exits_0():
    res = subprocess.run(
        [sys.executable, "-m", "spwrap.cli", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout == f"spwrap {spwrap.__version__}\n"
    # play's own --version (TEAM=VERSION) is still play's
    res = runner.invoke(app, ["play", "--help"])
    assert "TEAM=VERSION" in " ".join(res.output.split())


def test_help_names_the_onnx_extra_whole():
    for args in (["--help"], ["export", "--help"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 0, res.output
        text = " ".join(res.output.split())
        assert "spwrap[onnx]" in text and "needs spwrap)" not in text, text


@pytest.mark.slow  # a real run in a subprocess
def test_piped_output_keeps_a_long_path_on_one_line(tmp_path):
    run = tmp_path / ("a-run-directory-with-a-long-name-" * 3) / "toy"
    assert len(str(run)) > 100
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "spwrap.cli",
            "run",
            "-q",
            "env=toy",
            "rounds=1",
            "steps_per_round=64",
            "n_envs=1",
            "algo.n_epochs=1",
            f"run_dir={run}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert res.returncode == 0, res.stderr
    assert f"run: {run}\n" in res.stdout, res.stdout
    res = subprocess.run(
        [sys.executable, "-m", "spwrap.cli", "tournament", str(run / "missing")],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1, res.stderr
