"""The base of every plugin's parameter model (env packs, samplers, backends)."""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator


def wants_int(annotation: Any) -> bool:
    """Whether a field's annotation is ``int`` or ``int | None`` (a count, a seed), where a
    boolean must not pass as 0 or 1."""
    if annotation is int:
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = set(typing.get_args(annotation)) - {type(None)}
        return args == {int}
    return False


class StrictCounts(BaseModel):
    """A model whose ``int`` fields refuse a boolean (pydantic takes ``true`` as 1): a
    ``rounds: true`` in a config file is an error, not one round."""

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_int(cls, value: Any, info: ValidationInfo) -> Any:
        field = cls.model_fields.get(info.field_name or "")
        if isinstance(value, bool) and field is not None and wants_int(field.annotation):
            raise ValueError(f"{value} is a boolean, not an integer")
        return value


class PluginParams(StrictCounts):
    """Base of every plugin's parameter model: unknown keys are errors.

    Example:
        >>> class MyParams(PluginParams):
        ...     size: int = 5
        >>> MyParams(size=3).size
        3
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
