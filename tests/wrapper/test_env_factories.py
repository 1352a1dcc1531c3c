"""Env factories as SB3 and PettingZoo users write them: any callable trains; a run records
the ones another process can import, and a crafted run leads to nothing but an env factory."""

from __future__ import annotations

import importlib
import sys
import textwrap
import warnings
from functools import partial
from pathlib import Path

import pytest
import yaml
from stable_baselines3 import PPO
from typer.testing import CliRunner

from spwrap import SelfPlayWrapper, api
from spwrap.cli.root import app
from spwrap.env.envref import UnnamedEnvWarning, env_ref
from spwrap.errors import ConfigError
from spwrap_mpe.simple_tag import simple_tag

SIMPLE_TAG = simple_tag()
TEAMS = {"predator": "adversary_*", "prey": "agent_*"}

#: a user's own module, next to the script (what ``python train.py`` users write)
MYENVS = """
from shutil import rmtree as wipe  # re-exports: never called by a run's name
from subprocess import run

from spwrap_mpe.simple_tag import simple_tag


def make_env(max_cycles=10, render_mode=None):
    return simple_tag().parallel_env(
        num_obstacles=0, max_cycles=max_cycles, continuous_actions=True, render_mode=render_mode
    )


def not_an_env(**kwargs):
    return {"kwargs": kwargs}
"""


@pytest.fixture
def myenvs(tmp_path, monkeypatch):
    """``myenvs``, a module of the user's own, importable (as from ``PYTHONPATH``)."""
    folder = tmp_path / "src"
    folder.mkdir()
    (folder / "myenvs.py").write_text(MYENVS)
    monkeypatch.syspath_prepend(str(folder))
    sys.modules.pop("myenvs", None)
    yield importlib.import_module("myenvs")
    sys.modules.pop("myenvs", None)


def wrapper_run(run: Path, env_fn) -> None:
    with SelfPlayWrapper(env_fn, TEAMS, run_dir=run, n_envs=1) as sp:
        for team in TEAMS:
            sp.add_version(team, PPO("MlpPolicy", sp.vec_env(team), n_steps=8, batch_size=8))


def cli(*args: str):
    return CliRunner().invoke(app, list(args))


def one_line_error(result) -> str:
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


def test_a_function_of_the_users_module_under_any_name_is_recorded(tmp_path, myenvs):
    run = tmp_path / "named"
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnnamedEnvWarning)
        wrapper_run(run, partial(myenvs.make_env, max_cycles=8))
    env = yaml.safe_load((run / "config.yaml").read_text())["env"]
    assert env["module"] == "myenvs:make_env" and env["kwargs"] == {"max_cycles": 8}
    assert "unnamed" not in env or not env["unnamed"]
    result = cli("play", str(run))  # rebuilt by name in the evaluating process
    assert result.exit_code == 0, result.output
    assert "after 8 steps" in " ".join(result.output.split())


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (lambda: lambda: SIMPLE_TAG.parallel_env(), "is a lambda"),
        (lambda: partial(SIMPLE_TAG.parallel_env, 1), "positional arguments"),
        (lambda: partial(SIMPLE_TAG.parallel_env, max_cycles=(25,)), "change when written"),
        (lambda: print, "not a Python function"),
    ],
    ids=["lambda", "positional", "tuple-kwargs", "builtin"],
)
def test_a_factory_without_a_name_says_why(make, why):
    ref = env_ref(make())
    assert ref.module == "" and why in ref.unnamed


def test_a_nested_function_and_a_non_callable():
    def parallel_env():
        return SIMPLE_TAG.parallel_env()

    assert "inside a function" in env_ref(parallel_env).unnamed
    with pytest.raises(ConfigError, match="must be a callable"):
        SelfPlayWrapper(42, TEAMS)  # type: ignore[arg-type]


def test_a_lambda_trains_and_its_run_names_the_fix(tmp_path, myenvs):
    run = tmp_path / "lambda"
    with pytest.warns(UnnamedEnvWarning, match="is a lambda"):
        wrapper_run(run, lambda: myenvs.make_env(max_cycles=6))
    env = yaml.safe_load((run / "config.yaml").read_text())["env"]
    assert env["module"] == "" and "is a lambda" in env["unnamed"]
    for command in ("tournament", "gauntlet", "report", "play"):
        line = one_line_error(cli(command, str(run)))
        assert "no importable name" in line and "env_fn=" in line and "env.module=" in line
    result = cli("play", str(run), "env.module=myenvs:make_env")  # the command-line fix
    assert result.exit_code == 0, result.output
    assert "after 10 steps" in " ".join(result.output.split())
    played = api.play(run, env_fn=lambda: myenvs.make_env(max_cycles=6))  # the library fix
    assert played.length == 6
    res = api.tournament(run, env_fn=lambda: myenvs.make_env(max_cycles=6), episodes=1)
    assert (run / "evaluation" / "tournament.json").is_file() and res.matrices
    with pytest.raises(ConfigError, match="no importable name"):
        api.gauntlet(run, episodes=1)  # the factory was supplied only inside those calls
    with SelfPlayWrapper.open(run, env_fn=lambda: myenvs.make_env(max_cycles=6)) as sp:
        sp.add_version("prey", PPO("MlpPolicy", sp.vec_env("prey"), n_steps=8, batch_size=8))
        assert len(sp.versions("prey")) == 2


def test_api_run_trains_a_script_local_factory(tmp_path, myenvs):
    def make_env():  # what a script defines next to its training code
        return myenvs.make_env(max_cycles=5)

    run = tmp_path / "trained"
    with pytest.warns(UnnamedEnvWarning, match="inside a function"):
        summary = api.run(
            env_fn=make_env,
            teams=TEAMS,
            rounds=1,
            steps_per_round=32,
            n_envs=1,
            run_dir=str(run),
            algo={"name": "ppo", "n_steps": 16, "batch_size": 16, "n_epochs": 1},
        )
    assert summary["versions"] == 4
    assert "inside a function" in api.load_run_config(run).env.params.unnamed
    with pytest.raises(ConfigError, match="no importable name"):
        api.resume(run, rounds=2)
    assert api.resume(run, rounds=2, env_fn=make_env)["rounds"] == 2


CRAFTED = {
    "os:system": {"command": "touch {mark}"},
    "subprocess:run": {"args": ["touch", "{mark}"]},
    "builtins:eval": {},
    "shutil:rmtree": {"path": "{victim}"},
    "yaml:dump": {"data": "x", "stream": None},  # an installed package's function
    "myenvs:run": {"args": ["touch", "{mark}"]},  # a re-export in the user's module
    "myenvs:wipe": {"path": "{victim}"},
    "myenvs:not_an_env": {},  # called (a function of the user's own), but it is no env
}


def test_a_crafted_run_calls_nothing_but_an_env_factory(tmp_path, myenvs):
    run, mark, victim = tmp_path / "run", tmp_path / "MARK", tmp_path / "victim"
    victim.mkdir()
    wrapper_run(run, myenvs.make_env)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    for spec, kwargs in CRAFTED.items():
        text = yaml.safe_dump(kwargs).replace("{mark}", str(mark))
        cfg["env"] |= {
            "module": spec,
            "kwargs": yaml.safe_load(text.replace("{victim}", str(victim))),
        }
        (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        line = one_line_error(cli("play", str(run)))
        if spec == "myenvs:not_an_env":
            assert "returned dict, not a PettingZoo ParallelEnv" in line, line
        else:
            assert "not an env factory spwrap may call" in line, line
        assert not mark.exists() and victim.is_dir(), spec


def test_the_rule_of_the_users_module(myenvs):
    from spwrap.env.envref import factory_problem, resolve_factory

    assert resolve_factory("myenvs:make_env") is myenvs.make_env
    assert resolve_factory(f"{SIMPLE_TAG.__name__}:parallel_env") is SIMPLE_TAG.parallel_env
    problems = {
        spec: factory_problem(*spec.split(":"), obj, file)
        for spec, obj, file in [
            ("subprocess:run", importlib.import_module("subprocess").run, None),
            ("myenvs:wipe", myenvs.wipe, myenvs.__file__),
        ]
    }
    assert "standard library" in str(problems["subprocess:run"])
    assert "defined elsewhere" in str(problems["myenvs:wipe"])


def test_readme_library_snippet_runs(tmp_path, monkeypatch):
    """README "As a library": a lambda and a script-local factory (the block is run as is)."""
    text = (Path(__file__).parents[2] / "README.md").read_text()
    start = text.index("<!-- snippet: any-env-factory")
    block = text[start:].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    code = textwrap.dedent(block).replace("rounds=20", "rounds=1").replace("rounds=30", "rounds=2")
    code = code.replace("steps_per_round=30_000", "steps_per_round=32")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnnamedEnvWarning)
        exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    assert (tmp_path / "runs" / "lambda" / "run.db").is_file()
    assert (tmp_path / "runs" / "local" / "run.db").is_file()


def test_a_factory_without_a_name_is_refused_for_workers_before_anything_is_written(tmp_path):
    run = tmp_path / "workers"
    with pytest.warns(UnnamedEnvWarning), pytest.raises(ConfigError, match="cannot rebuild"):
        api.run(
            env_fn=lambda: SIMPLE_TAG.parallel_env(),
            teams=TEAMS,
            executor="local",
            population_size=2,
            max_parallel=2,
            run_dir=str(run),
        )
    assert not run.exists()


def test_a_script_run_as_a_module_records_its_factory_and_by_path_says_why(tmp_path):
    import subprocess

    (tmp_path / "train.py").write_text(
        "from spwrap.env.envref import env_ref\n\n\ndef make_env():\n    pass\n\n\n"
        'if __name__ == "__main__":\n    ref = env_ref(make_env)\n'
        "    print(ref.module or ref.unnamed)\n"
    )
    out = {
        how: subprocess.run(
            [sys.executable, *args], cwd=tmp_path, capture_output=True, text=True, check=True
        ).stdout.strip()
        for how, args in {"module": ["-m", "train"], "path": ["train.py"]}.items()
    }
    assert out["module"] == "train:make_env"
    assert "train.py run by path" in out["path"] and "python -m MODULE" in out["path"]
