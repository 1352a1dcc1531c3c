from __future__ import annotations

import importlib.metadata as md
import types

import pytest

from spwrap import hookimpl
from spwrap.builtin.samplers import Latest
from spwrap.errors import PluginError
from spwrap.plugins.registry import build_registry
from spwrap.plugins.sampler import SamplerSpec


def test_builtins_and_entry_point_packs(registry):
    assert {"latest", "uniform"} <= set(registry.samplers.names())
    assert {"ppo", "sac"} <= set(registry.backends.names())
    assert {"toy", "mpe_tag", "pettingzoo"} <= set(registry.env_packs.names())
    rows = {r["name"]: r for r in registry.as_json()["env_packs"]}
    assert rows["toy"]["package"] == "spwrap"
    assert rows["mpe_tag"]["package"] == "spwrap-mpe"
    assert rows["mpe_tag"]["version"] == md.version("spwrap-mpe")


def test_unknown_name_lists_names_nearest_first(registry):
    with pytest.raises(PluginError) as exc:
        registry.sampler("unifrom")
    msg = str(exc.value)
    assert "did you mean 'uniform'" in msg
    assert msg.index("uniform") < msg.index("latest")


def test_autoload_can_be_disabled(monkeypatch):
    monkeypatch.setenv("SPWRAP_DISABLE_PLUGIN_AUTOLOAD", "1")
    reg = build_registry()
    assert "mpe_tag" not in reg.env_packs
    assert "toy" in reg.env_packs


def test_extra_plugin_registers_through_the_same_hooks():
    plugin = types.SimpleNamespace(
        spwrap_register_samplers=hookimpl(lambda: [SamplerSpec("newest", Latest)])
    )
    reg = build_registry([plugin], autoload=False)
    assert "newest" in reg.samplers
    with pytest.raises(PluginError, match="registered twice"):
        build_registry(
            [
                types.SimpleNamespace(
                    spwrap_register_samplers=hookimpl(lambda: [SamplerSpec("uniform", Latest)])
                )
            ],
            autoload=False,
        )


def test_misspelt_hook_fails_loudly():
    plugin = types.SimpleNamespace(spwrap_register_sampler=hookimpl(lambda: []))
    with pytest.raises(PluginError, match="unknown hook"):
        build_registry([plugin], autoload=False)


class _BrokenDist:
    metadata = {"Name": "spwrap-broken"}
    version = "9.9"


def test_broken_plugin_names_its_distribution(monkeypatch):
    ep = md.EntryPoint("broken", "spwrap_no_such_module.plugin", "spwrap")
    monkeypatch.setattr(md.EntryPoint, "dist", property(lambda self: _BrokenDist()))
    real = md.entry_points
    monkeypatch.setattr(
        md, "entry_points", lambda group=None: [ep] if group == "spwrap" else real(group=group)
    )
    with pytest.raises(PluginError) as exc:
        build_registry()
    assert "spwrap-broken 9.9" in str(exc.value) and "broken" in str(exc.value)


def test_builtin_samplers_register_as_a_plugin_of_the_builtin_package():
    import spwrap.builtin.samplers as catalog
    import spwrap.plugins.sampler as contract

    reg = build_registry(autoload=False)
    assert reg.pm.get_plugin("spwrap.builtin.samplers") is catalog
    assert not hasattr(contract, "spwrap_register_samplers")  # the contract registers nothing
    names = [s.name for s in catalog.spwrap_register_samplers()]
    assert reg.samplers.names() == sorted(names)
    assert {e.package for e in reg.samplers.entries()} == {"spwrap"}
