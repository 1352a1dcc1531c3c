"""The simple_tag module of whichever mpe2 release is installed.

mpe2 1.2 renamed ``simple_tag_v3`` to ``simple_tag_v4``. For the settings this pack uses (full
observability, ``terminate_on_success=False``) the two make the same env, step for step
(``plugins/spwrap_mpe/tests/test_mpe2_versions.py`` plays both):

- v4 adds ``radius`` and ``knn_mode`` for partial observability; left at their defaults
  (``None``, ``"compact"``) every agent and landmark is observed, as in v3;
- v4 checks the scenario's success before the time limit, so success on the last cycle is a
  termination; simple_tag only reports success with ``terminate_on_success=True``, which the
  pack never sets: :class:`~spwrap_mpe.tag.TagEpisode` tests the catch itself, and a catch on
  the last cycle is a predator win with either release;
- ``dynamic_rescaling`` (``True`` in both) only scales what ``render()`` draws.

So a run's observations do not depend on the release and the pack takes what is installed.

Example:
    >>> from spwrap_mpe.simple_tag import simple_tag
    >>> env = simple_tag().parallel_env(num_obstacles=0, max_cycles=5)
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: simple_tag's module names, newest first.
MODULES = ("mpe2.simple_tag_v4", "mpe2.simple_tag_v3")


def module_name() -> str:
    """The importable name of the installed mpe2's simple_tag (``mpe2.simple_tag_v4`` from
    mpe2 1.2 on, ``mpe2.simple_tag_v3`` before)."""
    return simple_tag().__name__


def simple_tag() -> ModuleType:
    """The installed mpe2's simple_tag module (its ``parallel_env``, ``env``, ``raw_env``)."""
    for name in MODULES:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name not in (name, "mpe2"):
                raise
    raise ModuleNotFoundError(f"mpe2 has none of {', '.join(MODULES)}: pip install 'mpe2>=1.1'")
