"""The base of every plugin's parameter model (env packs, samplers, backends)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class PluginParams(BaseModel):
    """Base of every plugin's parameter model: unknown keys are errors.

    Example:
        >>> class MyParams(PluginParams):
        ...     size: int = 5
        >>> MyParams(size=3).size
        3
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
