"""Bad input, second round (issue 24: the library face, resource bombs, input silently
accepted, messages that mislead or flood): each case is one ``error:`` line (exit 1) or a
``SpwrapError`` from the Python API, no traceback, the run's files unchanged, and the
refusal well under 1 GB of memory (the process's peak, ``ru_maxrss``, grows by less).

The command-line table works like tests/test_bad_inputs.py's: a setup breaks a copy of a
tiny finished run (or a scratch folder), then the console script runs in this process.
"""

from __future__ import annotations

import os
import resource
import shutil
import sqlite3
import stat
import sys
import time
from functools import partial
from pathlib import Path

import pytest
from faultkit import error_line, spwrap, spwrap_inproc, tree_hashes

from spwrap import SelfPlayWrapper, api
from spwrap.errors import SpwrapError
from spwrap_mpe.simple_tag import module_name, simple_tag

TAG = module_name()
BASE = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]
GB = 1 << 30

# a 1 KB "billion laughs": 9 levels of 9 aliases, 387 M strings when expanded
BOMB = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{n}: &{n} [{', '.join([f'*{p}'] * 9)}]\n" for p, n in zip("abcdefgh", "bcdefghi")
)
# the same bomb as one flow list, for a key=value (no braces: the table formats its args)
BOMB_FLOW = (
    "[&a [lol, lol, lol, lol, lol, lol, lol, lol, lol], "
    + ", ".join(f"&{n} [{', '.join([f'*{p}'] * 9)}]" for p, n in zip("abcdefgh", "bcdefghi"))
    + "]"
)
DEEP_YAML = "a: " + "[" * 5000 + "]" * 5000 + "\n"
DEEP_TOML = "a = " + "[" * 5000 + "]" * 5000 + "\n"
LONG = "x" * 200_000


def peak_rss() -> int:
    """This process's peak resident memory in bytes (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


# --- setups --------------------------------------------------------------------------
def nothing(run: Path, tmp: Path) -> None:
    pass


def file_in_tmp(name: str, text: str | bytes):
    def setup(run: Path, tmp: Path) -> None:
        p = tmp / name
        p.write_bytes(text if isinstance(text, bytes) else text.encode())

    return setup


def write(rel: str, text: str):
    def setup(run: Path, tmp: Path) -> None:
        (run / rel).write_text(text)

    return setup


def fifo(rel: str, in_run: bool = True):
    def setup(run: Path, tmp: Path) -> None:
        p = (run if in_run else tmp) / rel
        if p.exists():
            p.unlink()
        os.mkfifo(p)

    return setup


def link_config_to(target: str):
    def setup(run: Path, tmp: Path) -> None:
        (run / "config.yaml").unlink()
        (run / "config.yaml").symlink_to(target)

    return setup


def sql(*statements: str):
    def setup(run: Path, tmp: Path) -> None:
        conn = sqlite3.connect(run / "run.db")
        for s in statements:
            conn.execute(s)
        conn.commit()
        conn.close()

    return setup


def linked_version(run: Path, tmp: Path) -> None:
    """A version file replaced by a link to a copy of itself (same bytes, same hash)."""
    p = run / "archive" / "prey" / "prey-p0-v0001.safetensors"
    shutil.copy(p, tmp / "elsewhere.safetensors")
    p.unlink()
    p.symlink_to(tmp / "elsewhere.safetensors")


R = "{run}"
NEW = "run_dir={tmp}/new"
SWEEP_NEW = "sweep_dir={tmp}/new"
N20 = ",".join(str(i) for i in range(1, 21))
CASES = [
    # 2. resource bombs: every file read is bounded, every count refused above a stated size
    ("config-alias-bomb", file_in_tmp("b.yaml", BOMB), ["run", "-c", "{tmp}/b.yaml", NEW], "alias"),
    (
        "config-recursive-alias",
        file_in_tmp("r.yaml", "env: toy\nx: &a [*a]\n"),
        ["run", "-c", "{tmp}/r.yaml", NEW],
        "recursive",
    ),
    ("config-dev-zero", nothing, ["run", "--config", "/dev/zero", NEW], "not a regular file"),
    ("config-fifo", fifo("f.yaml", False), ["run", "-c", "{tmp}/f.yaml", NEW], "regular file"),
    (
        "config-deep-yaml",
        file_in_tmp("d.yaml", DEEP_YAML),
        ["run", "-c", "{tmp}/d.yaml", NEW],
        "64",
    ),
    (
        "config-deep-toml",
        file_in_tmp("d.toml", DEEP_TOML),
        ["run", "-c", "{tmp}/d.toml", NEW],
        "64",
    ),
    (
        "config-too-large",
        file_in_tmp("big.yaml", "env: toy\n" + "# x\n" * 400_000),
        ["run", "-c", "{tmp}/big.yaml", NEW],
        "bytes",
    ),
    (
        "value-deep-json",
        nothing,
        ["run", "env=toy", "env.kwargs=" + "[" * 300 + "]" * 300, NEW],
        "64",
    ),
    (
        "value-alias-bomb",
        nothing,
        ["run", "env=toy", f"env.kwargs={BOMB_FLOW}", NEW],
        "alias",
    ),
    ("run-config-alias-bomb", write("config.yaml", BOMB), ["tournament", R], "alias"),
    ("run-config-deep", write("config.yaml", DEEP_YAML), ["play", R], "64"),
    ("run-config-fifo", fifo("config.yaml"), ["tournament", R], "is a FIFO (named pipe)"),
    ("run-config-dev-zero", link_config_to("/dev/zero"), ["gauntlet", R], "is a symbolic link"),
    ("resume-config-alias-bomb", write("config.yaml", BOMB), ["resume", R, "rounds=3"], "alias"),
    ("report-sweep-alias-bomb", write("sweep.yaml", BOMB), ["report", R], "alias"),
    ("report-sweep-deep", write("sweep.yaml", DEEP_YAML), ["report", R], "64"),
    (
        "sweep-file-alias-bomb",
        file_in_tmp("s.yaml", BOMB),
        ["sweep", "-c", "{tmp}/s.yaml", SWEEP_NEW],
        "alias",
    ),
    ("tournament-episodes-huge", nothing, ["tournament", R, "episodes=2000000000"], "1000000"),
    ("gauntlet-episodes-huge", nothing, ["gauntlet", R, f"episodes={10**12}"], "1000000"),
    ("tournament-n-envs-huge", nothing, ["tournament", R, f"n_envs={10**9}"], "4096"),
    (
        "sweep-grid-3m-runs",
        nothing,
        [
            "sweep",
            "env=toy",
            *(f"{k}={N20}" for k in ("seed", "rounds", "n_envs", "elo_k")),
            f"steps_per_round={N20}",
            SWEEP_NEW,
        ],
        "more than the 10000",
    ),
    (
        "frame-stack-huge",
        nothing,
        ["run", "env=toy", f"env.wrappers=frame_stack_v1:stack_size={10**8}", NEW],
        "GiB",
    ),
    (
        "delay-huge",
        nothing,
        ["run", "env=toy", f"env.wrappers=delay_observations_v0:delay={10**8}", NEW],
        "lower delay",
    ),
    (
        "max-observation-huge",
        nothing,
        ["run", "env=toy", f"env.wrappers=max_observation_v0:memory={10**8}", NEW],
        "lower memory",
    ),
    # 6. wrong input silently accepted
    (
        "sweep-same-after-parsing",
        nothing,
        ["sweep", "env=toy", "seed=1,1.0", SWEEP_NEW],
        "same run",
    ),
    ("sweep-same-literal", nothing, ["sweep", "env=toy", "seed=1,01", SWEEP_NEW], "twice"),
    (
        "sweep-same-bool",
        nothing,
        ["sweep", "env=toy", "check_finite=true,True", SWEEP_NEW],
        "twice",
    ),
    (
        "config-twice",
        file_in_tmp("a.yaml", "env: toy\n"),
        ["run", "-c", "{tmp}/a.yaml", "--config", "{tmp}/a.yaml", NEW],
        "--config is given 2 times",
    ),
    (
        "sweep-config-twice",
        file_in_tmp("a.yaml", "env: toy\n"),
        ["sweep", "-c", "{tmp}/a.yaml", "-c", "{tmp}/a.yaml", SWEEP_NEW],
        "--config is given 2 times",
    ),
    (
        "sweep-nested-and-dotted",
        file_in_tmp(
            "g.yaml",
            "base: {env: toy}\ngrid:\n  env: {max_cycles: [5, 9]}\n  env.max_cycles: [3]\n",
        ),
        ["sweep", "-c", "{tmp}/g.yaml", SWEEP_NEW],
        "grid sets env.max_cycles twice",
    ),
    ("bool-as-count", nothing, ["run", "env=toy", "rounds=true", NEW], "boolean"),
    (
        "bool-as-count-in-file",
        file_in_tmp("t.yaml", "env: toy\nn_envs: true\n"),
        ["run", "-c", "{tmp}/t.yaml", NEW],
        "boolean",
    ),
    ("bool-as-plugin-count", nothing, ["run", "env=toy", "algo.n_steps=false", NEW], "boolean"),
    ("bool-as-seed", nothing, ["run", "env=toy", "seed=true", NEW], "boolean"),
    ("bool-as-episodes", nothing, ["tournament", R, "episodes=true"], "boolean"),
    ("sweep-bool-threads", nothing, ["sweep", "env=toy", "threads=true", SWEEP_NEW], "boolean"),
    (
        "clip-reward-bounds-crossed",
        nothing,
        ["run", "env=toy", "env.wrappers=clip_reward_v0:lower_bound=3,upper_bound=1", NEW],
        "lower_bound=3 is above upper_bound=1",
    ),
    (
        "normalize-obs-bounds-crossed",
        nothing,
        ["run", "env=toy", "env.wrappers=normalize_obs_v0:env_min=1,env_max=0", NEW],
        "env_min=1 is above env_max=0",
    ),
    (
        "clip-reward-nan",
        nothing,
        ["run", "env=toy", "env.wrappers=clip_reward_v0:lower_bound=nan", NEW],
        "finite number",
    ),
    ("tournament-seed-negative", nothing, ["tournament", R, "seed=-5"], "0 to 4294967295"),
    ("tournament-seed-huge", nothing, ["tournament", R, f"seed={2**33}"], "0 to 4294967295"),
    (
        "tournament-seeds-run-past",
        nothing,
        ["tournament", R, f"seed={2**32 - 2}", "episodes=3"],
        "reaches seed 4294967296",
    ),
    ("gauntlet-seed-negative", nothing, ["gauntlet", R, "seed=-1"], "0 to 4294967295"),
    ("crosstest-seed-huge", nothing, ["crosstest", R, R, f"seed={2**40}"], "0 to 4294967295"),
    ("report-seed-negative", nothing, ["report", R, "seed=-1"], "0 to 4294967295"),
    ("play-seed-huge", nothing, ["play", R, "--seed", str(2**33)], "0 to 4294967295"),
    (
        "sweep-pattern-matches-none",
        nothing,
        [
            "sweep",
            "env=pettingzoo",
            f"env.module={TAG}",
            "teams.predator=adversary_*",
            "teams.prey=agnt_*",
            "seed=0,1",
            SWEEP_NEW,
        ],
        "'agnt_*' matches no agent",
    ),
    (
        "sweep-one-cell-pattern-wrong",
        nothing,
        [
            "sweep",
            "env=pettingzoo",
            f"env.module={TAG}",
            "teams.predator=adversary_*",
            "teams.prey=agent_*,agnt_*",
            SWEEP_NEW,
        ],
        "in run teams.prey-agnt_",
    ),
    (
        "sweep-factory-not-a-factory",
        nothing,
        ["sweep", "env=pettingzoo", "env.module=os:getcwd,os:system", "teams.a=x", SWEEP_NEW],
        "not an env factory",
    ),
    # 7. messages that mislead or flood
    ("long-value-cut", nothing, ["run", "env=toy", f"rounds={LONG}", NEW], "more characters"),
    ("long-name-cut", nothing, ["run", "env=toy", f"sampler={LONG}", NEW], "more characters"),
    ("long-option-cut", nothing, ["tournament", R, f"every={LONG}"], "more characters"),
    ("long-wrapper-cut", nothing, ["run", "env=toy", f"env.wrappers={LONG}", NEW], "more"),
    ("nan-count", nothing, ["run", "env=toy", "rounds=nan", NEW], "nan is not a number"),
    ("inf-count", nothing, ["run", "env=toy", "n_envs=inf", NEW], "inf is not a number"),
    ("nan-episodes", nothing, ["tournament", R, "episodes=nan"], "not a number"),
    ("references-empty", nothing, ["gauntlet", R, "references="], "random"),
    ("references-commas", nothing, ["gauntlet", R, "references=,,"], "bots"),
    (
        "wrapper-does-not-fit",
        nothing,
        ["run", "env=toy", "env.wrappers=color_reduction_v0", NEW],
        "does not fit",
    ),
    ("version-file-a-link", linked_version, ["tournament", R, "every=1"], "link"),
    # 1. a run database's values read as untrusted
    (
        "db-text-round",
        sql("UPDATE versions SET round = 'x' WHERE id = 'prey-p0-v0001'"),
        ["tournament", R],
        "column 'round'",
    ),
    (
        "db-text-round-report",
        sql("UPDATE versions SET round = 'x' WHERE id = 'prey-p0-v0001'"),
        ["report", R],
        "column 'round'",
    ),
    (
        "db-text-round-export",
        sql("UPDATE versions SET round = 'x' WHERE id = 'prey-p0-v0001'"),
        ["export", R, "team=prey", "out={tmp}/p.onnx"],
        "column 'round'",
    ),
    (
        "db-text-round-resume",
        sql("UPDATE versions SET round = 'x' WHERE id = 'prey-p0-v0001'"),
        ["resume", R, "rounds=3"],
        "column 'round'",
    ),
    (
        "db-round-huge",
        sql(f"UPDATE versions SET round = {2**40} WHERE id = 'prey-p0-v0001'"),
        ["tournament", R],
        "never writes",
    ),
    (
        "db-float-length",
        sql("UPDATE episodes SET length = 1.5"),
        ["resume", R, "rounds=3"],
        "column 'length'",
    ),
    (
        "db-blob-sha",
        sql("UPDATE versions SET sha256 = X'00ff' WHERE id = 'prey-p0-v0001'"),
        ["play", R],
        "column 'sha256'",
    ),
    (
        "db-text-timesteps",
        sql("UPDATE versions SET timesteps = '12abc'"),
        ["gauntlet", R],
        "column 'timesteps'",
    ),
]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("hostile") / "run"
    api.run([*BASE, f"run_dir={d}"])
    return d


def test_the_table_ids_are_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize("name, setup, args, fragment", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_short_line_quickly_and_the_run_is_unchanged(
    base_run, tmp_path, name, setup, args, fragment
):
    run = tmp_path / "run"
    shutil.copytree(base_run, run, symlinks=True)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    setup(run, scratch)
    before = tree_hashes(run)
    peak, start = peak_rss(), time.monotonic()
    res = spwrap_inproc(*[a.format(run=run, tmp=scratch) for a in args])
    seconds, grown = time.monotonic() - start, peak_rss() - peak
    line = error_line(res)
    assert fragment in line, line
    assert len(line) < 2100, len(line)  # a value is cut, never echoed whole
    assert "AssertionError" not in line and "Traceback" not in line
    assert tree_hashes(run) == before
    assert not (scratch / "new").exists()  # nothing made for a refused run or sweep
    assert grown < GB, f"peak memory grew by {grown / GB:.2f} GB"
    assert seconds < 120, seconds  # generous: a loaded 2-core machine; a bomb takes minutes


def test_an_alias_bomb_is_refused_in_a_subprocess_under_1_gb(tmp_path):
    """The whole command in its own process: its peak memory is its own."""
    (tmp_path / "b.yaml").write_text(BOMB)
    code = (
        "import resource, sys\n"
        "from spwrap.config.tree import load_file\n"
        "from spwrap.errors import SpwrapError\n"
        "try:\n"
        f"    load_file({str(tmp_path / 'b.yaml')!r})\n"
        "except SpwrapError as exc:\n"
        "    print(exc)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    import subprocess

    start = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.splitlines()
    assert "alias" in out[0]
    assert int(out[1]) * 1024 < GB
    assert time.monotonic() - start < 60
    res = spwrap("run", "-c", tmp_path / "b.yaml", f"run_dir={tmp_path}/new", timeout=120)
    assert "alias" in error_line(res)


# --- the read-only run ---------------------------------------------------------------
@pytest.fixture
def read_only_run(base_run, tmp_path):
    run = tmp_path / "ro"
    shutil.copytree(base_run, run)
    for p in run.glob("run.db-*"):
        p.unlink()
    modes = []
    for p in sorted(run.rglob("*"), reverse=True) + [run]:
        modes.append((p, p.stat().st_mode))
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    yield run
    for p, mode in reversed(modes):
        p.chmod(mode)


@pytest.fixture(params=["chmod", "access"])
def no_write_access(request, monkeypatch, read_only_run):
    """``chmod``: the files' modes (root ignores them: skipped there); ``access``: the store's
    permission check says no (what a non-root user's read-only mount says)."""
    if request.param == "chmod" and os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    if request.param == "access":
        import spwrap.storage.store as store

        real = os.access

        def access(p, mode):
            inside = Path(p).resolve().is_relative_to(read_only_run.resolve())
            return real(p, mode) and not (mode & os.W_OK and inside)

        monkeypatch.setattr(store.os, "access", access)
    return read_only_run


def test_a_read_only_run_is_played_and_a_writer_says_read_only(no_write_access, tmp_path):
    read_only_run = no_write_access
    before = tree_hashes(read_only_run)
    played = spwrap_inproc("play", read_only_run)
    assert played.code == 0, played.stderr[-2000:]
    exported = spwrap_inproc("export", read_only_run, "team=prey", f"out={tmp_path}/p.onnx")
    assert exported.code == 0, exported.stderr[-2000:]
    line = error_line(spwrap_inproc("tournament", read_only_run))
    assert "read-only" in line and "unable to open" not in line, line
    assert tree_hashes(read_only_run) == before


# --- the library face ----------------------------------------------------------------
SIMPLE_TAG = simple_tag()
TEAMS = {"predator": "adversary_*", "prey": "agent_*"}
ENV_FN = partial(
    SIMPLE_TAG.parallel_env,
    num_good=1,
    num_adversaries=1,
    num_obstacles=0,
    max_cycles=25,
    continuous_actions=True,
)


def ctor(**kw):
    def call(run_dir: Path) -> None:
        args = {"env_fn": ENV_FN, "teams": TEAMS, "run_dir": run_dir, "n_envs": 1} | kw
        SelfPlayWrapper(**args).close()

    return call


CTOR_CASES = [
    ("teams-int", ctor(teams=5), "teams must be a mapping"),
    ("teams-none", ctor(teams=None), "teams must be a mapping"),
    ("teams-list", ctor(teams=["adversary_*", "agent_*"]), "teams must be a mapping"),
    ("teams-one", ctor(teams={"prey": "agent_*"}), "at least two teams"),
    ("teams-pattern-int", ctor(teams={"predator": 5, "prey": "agent_*"}), "glob patterns"),
    ("teams-pattern-none", ctor(teams={"predator": None, "prey": "agent_*"}), "glob patterns"),
    ("teams-name-int", ctor(teams={1: "adversary_*", "prey": "agent_*"}), "team names"),
    ("n-envs-text", ctor(n_envs="8"), "n_envs must be an int"),
    ("n-envs-bool", ctor(n_envs=True), "n_envs must be an int"),
    ("n-envs-float", ctor(n_envs=2.0), "n_envs must be an int"),
    ("n-envs-zero", ctor(n_envs=0), "out of range"),
    ("n-envs-huge", ctor(n_envs=2_000_000), "memory"),
    ("seed-negative", ctor(seed=-1), "0 to 4294967295"),
    ("seed-huge", ctor(seed=2**70), "0 to 4294967295"),
    ("seed-text", ctor(seed="0"), "seed must be an int"),
    ("sampler-int", ctor(sampler=5), "sampler must be"),
    ("sampler-params-list", ctor(sampler_params=[1]), "sampler_params must be"),
    ("run-dir-int", ctor(run_dir=5), "run_dir must be a path"),
    ("switch-int", ctor(switch=1), "switch must be"),
    ("deterministic-text", ctor(deterministic_opponents="yes"), "True or False"),
    ("registry-int", ctor(registry=5), "registry must be"),
    ("sampler-unknown", ctor(sampler="unifrom"), "did you mean 'uniform'"),
    ("sampler-param-bool-count", ctor(sampler="ensemble", sampler_params={"k": True}), "boolean"),
]


@pytest.mark.parametrize("name, call, fragment", CTOR_CASES, ids=[c[0] for c in CTOR_CASES])
def test_the_constructor_checks_every_argument_before_writing(tmp_path, name, call, fragment):
    run_dir = tmp_path / "sp"
    with pytest.raises(SpwrapError) as info:
        call(run_dir)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg, msg
    assert not run_dir.exists() or not any(run_dir.iterdir())


@pytest.fixture(scope="module")
def wrapper_run(tmp_path_factory):
    """A wrapper's run with one version per team, closed; and its models."""
    from stable_baselines3 import PPO

    d = tmp_path_factory.mktemp("hostile-sp") / "sp"
    sp = SelfPlayWrapper(ENV_FN, TEAMS, run_dir=d, n_envs=1)
    models = {t: PPO("MlpPolicy", sp.vec_env(t), n_steps=16, batch_size=16, seed=0) for t in TEAMS}
    for t, m in models.items():
        sp.add_version(t, m)
    sp.close()
    return d, models


def add(team, model_of=None, **kw):
    def call(sp, models):
        sp.add_version(team, models["prey"] if model_of is None else model_of, **kw)

    return call


def method(name, *args, **kw):
    def call(sp, models):
        getattr(sp, name)(*args, **kw)

    return call


METHOD_CASES = [
    ("round-text", add("prey", round="x"), "round must be an int"),
    ("round-huge", add("prey", round=2**70), "out of range"),
    ("round-bool", add("prey", round=True), "round must be an int"),
    ("round-float", add("prey", round=1.0), "round must be an int"),
    ("round-below-minus-one", add("prey", round=-2), "out of range"),
    ("model-not-a-model", add("prey", model_of="a model"), "must be an SB3 model"),
    ("model-int", add("prey", model_of=0), "must be an SB3 model"),
    ("team-list", add(["prey"]), "team must be a team name"),
    ("team-unknown", add("wolf"), "unknown team 'wolf'"),
    ("save-every-text", method("callback", "prey", save_every="10"), "save_every must be an int"),
    ("save-every-zero", method("callback", "prey", save_every=0), "out of range"),
    ("save-every-float", method("callback", "prey", save_every=1.5), "save_every must be an int"),
    ("save-every-huge", method("callback", "prey", save_every=2**70), "out of range"),
    ("verbose-text", method("callback", "prey", verbose="1"), "verbose must be an int"),
    ("vec-env-int", method("vec_env", 5), "team must be a team name"),
    ("versions-none", method("versions", None), "team must be a team name"),
    ("flush-dict", method("flush", {}), "team must be a team name"),
]


@pytest.mark.parametrize("name, call, fragment", METHOD_CASES, ids=[c[0] for c in METHOD_CASES])
def test_the_methods_check_their_arguments_before_writing(
    wrapper_run, tmp_path, name, call, fragment
):
    src, models = wrapper_run
    run_dir = tmp_path / "sp"
    shutil.copytree(src, run_dir)
    sp = SelfPlayWrapper.open(run_dir)  # opening rewrites metrics.csv: hashed after it
    before = tree_hashes(run_dir)
    try:
        with pytest.raises(SpwrapError) as info:
            call(sp, models)
    finally:
        sp.close()
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg, msg
    assert tree_hashes(run_dir) == before
    sp = SelfPlayWrapper.open(run_dir)  # the run still opens: nothing bad was stored
    sp.close()


def test_open_refuses_a_crafted_database_in_one_line(wrapper_run, tmp_path):
    src, _ = wrapper_run
    run_dir = tmp_path / "sp"
    shutil.copytree(src, run_dir)
    sql("UPDATE versions SET round = 'x'")(run_dir, tmp_path)
    with pytest.raises(SpwrapError, match="column 'round'"):
        SelfPlayWrapper.open(run_dir)
    with pytest.raises(SpwrapError, match="run_dir must be a path"):
        SelfPlayWrapper.open(5)  # type: ignore[arg-type]
