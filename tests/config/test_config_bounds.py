"""Bad config input is one ``ConfigError`` line naming the key, the value and the fix; the
order of ``key=value`` arguments never changes the resolved config; a run that cannot fit in
memory is refused before anything is built."""

from __future__ import annotations

from pathlib import Path

import pytest

from spwrap.config.schema import load_config
from spwrap.config.tree import load_file, parse_overrides
from spwrap.env.teams import TeamSpec
from spwrap.errors import ConfigError, TeamSpecError
from spwrap.training import memory as budget
from spwrap.training.memory import check_memory, estimate_memory
from spwrap_mpe.simple_tag import module_name
from tests.faultkit import error_line, spwrap

TAG = module_name()

GiB = 1 << 30


def resolved(args, registry, file=None):
    d = load_config([*args, "run_dir=/tmp/x"], file=file, registry=registry).as_dict()
    return d


# --- order independence -------------------------------------------------------------------
@pytest.mark.parametrize(
    "first, second",
    [
        (["env.max_cycles=77", "env=mpe_tag"], ["env=mpe_tag", "env.max_cycles=77"]),
        (
            ["env=toy", "sampler.latest_ratio=0.5", "sampler=latest"],
            ["env=toy", "sampler=latest", "sampler.latest_ratio=0.5"],
        ),
        (["env=toy", "algo.n_epochs=3", "algo=ppo"], ["env=toy", "algo=ppo", "algo.n_epochs=3"]),
        (
            ["env=toy", "teams.prey.algo.gamma=0.5", "teams.prey.algo=sac"],
            ["env=toy", "teams.prey.algo=sac", "teams.prey.algo.gamma=0.5"],
        ),
        (
            ["env=toy", "teams.prey.algo=sac", "teams.prey=prey_*", "teams.predator=predator_*"],
            ["env=toy", "teams.predator=predator_*", "teams.prey=prey_*", "teams.prey.algo=sac"],
        ),
    ],
)
def test_order_of_arguments_does_not_matter(registry, first, second):
    assert resolved(first, registry) == resolved(second, registry)


def test_plugin_param_before_plugin_name_applies(registry):
    assert resolved(["env.max_cycles=77", "env=mpe_tag"], registry)["env"]["max_cycles"] == 77
    d = resolved(["env=toy", "sampler.latest_ratio=0.5", "sampler=latest"], registry)
    assert d["sampler"] == {**d["sampler"], "name": "latest", "latest_ratio": 0.5}
    d = resolved(["env=toy", "teams.prey.algo.gamma=0.5", "teams.prey.algo=sac"], registry)
    assert d["teams"]["prey"]["algo"]["name"] == "sac"
    assert d["teams"]["prey"]["algo"]["gamma"] == 0.5


def test_later_value_of_the_same_key_wins(registry):
    d = resolved(["env=mpe_tag", "env.max_cycles=5", "env=toy", "env.max_cycles=9"], registry)
    assert d["env"]["name"] == "toy" and d["env"]["max_cycles"] == 9


def test_file_params_apply_to_the_plugin_the_overrides_choose(registry, tmp_path: Path):
    f = tmp_path / "c.yaml"
    f.write_text("env: toy\nsampler:\n  weighting: var\n")
    d = resolved(["sampler=pfsp"], registry, file=f)
    assert d["sampler"]["name"] == "pfsp" and d["sampler"]["weighting"] == "var"
    f.write_text("env:\n  name: mpe_tag\n")
    assert resolved(["env.max_cycles=5"], registry, file=f)["env"]["max_cycles"] == 5


# --- bad key=value input ------------------------------------------------------------------
BAD_ARGS = [
    # a parameter the chosen plugin does not have is refused, whatever the order
    (
        ["env=toy", "sampler=uniform", "sampler.weighting=hard"],
        ["'sampler.weighting'", "valid keys here"],
    ),
    (
        ["env=toy", "sampler.weighting=hard", "sampler=uniform"],
        ["'sampler.weighting'", "valid keys here"],
    ),
    (["env.max_cycle=77", "env=mpe_tag"], ["'env.max_cycle'", "did you mean env.max_cycles"]),
    (["env=toy", "algo.buffer_size=10"], ["'algo.buffer_size'", "valid keys here"]),
    (["env=toy", "algo.buffer_size=10", "algo=ppo"], ["'algo.buffer_size'"]),
    (["env=toy", "teams.prey.algo.buffer_size=5"], ["'teams.prey.algo.buffer_size'"]),
    (
        ["env=toy", "teams.prey.algo.n_epochs=3", "teams.prey.algo=sac"],
        ["'teams.prey.algo.n_epochs'"],
    ),
    # a key path into a single value
    (["env=toy", "rounds=1", "rounds.x=1"], ["rounds.x", "rounds is a single value"]),
    (["env=toy", "rounds.x=1", "rounds=1"], ["rounds.x", "rounds is a single value"]),
    (["env=toy", "seed.a=2"], ["seed.a", "seed is a single value"]),
    (
        ["env=toy", "sampler=latest", "sampler.latest_ratio.x=1"],
        ["sampler.latest_ratio.x", "sampler.latest_ratio is a single value"],
    ),
    # seeds
    (["env=toy", "seed=-1"], ["seed", "-1", "0 to 4294967295"]),
    (["env=toy", f"seed={2**70}"], ["seed", str(2**70), "0 to 4294967295"]),
    (["env=toy", "seed=1.5"], ["seed", "1.5"]),
    # empty values
    (["env="], ["env needs a pack name: env=NAME; available:", "toy"]),
    (["env=toy", "sampler="], ["sampler needs a sampler name: sampler=NAME", "uniform"]),
    (["env=toy", "algo="], ["algo needs a backend name: algo=NAME", "available: ppo, ", "sac"]),
    (["env=toy", "env.name=5"], ["env needs a pack name", "got 5"]),
    (["env=toy", "teams.predator="], ["teams.predator needs agent ids or glob patterns"]),
    (["env=toy", "teams.predator=,"], ["teams.predator needs agent ids or glob patterns"]),
    (["env=toy", "teams.prey.algo="], ["teams.prey.algo needs a backend name"]),
    (["env=toy", "teams="], ["teams needs"]),
    # bounds
    (["env=toy", f"rounds={10**23}"], ["rounds", "1 to 2147483647"]),
    (["env=toy", f"n_envs={10**12}"], ["n_envs", "1 to 2147483647"]),
    (["env=toy", f"steps_per_round={2**40}"], ["steps_per_round", "1 to 2147483647"]),
    (
        ["env=toy", f"rounds={2**29}", "population_size=4"],
        ["phases", "rounds=536870912", "2 teams", "population_size=4", "lower rounds"],
    ),
    (
        ["env=toy", "rounds=2", "steps_per_round=64", "save_every=100"],
        ["save_every=100", "steps_per_round=64"],
    ),
    (
        ["env=toy", f"rounds={2**25}", "save_every=128", "steps_per_round=128"],
        ["versions", "save_every=128"],
    ),
]


@pytest.mark.parametrize("args, fragments", BAD_ARGS)
def test_bad_overrides_are_one_line_config_errors(registry, args, fragments):
    with pytest.raises(ConfigError) as exc:
        load_config(args, registry=registry)
    msg = str(exc.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, msg


# --- config files -------------------------------------------------------------------------
def test_file_param_for_another_plugin_names_its_source(registry, tmp_path: Path):
    f = tmp_path / "c.yaml"
    f.write_text("env: toy\nsampler: {name: pfsp, weighting: hard}\n")
    assert load_config(["run_dir=/tmp/x"], file=f, registry=registry).sampler.name == "pfsp"
    with pytest.raises(ConfigError) as exc:
        load_config(["sampler=uniform"], file=f, registry=registry)
    msg = str(exc.value)
    for frag in ["'sampler.weighting'", f"config file {f}", "'pfsp'", "'uniform'"]:
        assert frag in msg, msg


@pytest.mark.parametrize(
    "name, content, fragments",
    [
        ("dup.yaml", "rounds: 1\nseed: 2\nrounds: 3\n", ["'rounds'", "twice", "lines 1 and 3"]),
        (
            "dup.yml",
            "sampler:\n  name: pfsp\n  name: uniform\n",
            ["'sampler.name'", "lines 2 and 3"],
        ),
        ("dup.toml", "rounds = 1\nrounds = 2\n", ["is not valid", "line 2"]),
        ("latin1.yaml", "env: toy\n# caf\xe9\n".encode("latin-1"), ["is not UTF-8", "line 2"]),
        ("latin1.toml", 'env = "caf\xe9"\n'.encode("latin-1"), ["is not UTF-8"]),
        ("seed.yaml", "env: toy\nseed:\n  a: 2\n", ["seed is a single value"]),
        (
            "roudns.yaml",
            "env: toy\nroudns: 2\n",
            ["'roudns'", "did you mean rounds", "config file"],
        ),
    ],
)
def test_bad_config_files(registry, tmp_path: Path, name, content, fragments):
    f = tmp_path / name
    f.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(ConfigError) as exc:
        load_config([], file=f, registry=registry)
    msg = str(exc.value)
    assert "\n" not in msg
    for frag in fragments:
        assert frag in msg, msg


def test_config_file_that_is_a_directory_or_missing(tmp_path: Path):
    d = tmp_path / "conf.yaml"
    d.mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        load_file(d)
    with pytest.raises(ConfigError, match="cannot read config file .*No such file"):
        load_file(tmp_path / "missing.yaml")


def test_yaml_merge_keys_are_not_duplicates(tmp_path: Path):
    f = tmp_path / "anchors.yaml"
    f.write_text("base: &b {a: 1, c: 2}\nother:\n  <<: *b\n  a: 3\n")
    assert load_file(f)["other"] == {"a": 3, "c": 2}


def test_nothing_is_built_from_rounds(registry):
    cfg = load_config(["env=toy", "rounds=1073741823"], registry=registry)  # 2 teams: 2**31-2
    assert cfg.raw.rounds == 1073741823


# --- teams --------------------------------------------------------------------------------
MPE = ["adversary_0", "adversary_1", "adversary_2", "agent_0"]


@pytest.mark.parametrize(
    "teams, fragments",
    [
        (
            {"predator": "adversary_*"},
            [
                "every agent must be in a team",
                "agent_0",
                "predator: adversary_0, adversary_1",
                "teams.NAME='agent_*'",
            ],
        ),
        ({"all": "*"}, ["at least two teams", "'all'"]),
        ({"predator": [], "prey": "agent_*"}, ["has no agent pattern", "'adversary_*'"]),
    ],
)
def test_team_errors_say_what_to_do(teams, fragments):
    with pytest.raises(TeamSpecError) as exc:
        TeamSpec(teams).resolve(MPE)
    msg = str(exc.value)
    assert "\n" not in msg
    for f in fragments + ["the env's agents: adversary_0, adversary_1, adversary_2, agent_0"]:
        assert f in msg, msg


# --- memory budget ------------------------------------------------------------------------
SHAPES = (
    {"predator": (10,), "prey": (10,)},
    {"predator": (2,), "prey": ()},
    {"predator": 1, "prey": 1},
)


def test_memory_estimate_counts_buffers_learners_and_env_copies(registry):
    cfg = load_config(
        ["env=toy", "algo.n_steps=100", "n_envs=4", "population_size=3"], registry=registry
    )
    est = estimate_memory(cfg, *SHAPES)
    rollout = 100 * 4 * (10 + 2 + 6) * 4 + 100 * 4 * (10 + 1 + 6) * 4
    envs = 2 * 3 * 4 * budget.ENV_COPY_BYTES
    assert est.total == 3 * rollout + envs + 2 * 3 * budget.LEARNER_BYTES
    assert check_memory(cfg, *SHAPES, available=est.total + 1, total=est.total + 1) == est


def test_ppo_rollout_shrinks_like_sb3_when_n_steps_is_unset(registry):
    cfg = load_config(["env=toy", "steps_per_round=64", "n_envs=2"], registry=registry)
    est = estimate_memory(cfg, *SHAPES)
    # n_steps = max(8, min(2048, 64 // 2)) = 32 per slot
    assert est.parts["predator rollout buffer"] == 32 * 2 * (10 + 2 + 6) * 4


def test_sac_replay_buffer_counts_only_what_the_run_fills(registry):
    cfg = load_config(["env=toy", "algo=sac", "rounds=2", "steps_per_round=100"], registry=registry)
    est = estimate_memory(cfg, *SHAPES)
    assert est.parts["predator replay buffer"] == 200 * (2 * 10 + 2 + 3) * 4
    assert est.allocation == 1_000_000 * (2 * 10 + 2 + 3) * 4


@pytest.mark.parametrize(
    "args, fragments",
    [
        ([f"n_envs={10**9}"], ["n_envs"]),
        ([f"algo.n_steps={10**9}"], ["algo.n_steps"]),
        (["teams.prey.algo=ppo", f"teams.prey.algo.n_steps={10**9}"], ["teams.prey.algo.n_steps"]),
        (["population_size=2000", "algo.n_steps=100000"], ["population_size"]),
    ],
)
def test_runs_that_cannot_fit_are_refused(registry, args, fragments):
    cfg = load_config(["env=toy", *args], registry=registry)
    with pytest.raises(ConfigError) as exc:
        check_memory(cfg, *SHAPES, available=8 * GiB, total=16 * GiB)
    msg = str(exc.value)
    assert "\n" not in msg
    for f in fragments + ["GiB", "8.0 GiB available", "lower"]:
        assert f in msg, msg


def test_a_replay_buffer_larger_than_the_machine_is_refused(registry):
    cfg = load_config(["env=toy", "algo=sac", f"algo.buffer_size={10**9}"], registry=registry)
    with pytest.raises(ConfigError) as exc:
        check_memory(cfg, *SHAPES, available=8 * GiB, total=16 * GiB)
    assert "algo.buffer_size" in str(exc.value) and "16.0 GiB" in str(exc.value)


def test_no_check_where_memory_is_unknown(registry, monkeypatch):
    cfg = load_config(["env=toy", f"n_envs={10**9}"], registry=registry)
    monkeypatch.setattr(budget, "machine_memory", lambda: (None, None))
    assert check_memory(cfg, *SHAPES).total > 10**15


def test_machine_memory_is_read():
    available, total = budget.machine_memory()
    assert available is None or 0 < available <= total


# --- through the real command -------------------------------------------------------------
@pytest.mark.parametrize(
    "args, fragment",
    [
        (["env.max_cycle=77", "env=mpe_tag"], "did you mean env.max_cycles"),
        (["env="], "env needs a pack name: env=NAME; available:"),
        (["env=toy", "seed=-1"], "0 to 4294967295"),
        (["env=toy", "rounds=1", "rounds.x=1"], "rounds is a single value"),
    ],
)
def test_cli_prints_one_error_line(tmp_path: Path, args, fragment):
    assert fragment in error_line(spwrap("run", *args, cwd=tmp_path))


def test_cli_duplicate_key_and_directory_config(tmp_path: Path):
    f = tmp_path / "c.yaml"
    f.write_text("env: toy\nenv: arena\n")
    assert "'env' appears twice" in error_line(spwrap("run", "--config", f, cwd=tmp_path))
    assert "is a directory" in error_line(spwrap("run", "--config", tmp_path, cwd=tmp_path))


@pytest.mark.slow  # a CLI process that imports mpe2
def test_cli_single_team_names_the_agents_left_out(tmp_path: Path):
    line = error_line(
        spwrap(
            "run",
            "env=pettingzoo",
            f"env.module={TAG}",
            "teams.predator=adversary_*",
            f"run_dir={tmp_path / 'r'}",
            cwd=tmp_path,
        )
    )
    assert "every agent must be in a team" in line and "agent_0" in line
    assert not (tmp_path / "r").exists()


def test_parse_overrides_merges_a_plugin_name_into_its_params():
    assert parse_overrides(["env.max_cycles=77", "env=mpe_tag"]) == {
        "env": {"max_cycles": 77, "name": "mpe_tag"}
    }
