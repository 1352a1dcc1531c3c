"""``spwrap export``: a frozen version's deterministic policy as an ONNX model, for a robot.

The model is built node by node with the ``onnx`` helper API straight from the version's
safetensors weights and architecture (the same tensors :class:`~spwrap.policies.frozen.FrozenPolicy`
runs; no torch export), so it acts exactly as ``FrozenPolicy.act(obs, deterministic=True)``:

- ``categorical``: ``action`` = argmax of the logits, int64, shape ``[batch]``;
- ``gaussian``: the mean clipped to ``[low, high]``, float32, ``[batch, *action_shape]``;
- ``squashed_gaussian`` (SAC): ``low + (tanh(mean) + 1) / 2 * (high - low)``, float32.

The input is ``obs``, float32 ``[batch, *obs_shape]``, raw as the env gives it: a version
trained with ``algo.normalize_obs`` starts the graph with its own statistics,
``clip(obs * scale + shift, -clip, clip)`` (``scale = 1 / sqrt(var + eps)``, ``shift =
-mean * scale``, float32; metadata ``obs_norm`` says so). The model's ``metadata_props`` hold
the observation and action spaces (JSON), the version's id, team, round, timesteps and
sha256, and the spwrap version. The run is read as every reader reads it (hash-checked
weights, paths checked, nothing unpickled); only the ``.onnx`` file is written.

Example:
    >>> [m] = export("runs/toy", ["team=predator", "out=predator.onnx"])  # doctest: +SKIP
    >>> m.path
    PosixPath('predator.onnx')
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictStr

from spwrap import __version__
from spwrap.errors import ConfigError, SpwrapError, reading_runs
from spwrap.policies.frozen import FrozenPolicy
from spwrap.policies.normalize import OBS_PREFIX
from spwrap.storage.archive import atomic_write

#: ONNX operator set of the exported graph (ONNX 1.12+, onnxruntime 1.12+) and its IR version
OPSET = 17
IR_VERSION = 8
INPUT, OUTPUT = "obs", "action"
SUFFIXES = (".onnx",)
_ONNX_ACTIVATIONS = {"tanh": "Tanh", "relu": "Relu", "elu": "Elu", "identity": "Identity"}
_SAFE_ID = re.compile(r"[\w.-]{1,120}")


class ExportError(SpwrapError):
    """The ONNX export cannot run here (the optional ``onnx`` package is missing)."""


class ExportOptions(BaseModel):
    """``key=value`` options of ``spwrap export``."""

    model_config = ConfigDict(extra="forbid")

    team: StrictStr | None = Field(None, description="the team to export (default: every team)")
    version: Any = Field(
        "latest", description="a version id, an index in training order (-1 latest) or latest"
    )
    out: StrictStr | None = Field(
        None, description="the .onnx file (default: RUN/export/<version>.onnx); needs team="
    )


@dataclass(frozen=True)
class ExportedModel:
    """One written ONNX file and the version it holds."""

    team: str
    version: str
    sha256: str
    dist: str
    path: Path
    size: int

    @property
    def output(self) -> str:
        """What the model's ``action`` output is, in words."""
        return {
            "categorical": "argmax action (int64)",
            "gaussian": "mean action clipped to the action bounds (float32)",
            "squashed_gaussian": "tanh-squashed mean scaled to the action bounds (float32)",
        }[self.dist]


def require_onnx(what: str = "spwrap export") -> None:
    """Raise :class:`ExportError` (one line, naming ``what`` needs it) unless the ``onnx``
    package is installed."""
    try:
        _onnx()
    except ExportError:
        raise ExportError(f"{what} needs the onnx package: pip install 'spwrap[onnx]'") from None


def _onnx() -> Any:
    try:
        import onnx
    except ImportError:
        raise ExportError(
            "spwrap export needs the onnx package: pip install 'spwrap[onnx]'"
        ) from None
    return onnx


def space_json(space: gym.Space) -> dict[str, Any]:
    """A gymnasium space as plain JSON (``null`` bounds are unbounded)."""
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):

        def bound(a: np.ndarray) -> list[float | None]:
            return [float(x) if np.isfinite(x) else None for x in np.asarray(a, float).ravel()]

        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": bound(space.low),
            "high": bound(space.high),
        }
    return {"type": type(space).__name__, "repr": str(space)}


def build_model(
    tensors: Mapping[str, np.ndarray],
    arch: Mapping[str, Any],
    metadata: Mapping[str, str] | None = None,
) -> Any:
    """The ONNX model (``onnx.ModelProto``, checked) of a policy's deterministic action.

    Args:
        tensors: the version's weights, as stored in its safetensors file.
        arch: its architecture description (validated here as :class:`FrozenPolicy` does).
        metadata: string key/values added to the model's ``metadata_props``.
    """
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    pol = FrozenPolicy(tensors, arch)  # the same checks as loading the version to play
    t = {
        k: np.ascontiguousarray(v, dtype=np.float32)
        for k, v in tensors.items()
        if not k.startswith(f"{OBS_PREFIX}.")  # the statistics are no weights
    }
    inits: list[Any] = []
    nodes: list[Any] = []

    def const(name: str, value: np.ndarray | np.generic) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    x = INPUT
    if pol.obs_norm is not None:  # as FrozenPolicy: normalise with the version's statistics
        scale, shift = pol.obs_norm.scale_shift()
        bound = np.float32(pol.obs_norm.clip)
        nodes += [
            helper.make_node("Mul", [x, const("obs_norm.scale", scale)], ["obs_scaled"]),
            helper.make_node(
                "Add", ["obs_scaled", const("obs_norm.shift", shift)], ["obs_shifted"]
            ),
            helper.make_node(
                "Clip",
                ["obs_shifted", const("obs_norm.low", -bound), const("obs_norm.high", bound)],
                ["obs_norm"],
            ),
        ]
        x = "obs_norm"
    if len(pol.obs_shape) > 1:
        nodes.append(helper.make_node("Flatten", [x], ["flat"], axis=1))
        x = "flat"
    op = _ONNX_ACTIVATIONS[pol.arch.get("activation", "tanh")]
    layers = [f"hidden.{i}" for i in range(pol.arch["n_hidden"])] + ["head"]
    for name in layers:
        w = const(f"{name}.weight", t[f"{name}.weight"])
        b = const(f"{name}.bias", t[f"{name}.bias"])
        # Gemm with transB: the weights stay (outputs, inputs) as torch and safetensors hold them
        nodes.append(helper.make_node("Gemm", [x, w, b], [f"{name}.out"], transB=1))
        x = f"{name}.out"
        if name != "head":
            kw: dict[str, Any] = {"alpha": 1.0} if op == "Elu" else {}
            nodes.append(helper.make_node(op, [x], [f"{name}.act"], **kw))
            x = f"{name}.act"
    batch = "batch"
    if pol.dist == "categorical":
        nodes.append(
            helper.make_node("ArgMax", [x], [OUTPUT], axis=1, keepdims=0, select_last_index=0)
        )  # the first maximum, as numpy
        out_shape: list[str | int] = [batch]
        out_type = TensorProto.INT64
    else:
        shape = list(pol.action_shape)
        if len(shape) != 1:
            target = const("action_shape", np.array([0, *shape], dtype=np.int64))  # 0: keep batch
            nodes.append(helper.make_node("Reshape", [x, target], ["mean"]))
            x = "mean"
        low = np.asarray(pol.arch["low"], dtype=np.float32).reshape(shape)
        high = np.asarray(pol.arch["high"], dtype=np.float32).reshape(shape)
        if pol.dist == "gaussian":  # np.clip(mean, low, high) = min(max(mean, low), high)
            nodes.append(helper.make_node("Max", [x, const("low", low)], ["above_low"]))
            nodes.append(helper.make_node("Min", ["above_low", const("high", high)], [OUTPUT]))
        else:  # low + (tanh(mean) + 1) * 0.5 * (high - low), in FrozenPolicy's order
            nodes += [
                helper.make_node("Tanh", [x], ["squashed"]),
                helper.make_node("Add", ["squashed", const("one", np.float32(1.0))], ["plus1"]),
                helper.make_node("Mul", ["plus1", const("half", np.float32(0.5))], ["unit"]),
                helper.make_node("Mul", ["unit", const("range", high - low)], ["scaled"]),
                helper.make_node("Add", [const("low", low), "scaled"], [OUTPUT]),
            ]
        out_type, out_shape = TensorProto.FLOAT, [batch, *shape]
    vid = str(pol.arch.get("version") or "policy")
    graph = helper.make_graph(
        nodes,
        re.sub(r"[^\w.-]", "_", vid)[:120],
        [helper.make_tensor_value_info(INPUT, TensorProto.FLOAT, [batch, *pol.obs_shape])],
        [helper.make_tensor_value_info(OUTPUT, out_type, out_shape)],
        initializer=inits,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        ir_version=IR_VERSION,
        producer_name="spwrap",
        producer_version=__version__,
        doc_string=f"deterministic {pol.dist} policy of {vid}",
    )
    props = {
        "dist": pol.dist,
        "activation": str(pol.arch.get("activation", "tanh")),
        "obs_norm": "true" if pol.obs_norm is not None else "false",
        "spwrap_version": __version__,
        **dict(metadata or {}),
    }
    helper.set_model_props(model, {str(k): str(v) for k, v in props.items()})
    onnx.checker.check_model(model, full_check=True)
    return model


def export(
    run_dir: str | Path, options: Sequence[str] | Mapping[str, Any] = (), registry: Any = None
) -> list[ExportedModel]:
    """Write the ONNX model of one version of one team, or of every team.

    Args:
        run_dir: the run.
        options: ``team=predator`` (default: every team, one file each),
            ``version=latest`` (an id, an index in training order, -1 latest) and
            ``out=FILE.onnx`` (with ``team=``; default ``RUN/export/<version>.onnx``).
        registry: plugins (the process-wide registry by default).

    Returns:
        One :class:`ExportedModel` per file written, in the run's team order.
    """
    from spwrap.evaluation.engine import EvalRun
    from spwrap.evaluation.options import parse_options
    from spwrap.evaluation.play import check_output_file
    from spwrap.trust import DATA_FOLDERS, check_out_folder, inside

    opts = parse_options(options, ExportOptions, "export")
    if isinstance(opts.version, bool) or not isinstance(opts.version, (int, str)):
        raise ConfigError(
            f"export: version={opts.version!r} is not a version: give a version "
            f"id, an index in training order (-1 latest) or latest"
        )
    _onnx()  # before reading anything
    out = None
    if opts.out is not None:
        if Path(opts.out).is_dir():
            raise ConfigError(
                f"export: out={opts.out} is a folder; give a file name ending in "
                f".onnx, e.g. {Path(opts.out) / 'policy.onnx'}"
            )
        out = check_output_file(opts.out, "export: out=", SUFFIXES)
        # never among the run's data (its export/ folder is where export writes by default)
        keep = tuple(f for f in DATA_FOLDERS if f != "export")
        check_out_folder(out.parent, [run_dir], "export: out=", keep)
    if out is not None and opts.team is None:
        raise ConfigError(
            f"export: out={out} names one file; add team=TEAM, or leave out out= "
            f"to write every team's model under RUN/export/"
        )
    written: list[ExportedModel] = []
    with reading_runs([run_dir]), EvalRun(run_dir, registry) as run:
        if opts.team is not None:
            teams = [run.check_team(opts.team)]
        else:
            ref = opts.version
            owner = [t for t in run.teams if any(v.id == ref for v in run.versions(t))]
            teams = owner or run.teams  # a version id exports its own team only
        players = [run.resolve_version(t, opts.version) for t in teams]  # all checked first
        env = run.env.make_env()
        try:
            spaces = {
                t: (
                    env.observation_space(run.env.teams[t][0]),
                    env.action_space(run.env.teams[t][0]),
                )
                for t in teams
            }
        finally:
            env.close()
        jobs = []
        for p in players:
            run.policy(p)  # hash, architecture and the env's spaces checked, as play does
            if not _SAFE_ID.fullmatch(p.version):
                raise ConfigError(
                    f"version id {p.version[:60]!r} cannot name a file; give out=FILE.onnx"
                )
            path = (
                out
                if out is not None
                else inside(
                    run.dir, f"export/{p.version}.onnx", ("export",), f"version {p.version}"
                )
            )
            jobs.append((p, check_output_file(path, "export: out=", SUFFIXES)))
        for p, path in jobs:
            info = run.archive.get(p.version)
            tensors, meta = run.archive.load(p.version)
            pol = FrozenPolicy.from_metadata(tensors, meta)
            obs_space, act_space = spaces[p.team]
            props = {
                "version_id": p.version,
                "team": p.team,
                "sha256": p.sha256,
                "round": str(info.round),
                "timesteps": str(info.timesteps),
                "run": run.name,
                "observation_space": json.dumps(space_json(obs_space)),
                "action_space": json.dumps(space_json(act_space)),
            }
            model = build_model(tensors, pol.arch, props)
            data = model.SerializeToString()
            atomic_write(path, data)
            written.append(ExportedModel(p.team, p.version, p.sha256, pol.dist, path, len(data)))
    return written
