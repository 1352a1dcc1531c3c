"""The ``drones`` env pack: registers :class:`DronesPack` through spwrap's hook.

Example:
    >>> pack = DronesPack()
    >>> params = pack.params({"n_predators": 2, "randomize": True})
    >>> env = pack.make_env(params)
    >>> pack.team_spec(params).resolve(env.possible_agents)
    {'predator': ['predator_0', 'predator_1'], 'prey': ['prey_0']}
    >>> env.close()
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, model_validator

from spwrap.params import PluginParams
from spwrap.plugins.envpack import EnvPack, Opponent, ScriptedFactory
from spwrap.plugins.hookspecs import hookimpl
from spwrap.plugins.predator_prey import BotFactory, PredatorPreyPack, bot_knobs

if TYPE_CHECKING:  # pybullet loads only when an env or a bot is made
    from spwrap_drones.env import DronesParallelEnv

Length = Annotated[float, Field(gt=0)]
#: The knobs of the scripted bots: pack parameters the env never sees.
BOT_KEYS = {"bot_noise", "bot_reaction", "bot_speed"}
#: The env parameters a scripted bot reads (its arguments of the same names).
BOT_ENV_KEYS = {"n_predators", "n_prey", "box_size", "action", "rpm_range", "control_hz"}


class DronesParams(PluginParams):
    """Parameters of the ``drones`` env pack."""

    n_predators: int = Field(1, ge=1, description="Number of predator drones (predator_0..).")
    n_prey: int = Field(1, ge=1, description="Number of prey drones (prey_0..).")
    max_cycles: int = Field(
        1000, ge=1, description="Control steps per episode; the prey win when it runs out."
    )
    box_size: tuple[Length, Length, Length] = Field(
        (3.0, 3.0, 2.0),
        description="Closed arena (X, Y, Z) in m: x in [-X/2, X/2], y in [-Y/2, Y/2], z in [0, Z].",
    )
    physics_hz: int = Field(240, ge=1, description="PyBullet physics steps per second.")
    control_hz: int = Field(
        48, ge=1, description="Env steps per second; must divide physics_hz (5 substeps)."
    )
    action: Literal["vel", "rpm"] = Field(
        "vel",
        description=(
            "'vel': 3 values, desired velocity action * max_speed tracked by the built-in "
            "cascaded PID; 'rpm': 4 values, rotor speeds hover_rpm * (1 + rpm_range * action)."
        ),
    )
    max_speed: float = Field(
        1.0, gt=0, description="Speed in m/s of a 'vel' action of 1 on one axis."
    )
    rpm_range: float = Field(
        0.05,
        gt=0,
        le=1,
        description="Fraction of the hover rpm that an 'rpm' action of +-1 adds or removes.",
    )
    reward: Literal["thesis", "native"] = Field(
        "thesis",
        description=(
            "'thesis': +1/-1 survival per step, +-10 at the end (a crash: crashing team -10, "
            "other +10); 'native': distance shaping -d/D for predators, +d/D for prey, "
            "+-10 at the end."
        ),
    )
    randomize: bool = Field(
        False,
        description="Uniform random starts (seeded) instead of predators at x=-X/3, prey at +X/3.",
    )
    min_separation: float = Field(
        1.0, ge=0, description="Smallest distance in m between two random starts."
    )
    catch_radius: float = Field(
        0.13, gt=0, description="Centre distance in m below which a predator catches a prey."
    )
    bot_noise: float = Field(
        0.1, ge=0, description="Std of the action noise of the scripted bots when stochastic."
    )
    bot_reaction: float = Field(
        0.42,
        gt=0,
        description="Distance in m of the nearest predator below which the 'evasion' bot "
        "starts to fly (it hovers farther away); larger is harder to catch.",
    )
    bot_speed: float = Field(
        1.0, gt=0, le=1, description="Fraction of max_speed at which the 'evasion' bot flies."
    )

    @model_validator(mode="after")
    def _substeps(self) -> DronesParams:
        if self.physics_hz % self.control_hz:
            raise ValueError(
                f"control_hz={self.control_hz} must divide physics_hz={self.physics_hz}"
            )
        return self


class DronesPack(PredatorPreyPack):
    """Crazyflie 2.x predator-prey in a PyBullet box: teams ``predator`` (``predator_*``) and
    ``prey`` (``prey_*``), bots ``pursuit`` and ``evasion``."""

    name = "drones"
    Params = DronesParams
    doc = "3D predator-prey with Crazyflie quadcopters in PyBullet (catch within 0.13 m)."

    def make_env(self, params: Any, render_mode: str | None = None) -> DronesParallelEnv:
        """A new :class:`~spwrap_drones.env.DronesParallelEnv` for ``params``."""
        from spwrap_drones.env import DronesParallelEnv

        kwargs = params.model_dump(exclude=BOT_KEYS)
        return DronesParallelEnv(**kwargs, render_mode=render_mode)

    def bot(self, params: Any, mode: str) -> ScriptedFactory:
        """``pursuit`` (toward the nearest opponent) or ``evasion`` (away from opponents and
        the box's faces), with the ``bot_*`` knobs of ``params``; either plays either team."""
        env = params.model_dump(include=BOT_ENV_KEYS)
        return BotFactory(drone_bot, mode, **env, **bot_knobs(params))


def drone_bot(*args: Any, **kwargs: Any) -> Opponent:
    """A :class:`~spwrap_drones.bots.DroneBot` (pybullet loads only when a bot is made)."""
    from spwrap_drones.bots import DroneBot

    return DroneBot(*args, **kwargs)


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``drones`` env pack."""
    return [DronesPack()]
