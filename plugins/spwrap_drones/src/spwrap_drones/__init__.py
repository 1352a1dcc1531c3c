"""spwrap-drones: 3D predator-prey with Crazyflie 2.x quadcopters in PyBullet.

Used like a PettingZoo env module::

    >>> import spwrap_drones
    >>> env = spwrap_drones.parallel_env(n_predators=1, n_prey=1)
    >>> obs, infos = env.reset(seed=0)
    >>> sorted(obs)
    ['predator_0', 'prey_0']
    >>> env.close()

With spwrap it is the env pack ``drones`` (``spwrap run env=drones``), see
:mod:`spwrap_drones.plugin`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from spwrap_drones.env import DronesParallelEnv

__all__ = ["DronesParallelEnv", "parallel_env"]


def parallel_env(**kwargs: Any) -> DronesParallelEnv:
    """Make the drones ParallelEnv; ``kwargs`` are those of :class:`DronesParallelEnv`."""
    from spwrap_drones.env import DronesParallelEnv

    return DronesParallelEnv(**kwargs)


def __getattr__(name: str) -> Any:
    # pybullet loads (and prints its build banner) only when an env is made, not when the
    # plugin registers: `spwrap plugins --json` must print JSON only.
    if name == "DronesParallelEnv":
        from spwrap_drones.env import DronesParallelEnv

        return DronesParallelEnv
    raise AttributeError(f"module 'spwrap_drones' has no attribute {name!r}")
