"""Parameters of the arena: one validated model shared by the env, the batch and the pack.

``ArenaEnv(**kwargs)``, ``BatchedArena(n, **kwargs)`` and ``env.arena.*=...`` overrides all go
through :class:`ArenaParams`, so an unknown key or a value out of range fails the same way
everywhere. The pack's parameters, :class:`ArenaPackParams`, add the knobs of its scripted
bots (``bot_*``), which the env never sees.

Example:
    >>> ArenaParams(n_predators=2).n_prey
    1
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, SerializerFunctionWrapHandler, model_serializer, model_validator

from spwrap.params import PluginParams
from spwrap_arena import bots
from spwrap_arena.physics import ARENA_SIZE, CATCH_DISTANCE, MAX_SPEED, ROBOT_RADIUS

#: How many robots one team may have (the fixed starts need 173 mm spacing at 16).
MAX_TEAM_SIZE = 16


class ArenaParams(PluginParams):
    """Parameters of the evorobot-style predator-prey arena."""

    n_predators: int = Field(
        1, ge=1, le=MAX_TEAM_SIZE, description="Number of predator robots (predator_0..)."
    )
    n_prey: int = Field(1, ge=1, le=MAX_TEAM_SIZE, description="Number of prey robots (prey_0..).")
    max_cycles: int = Field(
        1000, ge=1, description="Steps of 0.1 s before the episode is truncated (the prey win)."
    )
    predator_speed: float = Field(
        400.0,
        gt=0.0,
        le=MAX_SPEED,
        description="Top wheel speed of a predator in mm/s (action 1.0); at most 850 so a "
        "robot moves less than its radius per step.",
    )
    prey_speed: float = Field(
        500.0,
        gt=0.0,
        le=MAX_SPEED,
        description="Top wheel speed of a prey in mm/s (action 1.0); at most 850.",
    )
    randomize: bool = Field(
        False,
        description="Uniform random start positions and headings drawn from the env's "
        "np_random; False gives the original fixed starts (predator_0 at (1000, 1500) "
        "heading 0, prey_0 at (2000, 1500) heading pi).",
    )
    min_separation: float = Field(
        500.0,
        ge=CATCH_DISTANCE,
        le=ARENA_SIZE / 2,
        description="Smallest distance in mm between any two robot centres at a randomised "
        "start (only used with randomize=True).",
    )
    reward: Literal["thesis", "native"] = Field(
        "thesis",
        description="'thesis': zero-sum, each step prey +1 and predators -1, at a catch "
        "predators +10 and prey -10, at the time limit prey +10 and predators -10. "
        "'native': evorobotpy2-style survival fitness, each step the prey get "
        "1/max_cycles and at a catch the predators get the fraction of time left, so an "
        "episode's predator and prey returns sum to 1.",
    )
    shaping: float = Field(
        0.0,
        ge=0.0,
        description="Weight of a distance term added to the reward every step: each "
        "predator gets -shaping x d / D and each prey +shaping x d / D, where d is the "
        "smallest predator-prey centre distance of the step (after the move) and D the "
        "arena's diagonal (4243 mm), so the thesis scheme stays zero-sum; 0 (the default) "
        "is the thesis' sparse reward, bit for bit.",
    )

    @model_serializer(mode="wrap")
    def _without_new_defaults(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """The dump leaves out ``shaping`` at its default: the parameters are part of every
        evaluation cache key (the env's fingerprint), so the matches cached by runs made
        before ``shaping`` existed stay valid."""
        data: dict[str, Any] = handler(self)
        if self.shaping == 0.0:
            data.pop("shaping", None)
        return data

    @model_validator(mode="after")
    def _room_for_everyone(self) -> ArenaParams:
        """Reject randomised starts that cannot fit ``n`` robots ``min_separation`` apart."""
        n = self.n_predators + self.n_prey
        side = ARENA_SIZE - CATCH_DISTANCE
        # Hexagonal packing bound: n disks of radius s/2 in a square of side `side` + s.
        capacity = (
            0.9069 * (side + self.min_separation) ** 2 / (3.1416 * (self.min_separation / 2) ** 2)
        )
        if self.randomize and n > 0.5 * capacity:
            raise ValueError(
                f"min_separation={self.min_separation} mm leaves no room for {n} robots in a "
                f"{ARENA_SIZE:.0f} mm arena; lower min_separation or the team sizes"
            )
        return self


class ArenaPackParams(ArenaParams):
    """The ``arena`` pack's parameters: the env's plus the knobs of its scripted bots."""

    bot_reaction: float = Field(
        bots.REACTION,
        gt=ROBOT_RADIUS,
        description="Centre distance in mm of the nearest opponent below which the 'evasion' "
        "bot starts to run (it keeps still farther away); larger is harder to catch.",
    )
    bot_speed: float = Field(
        bots.SPEED,
        gt=0.0,
        le=1.0,
        description="Fraction of its top wheel speed at which the 'evasion' bot runs "
        "(lower is a weaker prey reference: at 0.8 it is as fast as the predator).",
    )
    bot_turn_gain: float = Field(
        bots.TURN_GAIN,
        gt=0.0,
        description="Wheel difference per radian of bearing error of both bots (how fast "
        "they turn toward the direction they want).",
    )
    bot_noise: float = Field(
        bots.NOISE,
        ge=0.0,
        description="Std of the Gaussian wheel noise of the scripted bots when they act "
        "stochastically.",
    )

    def env_kwargs(self) -> dict[str, Any]:
        """The fields of :class:`ArenaParams` only (what ``ArenaEnv`` takes)."""
        return self.model_dump(include=set(ArenaParams.model_fields))
