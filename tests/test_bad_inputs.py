"""Bad input and faults, as a user meets them on the command line: each case is one
``error:`` line, exit code 1, no traceback, and an existing run left exactly as it was.

The table names the setup that breaks a copy of a tiny finished run (or nothing), the
command (``{run}`` is that copy, ``{tmp}`` a scratch folder) and a fragment of the message.
The commands run through the console script's entry point in this process (same exit code
and output as the real command, without an interpreter start each).
"""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
import sqlite3
from pathlib import Path

import pytest
from faultkit import error_line, spwrap_inproc, tree_hashes

from spwrap import api
from spwrap_mpe.simple_tag import module_name

TAG = module_name()

BASE = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]


class Payload:
    """Unpickling it would create a marker file: the proof that code from a run ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


# --- setups: each breaks the copy of the run in one way ---------------------------------
def nothing(run: Path, tmp: Path) -> None:
    pass


def write(rel: str, data: bytes | str):
    def setup(run: Path, tmp: Path) -> None:
        p = run / rel
        if isinstance(data, str):
            p.write_text(data.format(tmp=tmp, run=run))
        else:
            p.write_bytes(data)

    setup.__name__ = f"write_{rel}"
    return setup


def edit_config(old: str, new: str):
    def setup(run: Path, tmp: Path) -> None:
        p = run / "config.yaml"
        text = p.read_text()
        assert old in text
        p.write_text(text.replace(old, new, 1))

    return setup


def remove(pattern: str):
    def setup(run: Path, tmp: Path) -> None:
        found = list(run.glob(pattern))
        assert found, pattern
        for p in found:
            shutil.rmtree(p) if p.is_dir() else p.unlink()

    return setup


def truncate(pattern: str):
    def setup(run: Path, tmp: Path) -> None:
        for p in run.glob(pattern):
            p.write_bytes(p.read_bytes()[:40])

    return setup


def pickle_in_place(pattern: str):
    def setup(run: Path, tmp: Path) -> None:
        for p in run.glob(pattern):
            p.write_bytes(pickle.dumps(Payload(tmp / "pwned")))

    return setup


def sql(*statements: str):
    def setup(run: Path, tmp: Path) -> None:
        conn = sqlite3.connect(run / "run.db")
        for s in statements:
            conn.execute(s.format(tmp=tmp))
        conn.commit()
        conn.close()

    return setup


def foreign_db(run: Path, tmp: Path) -> None:
    for p in run.glob("run.db*"):
        p.unlink()
    conn = sqlite3.connect(run / "run.db")
    conn.execute("CREATE TABLE customers(id INTEGER, name TEXT)")
    conn.commit()
    conn.close()


def crafted_metadata(field: str, value):
    """A version file whose architecture metadata is crafted, with a matching row hash."""

    def setup(run: Path, tmp: Path) -> None:
        import safetensors.numpy

        from spwrap.policies.frozen import ARCH_KEY

        rel = "archive/prey/prey-p0-v0002.safetensors"
        data = (run / rel).read_bytes()
        n = int.from_bytes(data[:8], "little")
        meta = json.loads(data[8 : 8 + n])["__metadata__"]
        arch = json.loads(meta[ARCH_KEY])
        arch[field] = value
        tensors = safetensors.numpy.load(data)
        new = safetensors.numpy.save(tensors, metadata={ARCH_KEY: json.dumps(arch)})
        (run / rel).write_bytes(new)
        sql(
            f"UPDATE versions SET sha256 = '{hashlib.sha256(new).hexdigest()}' "
            f"WHERE id = 'prey-p0-v0002'"
        )(run, tmp)

    return setup


def env_factory(module: str, **kwargs):
    def setup(run: Path, tmp: Path) -> None:
        import yaml

        p = run / "config.yaml"
        data = yaml.safe_load(p.read_text())
        data["env"] = {
            "name": "pettingzoo",
            "module": module,
            "kwargs": {k: v.format(tmp=tmp) for k, v in kwargs.items() if k != "unnamed"},
        }
        if "unnamed" in kwargs:
            data["env"]["unnamed"] = kwargs["unnamed"]
        data["teams"] = {
            "predator": {"agents": ["predator_*"], "algo": None},
            "prey": {"agents": ["prey_*"], "algo": None},
        }
        p.write_text(yaml.safe_dump(data))

    return setup


def locked(run: Path, tmp: Path) -> None:
    from spwrap.storage.lock import RunLock

    HELD.append(RunLock(run).acquire())


HELD: list = []


def config_file(name: str, text: str | bytes):
    def setup(run: Path, tmp: Path) -> None:
        p = tmp / name
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)

    return setup


def a_file(run: Path, tmp: Path) -> None:
    (tmp / "afile").write_text("not a folder")


def gif_folder(run: Path, tmp: Path) -> None:
    (tmp / "out.gif").mkdir()


def slim(run: Path, tmp: Path) -> None:
    """Make the run a slim copy with no weights (``scripts/results.py --slim``)."""
    from spwrap.storage.archive import Archive
    from spwrap.storage.store import RunStore

    store = RunStore(run / "run.db")
    try:
        Archive(run, store).prune(set(), "spwrap sweep env=toy sweep_dir=full")
    finally:
        store.close()


# --- the table -------------------------------------------------------------------------
R = "{run}"
NEW = "run_dir={tmp}/new"
CASES = [
    # configuration of a new run
    ("unknown-sampler", nothing, ["run", "env=toy", "sampler=unifrom", NEW], "'uniform'"),
    ("unknown-key", nothing, ["run", "env=toy", "roudns=2", NEW], "rounds"),
    ("wrong-type", nothing, ["run", "env=toy", "rounds=two", NEW], "expected int"),
    ("seed-negative", nothing, ["run", "env=toy", "seed=-1", NEW], "0 to 4294967295"),
    ("seed-huge", nothing, ["run", "env=toy", f"seed={2**70}", NEW], "0 to 4294967295"),
    ("key-into-scalar", nothing, ["run", "env=toy", "rounds=1", "rounds.x=1", NEW], "single value"),
    ("key-into-scalar-first", nothing, ["run", "env=toy", "seed.a=2", NEW], "single value"),
    ("env-empty", nothing, ["run", "env=", NEW], "env=NAME"),
    ("env-missing", nothing, ["run", "rounds=2", NEW], "env=NAME"),
    ("env-unknown", nothing, ["run", "env=arnea", NEW], "'arena'"),
    ("team-empty", nothing, ["run", "env=toy", "teams.predator=", NEW], "pattern"),
    ("team-unknown", nothing, ["run", "env=toy", "teams.wolf.algo=sac", NEW], "wolf"),
    (
        "one-team-only",
        nothing,
        [
            "run",
            "env=pettingzoo",
            f"env.module={TAG}",
            "teams.predator=adversary_*",
            NEW,
        ],
        "agent_0",
    ),
    (
        "pattern-matches-none",
        nothing,
        [
            "run",
            "env=pettingzoo",
            f"env.module={TAG}",
            "teams.predator=adversary_*",
            "teams.prey=agnt_*",
            NEW,
        ],
        "'agnt_*' matches no agent",
    ),
    ("plugin-param-unknown", nothing, ["run", "env=toy", "env.max_cyclez=5", NEW], "env."),
    (
        "wrapper-unknown",
        nothing,
        ["run", "env=toy", "env.wrappers=frame_stak_v1", NEW],
        "env.wrappers: unknown env wrapper 'frame_stak_v1' (did you mean 'frame_stack_v1'?)",
    ),
    (
        "wrapper-argument-wrong",
        nothing,
        ["run", "env=toy", "env.wrappers=frame_stack_v1:stack_size=0", NEW],
        "stack_size must be an int >= 1, got 0; signature: frame_stack_v1(stack_size=4",
    ),
    (
        "wrapper-argument-unknown",
        nothing,
        ["run", "env=toy", "env.wrappers=frame_stack_v1:size=3", NEW],
        "frame_stack_v1 has no argument 'size'",
    ),
    (
        "normalize-obs-bad",
        nothing,
        ["run", "env=toy", "algo.normalize_obs=maybe", NEW],
        "algo.normalize_obs",
    ),
    (
        "plugin-param-other-plugin",
        nothing,
        ["run", "env=toy", "sampler=uniform", "sampler.delta=3", NEW],
        "sampler.delta",
    ),
    (
        "plugin-param-before-name",
        nothing,
        ["run", "sampler.delta=3", "sampler=uniform", "env=toy", NEW],
        "sampler.delta",
    ),
    ("bad-range", nothing, ["run", "env=toy", "sampler.latest_ratio=5", NEW], "latest_ratio"),
    ("switch-bad", nothing, ["run", "env=toy", "switch=sometimes", NEW], "switch"),
    ("bool-bad", nothing, ["run", "env=toy", "batched=maybe", NEW], "batched"),
    ("zero-envs", nothing, ["run", "env=toy", "n_envs=0", NEW], "n_envs"),
    ("save-every-zero", nothing, ["run", "env=toy", "save_every=0", NEW], "save_every"),
    ("team-order", nothing, ["run", "env=toy", "team_order=[prey]", NEW], "team_order"),
    ("sac-on-discrete", nothing, ["run", "env=toy", "algo=sac", NEW], "Box"),
    ("n-envs-huge", nothing, ["run", "env=toy", "n_envs=1000000000", NEW], "memory"),
    ("rounds-huge", nothing, ["run", "env=toy", f"rounds={10**23}", NEW], "rounds"),
    ("n-steps-huge", nothing, ["run", "env=toy", f"algo.n_steps={10**9}", NEW], "memory"),
    (
        "buffer-huge",
        nothing,
        ["run", "env=toy", "env.continuous=true", "algo=sac", f"algo.buffer_size={10**10}", NEW],
        "buffer",
    ),
    ("not-key-value", nothing, ["run", "env=toy", "rounds", NEW], "key=value"),
    (
        "os-system-factory",
        nothing,
        ["run", "env=pettingzoo", "env.module=os:system", "teams.a=x", NEW],
        "not an env factory",
    ),
    (
        "subprocess-run-factory",
        nothing,
        ["run", "env=pettingzoo", "env.module=subprocess:run", "teams.a=x", NEW],
        "standard library",
    ),
    (
        "sb3-total-timesteps",
        nothing,
        ["run", "env=toy", "total_timesteps=100", NEW],
        "steps_per_round",
    ),
    (
        "sb3-learning-rate",
        nothing,
        ["run", "env=toy", "learning_rate=1e-3", NEW],
        "algo.learning_rate",
    ),
    (
        "module-path-as-env",
        nothing,
        ["run", "env=mpe2.simple_tag_v3", NEW],
        "env=pettingzoo env.module=",
    ),
    ("export-unknown-format", nothing, ["run", "env=toy", "export=tflite", NEW], "export"),
    (
        "factory-not-importable",
        nothing,
        ["run", "env=pettingzoo", "env.module=no_such_xyz", "teams.a=x", NEW],
        "cannot be imported",
    ),
    ("existing-run", nothing, ["run", *BASE, "run_dir={run}"], "spwrap resume"),
    ("run-dir-is-a-file", a_file, ["run", "env=toy", "run_dir={tmp}/afile"], "afile"),
    # config files
    ("file-missing", nothing, ["run", "--config", "{tmp}/nope.yaml", NEW], "nope.yaml"),
    (
        "file-duplicate-key",
        config_file("dup.yaml", "env: toy\nrounds: 2\nrounds: 3\n"),
        ["run", "--config", "{tmp}/dup.yaml", NEW],
        "rounds",
    ),
    (
        "file-not-utf8",
        config_file("latin.yaml", "env: toy\n# caf\xe9\n".encode("latin-1")),
        ["run", "--config", "{tmp}/latin.yaml", NEW],
        "UTF-8",
    ),
    ("file-is-folder", nothing, ["run", "--config", "{tmp}", NEW], "config"),
    (
        "file-invalid-yaml",
        config_file("bad.yaml", "env: [toy\n"),
        ["run", "--config", "{tmp}/bad.yaml", NEW],
        "not valid",
    ),
    (
        "file-not-mapping",
        config_file("list.yaml", "- env\n- toy\n"),
        ["run", "--config", "{tmp}/list.yaml", NEW],
        "mapping",
    ),
    (
        "file-wrong-suffix",
        config_file("c.json", "{}"),
        ["run", "--config", "{tmp}/c.json", NEW],
        ".toml",
    ),
    # the command line itself
    ("usage-missing-argument", nothing, ["resume"], "Missing argument"),
    ("usage-unknown-command", nothing, ["trian"], "No such command"),
    ("usage-unknown-option", nothing, ["plugins", "--jsn"], "--json"),
    ("usage-bad-option-value", nothing, ["play", R, "--seed", "abc"], "--seed"),
    # resume
    ("resume-not-a-run", nothing, ["resume", "{tmp}"], "not a spwrap run"),
    ("resume-a-file", a_file, ["resume", "{tmp}/afile"], "afile"),
    ("resume-changes-a-key", nothing, ["resume", R, "seed=3"], "rounds"),
    ("resume-rounds-not-int", nothing, ["resume", R, "rounds=abc"], "rounds"),
    (
        "resume-edited-config",
        edit_config("steps_per_round: 64", "steps_per_round: 99"),
        ["resume", R, "rounds=3"],
        "steps_per_round: 64 -> 99",
    ),
    (
        "resume-config-not-utf8",
        write("config.yaml", b"env: toy\n\xff\xfe\n"),
        ["resume", R, "rounds=3"],
        "UTF-8",
    ),
    ("resume-config-missing", remove("config.yaml"), ["resume", R, "rounds=3"], "config.yaml"),
    (
        "resume-db-garbage",
        write("run.db", b"\x00garbage" * 100),
        ["resume", R, "rounds=3"],
        "run.db",
    ),
    ("resume-db-foreign", foreign_db, ["resume", R, "rounds=3"], "run.db"),
    ("resume-db-empty-file", write("run.db", b""), ["resume", R, "rounds=3"], "run.db"),
    (
        "resume-learner-missing",
        remove("learners/*.safetensors"),
        ["resume", R, "rounds=3"],
        "learners/",
    ),
    (
        "resume-learner-truncated",
        truncate("learners/*.safetensors"),
        ["resume", R, "rounds=3"],
        "learners/",
    ),
    (
        "resume-learner-pickle",
        pickle_in_place("learners/*.json"),
        ["resume", R, "rounds=3"],
        "learners/",
    ),
    (
        "resume-archive-pickle",
        pickle_in_place("archive/prey/*.safetensors"),
        ["resume", R, "rounds=3"],
        "prey-p0-v000",
    ),
    (
        "resume-row-outside",
        sql("UPDATE versions SET path = '/etc/passwd' WHERE id = 'prey-p0-v0001'"),
        ["resume", R, "rounds=3"],
        "outside the run",
    ),
    (
        "resume-row-climbs-out",
        sql("UPDATE versions SET path = '../../x' WHERE id = 'prey-p0-v0002'"),
        ["resume", R, "rounds=3"],
        "outside the run",
    ),
    ("resume-locked", locked, ["resume", R, "rounds=3"], "in use by pid"),
    (
        "resume-os-system",
        env_factory("os:system", command="touch {tmp}/pwned"),
        ["resume", R, "rounds=3"],
        "not an env factory",
    ),
    # evaluation commands
    ("tournament-not-a-run", nothing, ["tournament", "{tmp}"], "not a spwrap run"),
    ("tournament-every-zero", nothing, ["tournament", R, "every=0"], "every"),
    ("tournament-episodes-text", nothing, ["tournament", R, "episodes=x"], "episodes"),
    ("tournament-unknown-option", nothing, ["tournament", R, "evry=2"], "every"),
    ("tournament-db-garbage", write("run.db", b"\x00garbage" * 100), ["tournament", R], "run.db"),
    (
        "tournament-archive-pickle",
        pickle_in_place("archive/prey/*.safetensors"),
        ["tournament", R],
        "prey-p0-v000",
    ),
    (
        "tournament-activation",
        crafted_metadata("activation", "os.system"),
        ["tournament", R, "every=1"],
        "activation",
    ),
    ("tournament-dist", crafted_metadata("dist", "pickle"), ["tournament", R, "every=1"], "dist"),
    (
        "tournament-n-hidden",
        crafted_metadata("n_hidden", -3),
        ["tournament", R, "every=1"],
        "n_hidden",
    ),
    (
        "tournament-os-system",
        env_factory("os:system", command="touch {tmp}/pwned"),
        ["tournament", R],
        "not an env factory",
    ),
    (
        "tournament-shutil-rmtree",
        env_factory("shutil:rmtree", path="{tmp}"),
        ["tournament", R],
        "not an env factory",
    ),
    (
        "tournament-unnamed-factory",
        env_factory("", unnamed="env_fn is a lambda of train"),
        ["tournament", R],
        "env_fn=",
    ),
    (
        "tournament-config-invalid",
        write("config.yaml", "env: [toy\n"),
        ["tournament", R],
        "config.yaml",
    ),
    ("play-gif-folder", gif_folder, ["play", R, "--gif", "{tmp}/out.gif"], "out.gif"),
    ("play-gif-no-suffix", nothing, ["play", R, "--gif", "{tmp}/out"], ".gif"),
    ("play-gif-read-only", nothing, ["play", R, "--gif", "/proc/out.gif"], "/proc/out.gif"),
    ("play-unknown-version", nothing, ["play", R, "-v", "prey=99"], "99"),
    ("play-unknown-team", nothing, ["play", R, "-v", "wolf=1"], "wolf"),
    ("play-version-syntax", nothing, ["play", R, "-v", "prey"], "TEAM=VERSION"),
    ("play-db-foreign", foreign_db, ["play", R], "run.db"),
    (
        "play-os-system",
        env_factory("os:system", command="touch {tmp}/pwned"),
        ["play", R],
        "not an env factory",
    ),
    ("report-out-is-a-file", a_file, ["report", R, "out={tmp}/afile"], "afile"),
    ("crosstest-one-run", nothing, ["crosstest", R], "two"),
    ("crosstest-not-a-run", nothing, ["crosstest", R, "{tmp}"], "not a spwrap run"),
    # sweeps and export
    (
        "sweep-one-bad-cell",
        nothing,
        ["sweep", "env=toy", "sampler=uniform,unifrom", "sweep_dir={tmp}/new"],
        "in run sampler-unifrom",
    ),
    (
        "sweep-setting-as-axis",
        nothing,
        ["sweep", "env=toy", "max_parallel=1,2", "sweep_dir={tmp}/new"],
        "setting of the sweep",
    ),
    (
        "sweep-bad-executor",
        nothing,
        ["sweep", "env=toy", "executor=bogus", "sweep_dir={tmp}/new"],
        "executor",
    ),
    (
        "sweep-threads-zero",
        nothing,
        ["sweep", "env=toy", "seed=0,1", "threads=0", "sweep_dir={tmp}/new"],
        "threads",
    ),
    (
        "report-not-a-sweep",
        write("sweep.yaml", "grid: {{}}\nruns: [{{name: ../x}}]\n"),
        ["report", R],
        "sweep",
    ),
    ("export-unknown-team", nothing, ["export", R, "team=wolf"], "wolf"),
    ("export-out-folder", nothing, ["export", R, "team=prey", "out={tmp}"], ".onnx"),
    ("export-unknown-version", nothing, ["export", R, "team=prey", "version=99"], "99"),
    # a slim copy (scripts/results.py --slim): what needs a removed file names the sweep
    ("slim-play", slim, ["play", R], "not in this slim copy"),
    ("slim-export", slim, ["export", R, "team=prey"], "rerun the sweep: spwrap sweep env=toy"),
    ("slim-resume", slim, ["resume", R, "rounds=3"], "is a slim copy of a run"),
]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad-inputs") / "run"
    api.run([*BASE, f"run_dir={d}"])
    return d


def test_the_table_is_large_and_its_ids_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 60


@pytest.mark.parametrize("name, setup, args, fragment", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_1_and_the_run_is_unchanged(
    base_run, tmp_path, name, setup, args, fragment
):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    setup(run, scratch)
    before = tree_hashes(run)
    try:
        res = spwrap_inproc(*[a.format(run=run, tmp=scratch) for a in args])
    finally:
        while HELD:
            HELD.pop().release()
    line = error_line(res)
    assert fragment in line, line
    assert tree_hashes(run) == before
    assert not (scratch / "new").exists()  # a refused new run leaves nothing behind
    assert not (scratch / "pwned").exists()  # no code from the run ran
