"""``spwrap export``: the ONNX model acts as FrozenPolicy.act(deterministic=True), carries its
version's identity, and bad input is one line."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import spwrap
from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import SpwrapError
from spwrap.evaluation.engine import EvalRun
from spwrap.policies.frozen import ARCH_FORMAT, FrozenPolicy

ROOT = Path(__file__).resolve().parents[2]
HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime"))
needs_onnx = pytest.mark.skipif(
    not HAVE_ONNX, reason="needs the onnx extra: pip install 'spwrap[onnx]'"
)
runner = CliRunner()

TINY = ["env=toy", "rounds=1", "steps_per_round=64"]
RUNS = {  # name -> overrides
    "ppo-discrete-tanh": ["algo.n_epochs=1"],
    "ppo-discrete-elu": ["algo.n_epochs=1", "algo.activation=elu"],
    "ppo-discrete-relu": ["algo.n_epochs=1", "algo.activation=relu"],
    "ppo-box-tanh": ["algo.n_epochs=1", "env.continuous=true"],
    "ppo-box-elu": ["algo.n_epochs=1", "env.continuous=true", "algo.activation=elu"],
    "sac-box-relu": [
        "algo=sac",
        "env.continuous=true",
        "algo.learning_starts=16",
        "algo.buffer_size=500",
        "algo.batch_size=16",
    ],
    "sac-box-tanh": [
        "algo=sac",
        "env.continuous=true",
        "algo.learning_starts=16",
        "algo.buffer_size=500",
        "algo.batch_size=16",
        "algo.activation=tanh",
    ],
}
DIST = {"ppo-discrete": "categorical", "ppo-box": "gaussian", "sac-box": "squashed_gaussian"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Tiny trained runs on the toy env, made on first use."""
    made: dict[str, Path] = {}
    base = tmp_path_factory.mktemp("export-runs")

    def get(name: str) -> Path:
        if name not in made:
            d = base / name
            api.run([*TINY, *RUNS[name], f"run_dir={d}"])
            made[name] = d
        return made[name]

    return get


def session(path: Path):
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def assert_same_actions(pol: FrozenPolicy, sess, obs: np.ndarray) -> None:
    """ONNX actions equal FrozenPolicy's deterministic ones within 1e-5; an argmax may differ
    only where two logits are within 1e-5 of each other (float32 summation order)."""
    want = pol.act(obs, deterministic=True)
    (got,) = sess.run(["action"], {"obs": obs})
    assert got.shape == want.shape
    if pol.dist == "categorical":
        assert got.dtype == np.int64
        logits = pol.forward(obs)
        rows = np.flatnonzero(got != want)
        assert len(rows) <= len(obs) // 100
        gap = np.abs(logits[rows, got[rows]] - logits[rows, want[rows]])
        assert (gap < 1e-5).all(), gap
    else:
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


@needs_onnx
@pytest.mark.parametrize("name", list(RUNS))
def test_onnx_actions_equal_frozen_policy_on_trained_versions(runs, name):
    run = runs(name)
    models = api.export(run)
    assert [m.team for m in models] == ["predator", "prey"]
    rng = np.random.default_rng(0)
    for m in models:
        assert m.path == run / "export" / f"{m.version}.onnx" and m.path.is_file()
        assert m.dist == DIST[name.rsplit("-", 1)[0]]
        with EvalRun(run) as r:
            pol = r.archive.policy(m.version)
        assert pol.arch["activation"] == name.rsplit("-", 1)[1]
        # random observations, also outside the toy's [0, 1] bounds
        obs = rng.uniform(-3, 3, size=(1000, *pol.obs_shape)).astype(np.float32)
        assert_same_actions(pol, session(m.path), obs)


def _random_policy(
    dist: str,
    activation: str,
    obs_shape: list[int],
    action_shape: list[int],
    n_hidden: int,
    seed: int,
) -> tuple[dict, dict]:
    """Weights that keep pre-activations of order 1 (float32 error well under 1e-5) but reach
    the action bounds and keep logits apart."""
    rng = np.random.default_rng(seed)
    width, tensors = int(np.prod(obs_shape)), {}
    for i in range(n_hidden):
        tensors[f"hidden.{i}.weight"] = rng.normal(0, width**-0.5, (16, width))
        tensors[f"hidden.{i}.bias"] = rng.normal(0, 0.5, 16)
        width = 16
    n_out = 5 if dist == "categorical" else int(np.prod(action_shape))
    tensors["head.weight"] = rng.normal(0, 2 * width**-0.5, (n_out, width))
    tensors["head.bias"] = rng.normal(0, 0.5, n_out)
    arch = {
        "format": ARCH_FORMAT,
        "dist": dist,
        "n_hidden": n_hidden,
        "activation": activation,
        "obs_shape": obs_shape,
        "version": "test-p0-v0007",
    }
    if dist == "categorical":
        arch["n_actions"] = n_out
    else:
        arch["action_shape"] = action_shape
        arch["low"] = (-1.0 - rng.random(n_out)).tolist()
        arch["high"] = (0.5 + rng.random(n_out)).tolist()
        if dist == "gaussian":
            tensors["log_std"] = np.zeros(n_out)
        else:
            tensors["log_std_head.weight"] = rng.normal(0, 1, (n_out, width))
            tensors["log_std_head.bias"] = np.zeros(n_out)
    return tensors, arch


@needs_onnx
@pytest.mark.parametrize("activation", ["tanh", "relu", "elu", "identity"])
@pytest.mark.parametrize("dist", ["categorical", "gaussian", "squashed_gaussian"])
@pytest.mark.parametrize(
    "obs_shape, action_shape, n_hidden", [([6], [2], 2), ([2, 3], [2, 2], 1), ([4], [1], 0)]
)
def test_onnx_graph_equals_frozen_policy_on_random_weights(
    tmp_path, activation, dist, obs_shape, action_shape, n_hidden
):
    from spwrap.policies.export import build_model

    tensors, arch = _random_policy(dist, activation, obs_shape, action_shape, n_hidden, seed=3)
    path = tmp_path / "m.onnx"
    path.write_bytes(build_model(tensors, arch).SerializeToString())
    pol = FrozenPolicy(tensors, arch)
    obs = np.random.default_rng(4).normal(0, 2, (1000, *obs_shape)).astype(np.float32)
    sess = session(path)
    assert_same_actions(pol, sess, obs)
    if dist != "categorical":  # the bounds are reached and respected
        (got,) = sess.run(["action"], {"obs": obs})
        low = np.asarray(arch["low"], np.float32).reshape(action_shape)
        high = np.asarray(arch["high"], np.float32).reshape(action_shape)
        assert (got >= low - 1e-6).all() and (got <= high + 1e-6).all()
        if dist == "gaussian":
            assert (got == low).any() and (got == high).any()
    assert_same_actions(pol, sess, obs[:1])  # batch 1, as on a robot
    (empty,) = sess.run(["action"], {"obs": obs[:0]})  # an empty batch (FrozenPolicy refuses)
    assert empty.shape == ((0,) if dist == "categorical" else (0, *action_shape))


@needs_onnx
def test_model_metadata_names_and_spaces(runs, tmp_path):
    import onnx

    run = runs("ppo-box-tanh")
    [m] = api.export(run, ["team=prey", "version=0", f"out={tmp_path / 'sub' / 'prey.onnx'}"])
    assert m.path == tmp_path / "sub" / "prey.onnx" and m.version == "prey-p0-v0000"
    model = onnx.load(str(m.path))
    onnx.checker.check_model(model, full_check=True)
    props = {p.key: p.value for p in model.metadata_props}
    archived = run / "archive" / "prey" / "prey-p0-v0000.safetensors"
    assert props["sha256"] == hashlib.sha256(archived.read_bytes()).hexdigest() == m.sha256
    assert props["version_id"] == "prey-p0-v0000" and props["team"] == "prey"
    assert props["spwrap_version"] == spwrap.__version__ and props["dist"] == "gaussian"
    assert props["round"] == "-1" and props["timesteps"] == "0"
    assert json.loads(props["observation_space"]) == {
        "type": "Box",
        "shape": [3],
        "dtype": "float32",
        "low": [0.0] * 3,
        "high": [1.0] * 3,
    }
    assert json.loads(props["action_space"]) == {
        "type": "Box",
        "shape": [1],
        "dtype": "float32",
        "low": [-1.0],
        "high": [1.0],
    }
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [17]
    [inp], [out] = model.graph.input, model.graph.output
    assert inp.name == "obs" and out.name == "action"
    dims = [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim]
    assert dims == ["batch", 3]
    assert [d.dim_param or d.dim_value for d in out.type.tensor_type.shape.dim] == ["batch", 1]
    discrete = api.export(runs("ppo-discrete-tanh"), ["team=predator"])[0]
    props = {p.key: p.value for p in onnx.load(str(discrete.path)).metadata_props}
    assert json.loads(props["action_space"]) == {"type": "Discrete", "n": 3, "start": 0}
    assert discrete.version == "predator-p0-v0001"  # latest by default


@needs_onnx
def test_version_id_exports_its_own_team(runs):
    run = runs("ppo-discrete-tanh")
    [m] = api.export(run, ["version=prey-p0-v0000"])
    assert (m.team, m.version) == ("prey", "prey-p0-v0000")
    [m] = api.export(run, {"team": "predator", "version": -2})
    assert m.version == "predator-p0-v0000"


def _spwrap(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "spwrap.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "COLUMNS": "200"},
    )


@needs_onnx
def test_cli_export_every_team_one_line_each(runs, tmp_path):
    run = runs("ppo-discrete-tanh")
    res = _spwrap("export", str(run))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"predator predator-p0-v0001: {run / 'export'}")
    assert "argmax action (int64)" in lines[0] and lines[1].startswith("prey prey-p0-v0001: ")
    out = tmp_path / "p.onnx"
    res = runner.invoke(app, ["export", str(run), "team=prey", "version=latest", f"out={out}"])
    assert res.exit_code == 0, res.output
    assert out.is_file() and f"prey prey-p0-v0001: {out}" in res.stdout


@needs_onnx
@pytest.mark.parametrize(
    "args, fragment",
    [
        (["team=prye"], "unknown team 'prye'"),
        (["version=nope"], "unknown version 'nope' of team 'predator'"),
        (["team=prey", "version=9"], "version index 9 out of range for team 'prey'"),
        (["team=prey", "version=true"], "version=True is not a version"),
        (["team=prey", "out={tmp}"], "is a folder; give a file name ending in .onnx"),
        (["team=prey", "out={tmp}/model.onx"], "must end in .onnx (not '.onx')"),
        (["team=prey", "out={tmp}/model"], "must end in .onnx (it has no extension)"),
        (["out={tmp}/model.onnx"], "names one file; add team=TEAM"),
        (["teams=prey"], "unknown option 'teams'"),
        (["prey"], "expected key=value, got 'prey'"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(runs, tmp_path, args, fragment):
    run = runs("ppo-discrete-tanh")
    shutil.rmtree(run / "export", ignore_errors=True)
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    with pytest.raises(SpwrapError) as exc:
        api.export(run, args)
    assert fragment in str(exc.value) and "\n" not in str(exc.value)
    res = runner.invoke(app, ["export", str(run), *args])
    assert res.exit_code == 1 and res.output.strip() == f"error: {exc.value}"
    assert not (run / "export").exists() and list(tmp_path.iterdir()) == []


@needs_onnx
def test_not_a_run_and_a_tampered_version(runs, tmp_path):
    res = _spwrap("export", str(tmp_path))
    assert res.returncode == 1 and res.stderr.strip().startswith("error: ")
    assert "is not a spwrap run" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    copy = tmp_path / "copy"
    shutil.copytree(runs("ppo-box-tanh"), copy, ignore=shutil.ignore_patterns("export"))
    f = copy / "archive" / "prey" / "prey-p0-v0001.safetensors"
    data = bytearray(f.read_bytes())
    data[-1] ^= 1
    f.write_bytes(bytes(data))
    with pytest.raises(SpwrapError, match="hash mismatch"):
        api.export(copy, ["team=prey"])
    assert not (copy / "export").exists()


def test_without_onnx_one_line_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx raises ImportError
    with pytest.raises(SpwrapError) as exc:
        api.export(tmp_path / "any")
    assert str(exc.value) == "spwrap export needs the onnx package: pip install 'spwrap[onnx]'"
    res = runner.invoke(app, ["export", str(tmp_path)])
    assert res.exit_code == 1 and "pip install 'spwrap[onnx]'" in res.output


@needs_onnx
@pytest.mark.parametrize("name", ["ppo-discrete-tanh", "sac-box-relu"])
def test_deploy_example_runs_on_numpy_and_onnxruntime_only(runs, tmp_path, name):
    out = tmp_path / "policy.onnx"
    api.export(runs(name), ["team=predator", f"out={out}"])
    res = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "deploy_onnx.py"),
            "--model",
            str(out),
            "--steps",
            "50",
            "--print-modules",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert "predator predator-p0-v0001" in res.stdout and "50 ticks: policy latency" in res.stdout
    [line] = [ln for ln in res.stdout.splitlines() if ln.startswith("modules: ")]
    modules = set(json.loads(line.removeprefix("modules: ")))
    assert {"numpy", "onnxruntime"} <= modules
    assert not modules & {"torch", "spwrap", "onnx", "stable_baselines3", "gymnasium"}
