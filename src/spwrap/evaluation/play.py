"""Play one episode between chosen versions: frames for a GIF, the trajectory for a plot.

Frames come from the env's ``render()`` with ``render_mode="rgb_array"``; the trajectory from
an env's ``trajectory`` property (agent -> array ``(T, >= 2)`` of positions), when it has one.
An env whose positions are 3D says so with ``trajectory_dims = 3`` (attribute or metadata); an
env with walls gives them as ``trajectory_bounds``, one ``(low, high)`` per axis (attribute or
metadata; the arena pack's: its 3000 x 3000 mm square), which the trajectory plot draws.

Example:
    >>> rec = play_episode(EvalRun("runs/toy"), {"predator": "latest", "prey": 0})  # doctest: +SKIP
    >>> save_gif(rec.frames, "episode.gif")
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.env.copies import (
    EnvCopy,
    FixedOpponents,
    all_finite,
    describe_exception,
    nonfinite_kind,
)
from spwrap.errors import ConfigError, EnvError, SpwrapError
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import Player
from spwrap.storage.archive import atomic_write


class RenderError(SpwrapError):
    """The env cannot render the frames asked for."""


@dataclass
class EpisodeRecording:
    players: dict[str, Player]
    winner: str | None
    length: int
    frames: list[np.ndarray] = field(default_factory=list)
    trajectory: dict[str, np.ndarray] | None = None
    trajectory_dims: int = 2
    gif: Path | None = None
    trajectory_bounds: list[tuple[float, float]] | None = None
    trajectory_plot: Path | None = None


def _trajectory(env: Any) -> tuple[dict[str, np.ndarray] | None, int]:
    traj = getattr(env, "trajectory", None)
    if callable(traj):
        traj = traj()
    dims = getattr(env, "trajectory_dims", None) or (getattr(env, "metadata", None) or {}).get(
        "trajectory_dims", 2
    )
    if not isinstance(traj, Mapping):
        return None, int(dims)
    return {a: np.asarray(x) for a, x in traj.items()}, int(dims)


def _bounds(env: Any) -> list[tuple[float, float]] | None:
    """The env's walls, ``trajectory_bounds`` (attribute or metadata), if it says."""
    raw = getattr(env, "trajectory_bounds", None) or (getattr(env, "metadata", None) or {}).get(
        "trajectory_bounds"
    )
    if raw is None:
        return None
    try:
        bounds = [(float(lo), float(hi)) for lo, hi in raw]
    except (TypeError, ValueError):
        return None
    return bounds if bounds and all(lo < hi for lo, hi in bounds) else None


def play_episode(
    run: EvalRun,
    versions: Mapping[str, str | int] | None = None,
    seed: int = 0,
    deterministic: bool = True,
    render: bool = True,
    max_frames: int = 2000,
    frame_stride: int = 1,
    progress: PlayProgress | None = None,
) -> EpisodeRecording:
    """Play one episode of ``run``'s env.

    Args:
        run: the opened run.
        versions: team -> version id, index in training order (-1 = latest) or ``"latest"``;
            teams not given play their latest version.
        seed: the env reset seed.
        deterministic: the policies act deterministically.
        render: collect ``rgb_array`` frames.
        max_frames: keep at most this many frames (evenly thinned).
        frame_stride: render every ``frame_stride``-th step only (the first and the last
            frame always), which also saves the time of the other renders.
        progress: told of each step played (:data:`PlayProgress`).
    """
    if isinstance(frame_stride, bool) or not isinstance(frame_stride, int) or frame_stride < 1:
        raise ConfigError(f"frame stride {frame_stride!r}: give an integer >= 1 (1: every frame)")
    versions = dict(versions or {})
    for t in versions:
        run.check_team(t)
    players = {t: run.resolve_version(t, versions.get(t, "latest")) for t in run.teams}
    env = run.env.make_env(render_mode="rgb_array" if render else None)
    check = run.env.check_finite
    try:
        m = EnvCopy(
            env,
            run.env.teams,
            learner="",
            outcome=run.env.outcome,
            where="the episode",
            check_finite=check,
        )
        m.set_opponents(
            FixedOpponents(
                {t: run.policy(p) for t, p in players.items()},
                {t: p.version for t, p in players.items()},
            )
        )
        frames: list[np.ndarray] = []

        def grab(last: bool = False) -> None:
            if render and (last or m.length % frame_stride == 0):
                try:
                    frame = env.render()
                except SpwrapError:
                    raise
                except Exception as exc:
                    raise EnvError(
                        f"env raised {describe_exception(exc)} in render() {m.at()}"
                    ) from exc
                if frame is None:
                    raise RenderError(
                        f"env {run.env.pack.name!r} rendered no rgb_array frame; "
                        f"play without --gif (trajectory only)"
                    )
                frames.append(np.asarray(frame, dtype=np.uint8))

        limit = run.env.max_length()
        try:
            m.reset(seed=seed)
            grab()
            while True:
                actions: dict[str, Any] = {}
                for _, agent, opp in m.opponent_agents():
                    obs = np.asarray(m.obs[agent])
                    if check and not all_finite(obs):
                        raise EnvError(f"observation of {agent} is {nonfinite_kind(obs)} {m.at()}")
                    actions[agent] = opp.act(obs[None], deterministic=deterministic)[0]
                out = m.step(actions)
                if progress is not None:
                    progress("playing", m.length, limit)
                if out.done:
                    grab(last=True)
                    break
                grab()
        except EnvError as exc:
            names = " vs ".join(f"{t} {p.version}" for t, p in players.items())
            raise EnvError(f"{exc}, playing {names} (seed {seed})") from exc
        traj, dims = _trajectory(env)
        bounds = _bounds(env)
    finally:
        env.close()
    if len(frames) > max_frames:
        keep = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
        frames = [frames[i] for i in keep]
    return EpisodeRecording(
        players, out.winner, m.length, frames, traj, dims, trajectory_bounds=bounds
    )


GIF_SUFFIXES = (".gif",)
#: ``progress(stage, done, total)``: ``"playing"`` steps of the episode (``total`` the env's step
#: limit, or None when its parameters name none), then ``"writing GIF"`` frames.
PlayProgress = Callable[[str, int, int | None], None]

#: What ``--trajectory`` writes (matplotlib picks the format from the suffix).
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_output_file(path: str | Path, option: str, suffixes: tuple[str, ...]) -> Path:
    """Check, before any work, that a file can be written at ``path``: a name ending in one
    of ``suffixes``, not an existing folder, in a folder that exists or can be created
    (missing parent folders are created on writing, as ``mkdir -p`` would) and is writable.

    Raises:
        ConfigError: one line saying what is wrong and what would be accepted.
    """
    p = Path(path)
    accepted = (
        suffixes[0] if len(suffixes) == 1 else f"{', '.join(suffixes[:-1])} or {suffixes[-1]}"
    )
    if p.is_dir():
        raise ConfigError(
            f"{option} {p} is a folder; give a file name ending in {accepted}, "
            f"e.g. {p / ('episode' + suffixes[0])}"
        )
    if p.suffix.lower() not in suffixes:
        got = f"not {p.suffix!r}" if p.suffix else "it has no extension"
        raise ConfigError(f"{option} {p}: the file name must end in {accepted} ({got})")
    folder = p.absolute().parent
    while not folder.exists() and not folder.is_symlink() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(f"{option} {p}: {folder} is not a folder; choose a path in a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(
            f"{option} {p}: cannot write in {folder} (permission denied); choose a writable folder"
        )
    return p


def save_gif(
    frames: list[np.ndarray],
    path: str | Path,
    fps: float = 10.0,
    min_width: int = 240,
    progress: PlayProgress | None = None,
) -> Path:
    """Write frames as an animated GIF, atomically; small frames are scaled up (nearest
    neighbour). Missing parent folders are created; ``progress`` is told of each frame
    converted (stage ``"writing GIF"``)."""
    from PIL import Image

    if not frames:
        raise RenderError("no frames to write")
    if not math.isfinite(fps) or fps <= 0:
        raise ConfigError(f"fps={fps}: must be a positive number")
    path = check_output_file(path, "gif", GIF_SUFFIXES)
    h, w = frames[0].shape[:2]
    scale = max(1, int(np.ceil(min_width / max(1, w))))
    images = []
    for i, f in enumerate(frames, 1):
        img = Image.fromarray(np.ascontiguousarray(f[..., :3]))
        if scale > 1:
            img = img.resize((w * scale, h * scale), Image.Resampling.NEAREST)
        images.append(img.convert("P", palette=Image.Palette.ADAPTIVE))
        if progress is not None:
            progress("writing GIF", i, len(frames))
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        loop=0,
        duration=max(20, int(1000 / fps)),
    )
    atomic_write(path, buf.getvalue())
    return path
