"""A test kit for plugin authors, as PettingZoo ships ``pettingzoo.test``.

Run your env pack, its scripted bots, sampler or backend through the same checks spwrap runs on its own::

    from spwrap.testing import check_backend, check_batched_core, check_env_pack, check_sampler
    from spwrap.testing import check_scripted_bots

    def test_my_pack():
        check_env_pack(MyPack())

    def test_my_bots():  # a pack with scripted_opponents
        check_scripted_bots(MyPack())

    def test_my_batched_core():  # a pack with make_batched_env
        check_batched_core(MyPack())

    def test_my_backend():
        check_backend(MY_BACKEND_SPEC, {"n_steps": 16})

The checks live in ``envpacks`` (:func:`check_env_pack`, :func:`check_batched_core`),
``scripted`` (:func:`check_scripted_bots`), ``samplers`` (:func:`check_sampler`,
:func:`synthetic_versions`) and ``backends`` (:func:`check_backend`, and
:func:`version_hashes` to compare two runs bit for bit); import them from here.
"""

from __future__ import annotations

from spwrap.testing.backends import check_backend, version_hashes
from spwrap.testing.envpacks import check_batched_core, check_batched_env, check_env_pack
from spwrap.testing.samplers import check_sampler, synthetic_versions
from spwrap.testing.scripted import check_scripted_bots

__all__ = [  # noqa: RUF022 - the reference page shows them in this order (members_order)
    "check_env_pack",
    "check_batched_core",
    "check_batched_env",
    "check_scripted_bots",
    "synthetic_versions",
    "check_sampler",
    "check_backend",
    "version_hashes",
]
