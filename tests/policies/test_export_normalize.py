"""The ONNX export of a version trained under ``algo.normalize_obs`` applies the version's
own observation statistics: it acts on raw observations as FrozenPolicy does (within 1e-5)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spwrap.policies.frozen import ARCH_FORMAT, FrozenPolicy
from spwrap.policies.normalize import ObsNormalizer

HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime"))
pytestmark = pytest.mark.skipif(not HAVE_ONNX, reason="needs the onnx extra")


def _policy(dist: str, obs_shape: list[int], seed: int) -> tuple[dict[str, np.ndarray], dict]:
    rng = np.random.default_rng(seed)
    width, n_out = int(np.prod(obs_shape)), 3
    tensors = {
        "hidden.0.weight": rng.normal(0, 0.5, (16, width)),
        "hidden.0.bias": rng.normal(0, 0.1, 16),
        "head.weight": rng.normal(0, 0.5, (n_out, 16)),
        "head.bias": rng.normal(0, 0.1, n_out),
    }
    arch: dict[str, Any] = {
        "format": ARCH_FORMAT,
        "dist": dist,
        "n_hidden": 1,
        "activation": "tanh",
        "obs_shape": obs_shape,
        "obs_norm": True,
    }
    if dist == "categorical":
        arch["n_actions"] = n_out
    else:
        arch.update(action_shape=[n_out], low=[-1.0] * n_out, high=[1.0] * n_out)
        if dist == "gaussian":
            tensors["log_std"] = np.zeros(n_out)
        else:
            tensors["log_std_head.weight"] = np.zeros((n_out, 16))
            tensors["log_std_head.bias"] = np.zeros(n_out)
    mean = rng.normal(3.0, 2.0, obs_shape)
    var = rng.uniform(0.05, 9.0, obs_shape)
    tensors |= ObsNormalizer(mean, var, 1000.0).to_tensors()
    return {k: np.asarray(v, np.float32) for k, v in tensors.items()}, arch


@pytest.mark.parametrize("dist", ["categorical", "gaussian", "squashed_gaussian"])
@pytest.mark.parametrize("obs_shape", [[6], [2, 3]])
def test_onnx_applies_the_versions_statistics(tmp_path: Path, dist: str, obs_shape: list[int]):
    import onnx
    import onnxruntime as ort

    from spwrap.policies.export import build_model

    tensors, arch = _policy(dist, obs_shape, seed=5)
    model = build_model(tensors, arch)
    props = {p.key: p.value for p in model.metadata_props}
    assert props["obs_norm"] == "true"
    assert not any(i.name.startswith("obs_rms.") for i in model.graph.initializer)
    path = tmp_path / "m.onnx"
    path.write_bytes(model.SerializeToString())
    onnx.checker.check_model(str(path))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    pol = FrozenPolicy(tensors, arch)
    # raw observations around the statistics, some far enough out to be clipped
    obs = np.random.default_rng(6).normal(3.0, 12.0, (500, *obs_shape)).astype(np.float32)
    (got,) = sess.run(["action"], {"obs": obs})
    want = pol.act(obs, deterministic=True)
    if dist == "categorical":
        logits = pol.forward(obs)
        rows = np.flatnonzero(got != want)
        gap = np.abs(logits[rows, got[rows]] - logits[rows, want[rows]])
        assert len(rows) <= 5 and (gap < 1e-5).all()
    else:
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)
    # without its statistics the same network acts otherwise
    plain = {k: v for k, v in tensors.items() if not k.startswith("obs_rms.")}
    raw = FrozenPolicy(plain, {k: v for k, v in arch.items() if k != "obs_norm"})
    assert not np.allclose(raw.forward(obs), pol.forward(obs), atol=1e-3)
    assert build_model(plain, raw.arch).metadata_props  # and exports without them
    assert {p.key: p.value for p in build_model(plain, raw.arch).metadata_props}[
        "obs_norm"
    ] == "false"
