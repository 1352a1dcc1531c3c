"""The thesis' zero-sum predator-prey reward scheme, shared by the env packs.

Each step the prey get +1 and the predators -1 (survival); at a catch the predators get +10
and the prey -10; at the time limit the prey get +10 and the predators -10 (thesis eq. 3.2,
3.3). The terminal reward replaces the survival reward of that step.
"""

from __future__ import annotations

from collections.abc import Iterable

SURVIVAL = 1.0
TERMINAL = 10.0


def thesis_rewards(
    predators: Iterable[str], prey: Iterable[str], caught: bool, time_up: bool
) -> dict[str, float]:
    """Rewards of one step for every agent.

    Args:
        predators: the predator agent ids alive this step.
        prey: the prey agent ids alive this step.
        caught: a predator caught a prey this step.
        time_up: the step limit was reached this step (and no catch happened).

    Example:
        >>> thesis_rewards(["adv"], ["agt"], caught=True, time_up=False)
        {'adv': 10.0, 'agt': -10.0}
    """
    if caught:
        prey_reward = -TERMINAL
    elif time_up:
        prey_reward = TERMINAL
    else:
        prey_reward = SURVIVAL
    rewards = {a: -prey_reward for a in predators}
    rewards.update({a: prey_reward for a in prey})
    return rewards
