"""spwrap-capture: a two-team grid capture the flag and a recent-weighted sampler for spwrap.

The example of a third-party spwrap plugin package (see its README). Like a PettingZoo env
module, it exposes :func:`parallel_env`::

    import spwrap_capture
    env = spwrap_capture.parallel_env(n_red=2, n_blue=3)

The parts: :mod:`~spwrap_capture.params` (the validated parameters),
:mod:`~spwrap_capture.core` (the rules, and the numpy core stepping ``B`` copies),
:mod:`~spwrap_capture.env` (the ParallelEnv, a one-copy core),
:mod:`~spwrap_capture.sampler` (``recent_weighted``) and :mod:`~spwrap_capture.plugin`
(the env pack and the hooks spwrap calls).
"""

from __future__ import annotations

from typing import Any

from spwrap_capture.core import BatchedCapture, CaptureError, StepResult
from spwrap_capture.env import CaptureEnv
from spwrap_capture.params import CaptureParams

__version__ = "0.1.0"

__all__ = [
    "BatchedCapture",
    "CaptureEnv",
    "CaptureError",
    "CaptureParams",
    "StepResult",
    "parallel_env",
]


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> CaptureEnv:
    """Make the capture-the-flag ParallelEnv; ``kwargs`` are the fields of
    :class:`CaptureParams`."""
    return CaptureEnv(render_mode=render_mode, **kwargs)
