"""Parameters of capture the flag: one validated model for the env, the batched core and the pack.

``CaptureEnv(**kwargs)``, ``BatchedCapture(n, **kwargs)`` and ``env.*=...`` overrides on the
command line all go through :class:`CaptureParams`, so an unknown key or a value out of range
fails the same way everywhere (spwrap shows it as one ``error:`` line).

Example:
    >>> CaptureParams(n_blue=3).width
    8
"""

from __future__ import annotations

from pydantic import Field, field_validator

from spwrap import PluginParams

#: The most agents one team may have.
MAX_TEAM_SIZE = 8


class CaptureParams(PluginParams):
    """Parameters of the two-team grid capture the flag."""

    n_red: int = Field(2, ge=1, le=MAX_TEAM_SIZE, description="agents of team red (red_0..)")
    n_blue: int = Field(2, ge=1, le=MAX_TEAM_SIZE, description="agents of team blue (blue_0..)")
    width: int = Field(8, ge=4, le=64, description="columns of the grid (even: two halves)")
    height: int = Field(5, ge=1, le=64, description="rows of the grid")
    max_cycles: int = Field(60, ge=1, description="steps before the episode ends in a draw")
    randomize: bool = Field(
        True,
        description="random start cells in the own half (seeded by reset), else the "
        "own back column",
    )
    pickup_reward: float = Field(
        0.1,
        ge=0.0,
        le=1.0,
        description="worth of holding the enemy flag: paid at the pickup, taken back (and paid "
        "to the other team) when the carrier is tagged; a capture is worth 1",
    )

    @field_validator("width")
    @classmethod
    def _even(cls, v: int) -> int:
        if v % 2:
            raise ValueError(f"width must be even (two halves of the same size), got {v}")
        return v
