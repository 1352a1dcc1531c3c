"""Benchmark: per-step latency of an exported ONNX policy against FrozenPolicy.act.

Run as ``.venv/bin/python bench/bench_onnx.py [--steps 5000] [--repeat 3] [--threads 1]``
(needs the onnx extra). For each case it trains a tiny run (one round of 64 steps: the
weights' values do not change the cost), exports the predator's latest version with
``spwrap export``, and then times, in this one process, on the same observations:

- ``onnx``: ``InferenceSession.run`` on one observation (batch 1, as a robot's control loop
  calls it), onnxruntime's CPU provider with ``--threads`` intra-op threads;
- ``frozen``: ``FrozenPolicy.act(obs[None], deterministic=True)`` (numpy).

Each loop runs ``--repeat`` times, the best is kept; the figure is microseconds per step and
the ratio onnx/frozen (below 1: the ONNX model is faster). The actions are checked to agree.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from spwrap import api
from spwrap.evaluation.engine import EvalRun

SAC = ["algo=sac", "algo.learning_starts=16", "algo.buffer_size=500", "algo.batch_size=16"]
CASES = {
    "arena PPO, 24 obs -> Box(2), 64x64 tanh": ["env=arena", "algo.n_epochs=1"],
    "arena SAC, 24 obs -> Box(2), 256x256 relu": ["env=arena", *SAC],
    "toy PPO, 4 obs -> Discrete(3), 64x64 tanh": ["env=toy", "algo.n_epochs=1"],
}


def best_loop(fn, obs: np.ndarray, repeat: int) -> float:
    """Seconds per call of ``fn`` on each row of ``obs`` in turn, best of ``repeat``."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for i in range(len(obs)):
            fn(obs[i : i + 1])
        best = min(best, time.perf_counter() - t0)
    return best / len(obs)


def main() -> None:
    import onnxruntime as ort

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, onnxruntime "
        f"{ort.__version__}, {platform.machine()}; batch 1, {args.steps} steps, best of "
        f"{args.repeat}, onnxruntime intra-op threads {args.threads}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for label, overrides in CASES.items():
            run = Path(tmp) / label.split(",")[0].replace(" ", "-")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                api.run(["rounds=1", "steps_per_round=64", f"run_dir={run}", *overrides])
            [m] = api.export(run, ["team=predator"])
            with EvalRun(run) as r:
                pol = r.archive.policy(m.version)
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = args.threads
            opts.inter_op_num_threads = 1
            sess = ort.InferenceSession(str(m.path), opts, providers=["CPUExecutionProvider"])
            obs = (
                np.random.default_rng(0)
                .uniform(0, 1, (args.steps, *pol.obs_shape))
                .astype(np.float32)
            )
            (got,) = sess.run(["action"], {"obs": obs})
            assert np.allclose(got, pol.act(obs, deterministic=True), atol=1e-5), label

            def onnx_step(o: np.ndarray) -> None:
                sess.run(["action"], {"obs": o})

            def frozen_step(o: np.ndarray) -> None:
                pol.act(o, deterministic=True)

            onnx_s = best_loop(onnx_step, obs, args.repeat)
            frozen_s = best_loop(frozen_step, obs, args.repeat)
            print(
                f"{label}: onnx {onnx_s * 1e6:.1f} us/step, frozen {frozen_s * 1e6:.1f} "
                f"us/step, onnx/frozen {onnx_s / frozen_s:.2f} ({m.size / 1024:.0f} KiB)"
            )


if __name__ == "__main__":
    main()
