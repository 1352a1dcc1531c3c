"""Run a policy exported by ``spwrap export`` in a robot's control loop: numpy and
onnxruntime only (no torch, no spwrap on the robot).

    spwrap export runs/toy team=predator out=predator.onnx
    python examples/deploy_onnx.py --model predator.onnx --steps 200 --hz 50

Each tick reads the sensors (here a synthetic random walk inside the observation bounds
written in the model's metadata), runs the policy on one observation, and sends the action
to the actuators (here checked against the action space and counted). It prints the
policy's latency per tick and the actions it sent.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
import onnxruntime as ort


@dataclass
class Args:
    model: str = "policy.onnx"
    """the .onnx file written by spwrap export"""
    steps: int = 200
    """control ticks to run"""
    hz: float = 0.0
    """control rate (0: as fast as possible)"""
    seed: int = 0
    """seed of the synthetic sensors"""
    threads: int = 1
    """onnxruntime intra-op threads (1 suits a small MLP on a robot's CPU)"""
    print_modules: bool = False
    """print the top-level modules this process imported (to check: no torch)"""


class Sensors:
    """A stand-in for the robot's sensors: a random walk that stays inside the bounds."""

    def __init__(self, space: dict, seed: int) -> None:
        self.shape = tuple(space["shape"])
        size = int(np.prod(self.shape))
        low = np.array([-1.0 if v is None else v for v in space["low"]], dtype=np.float32)
        high = np.array([1.0 if v is None else v for v in space["high"]], dtype=np.float32)
        self.low, self.high = low.reshape(self.shape), high.reshape(self.shape)
        self.rng = np.random.default_rng(seed)
        self.x = self.rng.uniform(self.low, self.high).astype(np.float32)
        self.step_size = 0.05 * (self.high - self.low)
        assert self.x.size == size

    def read(self) -> np.ndarray:
        noise = self.rng.standard_normal(self.shape).astype(np.float32)
        self.x = np.clip(self.x + self.step_size * noise, self.low, self.high)
        return self.x


class Actuators:
    """A stand-in for the motors: refuses an action outside the action space."""

    def __init__(self, space: dict) -> None:
        self.space = space
        self.sent: list[np.ndarray] = []

    def send(self, action: np.ndarray) -> None:
        if self.space["type"] == "Discrete":
            a = int(action)
            if not 0 <= a < self.space["n"]:
                raise ValueError(f"action {a} outside Discrete({self.space['n']})")
        else:
            low = np.array([-np.inf if v is None else v for v in self.space["low"]])
            high = np.array([np.inf if v is None else v for v in self.space["high"]])
            flat = np.asarray(action, dtype=np.float64).ravel()
            if not (np.all(flat >= low - 1e-6) and np.all(flat <= high + 1e-6)):
                raise ValueError(f"action {flat} outside [{low}, {high}]")
        self.sent.append(np.asarray(action))


def main(args: Args) -> dict[str, float]:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = args.threads
    session = ort.InferenceSession(args.model, opts, providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    obs_space, act_space = json.loads(meta["observation_space"]), json.loads(meta["action_space"])
    print(
        f"{meta['team']} {meta['version_id']} (sha256 {meta['sha256'][:12]}..., spwrap "
        f"{meta['spwrap_version']}): obs {obs_space['shape']} -> {act_space['type']}"
    )
    sensors, motors = Sensors(obs_space, args.seed), Actuators(act_space)
    period = 1.0 / args.hz if args.hz > 0 else 0.0
    latencies = []
    next_tick = time.perf_counter()
    for _ in range(args.steps):
        obs = sensors.read()
        t0 = time.perf_counter()
        (action,) = session.run(["action"], {"obs": obs[None]})
        latencies.append(time.perf_counter() - t0)
        motors.send(action[0])
        if period:
            next_tick += period
            time.sleep(max(0.0, next_tick - time.perf_counter()))
    us = np.array(latencies) * 1e6
    sent = np.array(motors.sent, dtype=np.float64)
    print(
        f"{args.steps} ticks: policy latency median {np.median(us):.1f} us, "
        f"p99 {np.percentile(us, 99):.1f} us; actions mean {sent.mean():.3f}, "
        f"min {sent.min():.3f}, max {sent.max():.3f}"
    )
    if args.print_modules:
        print("modules: " + json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
    return {"median_us": float(np.median(us)), "ticks": float(args.steps)}


def field_help() -> dict[str, str]:
    """The docstring under each field of :class:`Args`, read from this file's source."""
    body = ast.parse(inspect.getsource(Args)).body[0].body  # type: ignore[attr-defined]
    out = {}
    for node, after in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                out[node.target.id] = " ".join(str(after.value.value).split())
    return out


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The whole module docstring as the description, each option's default after its help."""


def parse(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    helps = field_help()
    for f in dataclasses.fields(Args):
        flag = f"--{f.name.replace('_', '-')}"
        if isinstance(f.default, bool):
            parser.add_argument(flag, action="store_true", help=helps.get(f.name))
        else:
            parser.add_argument(
                flag, type=type(f.default), default=f.default, help=helps.get(f.name)
            )
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    main(parse())
