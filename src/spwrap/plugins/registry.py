"""A small typed registry over pluggy.

Core code never calls ``pm.hook.*``: it asks the registry for ``registry.sampler("uniform")``.
Plugins load when the registry is built, not on ``import spwrap``: first the built-in
modules, then the ``spwrap`` entry point group (skipped when
``SPWRAP_DISABLE_PLUGIN_AUTOLOAD=1``), then ``check_pending()`` so that a misspelt hook
fails loudly.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import os
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import pluggy

from spwrap.errors import PluginError, unknown_name_message
from spwrap.plugins import hookspecs

if TYPE_CHECKING:
    from spwrap.plugins.backend import BackendSpec
    from spwrap.plugins.envpack import EnvPack
    from spwrap.plugins.sampler import SamplerSpec

#: Modules of spwrap itself that register through the hooks, like datasette's DEFAULT_PLUGINS.
DEFAULT_PLUGINS: tuple[str, ...] = (
    "spwrap.builtin.samplers",
    "spwrap.builtin.sb3.register",
    "spwrap.builtin.toy",
)
ENTRY_POINT_GROUP = "spwrap"
DISABLE_ENV = "SPWRAP_DISABLE_PLUGIN_AUTOLOAD"

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered item and where it came from."""

    name: str
    kind: str
    item: T
    package: str
    version: str


class Catalog(Generic[T]):
    """The registered items of one kind, looked up by name."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry[T]] = {}

    def add(self, entry: Entry[T]) -> None:
        if entry.name in self._entries:
            other = self._entries[entry.name]
            raise PluginError(
                f"{self.kind} {entry.name!r} is registered twice: by {other.package} "
                f"and by {entry.package}"
            )
        self._entries[entry.name] = entry

    def replace(self, name: str, item: T) -> None:
        """Put ``item`` in place of the registered ``name`` (same origin)."""
        old = self._entries[name]
        self._entries[name] = Entry(old.name, old.kind, item, old.package, old.version)

    def get(self, name: str) -> T:
        try:
            return self._entries[name].item
        except KeyError:
            raise PluginError(unknown_name_message(self.kind, name, self._entries)) from None

    def names(self) -> list[str]:
        return sorted(self._entries)

    def entries(self) -> list[Entry[T]]:
        return [self._entries[n] for n in self.names()]

    def __contains__(self, name: object) -> bool:
        return name in self._entries


class SamplerTable:
    """The sampler specs of one registry by name, as the lookup its specs are bound to.

    Plain data (no plugin manager), so a bound spec pickles and copies with the table it
    finds its base samplers in.
    """

    def __init__(self) -> None:
        self.specs: dict[str, SamplerSpec] = {}

    def __call__(self, name: str) -> SamplerSpec:
        try:
            return self.specs[name]
        except KeyError:
            raise PluginError(unknown_name_message("sampler", name, self.specs)) from None


class Registry:
    """Every sampler, backend and env pack that the loaded plugins register."""

    def __init__(self, pm: pluggy.PluginManager, sources: dict[str, tuple[str, str]]) -> None:
        self.pm = pm
        self.samplers: Catalog[SamplerSpec] = Catalog("sampler")
        self.backends: Catalog[BackendSpec] = Catalog("backend")
        self.env_packs: Catalog[EnvPack] = Catalog("env pack")
        hooks = (
            (self.samplers, "spwrap_register_samplers"),
            (self.backends, "spwrap_register_backends"),
            (self.env_packs, "spwrap_register_env_packs"),
        )
        for catalog, hook_name in hooks:
            caller = getattr(pm.hook, hook_name)
            for impl in caller.get_hookimpls():
                package, version = sources.get(impl.plugin_name, ("?", "?"))
                for item in impl.function() or []:
                    catalog.add(Entry(item.name, catalog.kind, item, package, version))
        # A sampler over a base sampler finds its base here, in this registry: never in
        # another one (a plugin's sampler as ``sampler.base`` validates and builds alike).
        lookup = SamplerTable()
        for entry in self.samplers.entries():
            lookup.specs[entry.name] = entry.item.bound(lookup)
            self.samplers.replace(entry.name, lookup.specs[entry.name])

    def sampler(self, name: str) -> SamplerSpec:
        return self.samplers.get(name)

    def backend(self, name: str) -> BackendSpec:
        return self.backends.get(name)

    def env_pack(self, name: str) -> EnvPack:
        return self.env_packs.get(name)

    def table(self) -> list[Entry[Any]]:
        """All entries, samplers first, then backends, then env packs."""
        return self.samplers.entries() + self.backends.entries() + self.env_packs.entries()

    def as_json(self) -> dict[str, list[dict[str, str]]]:
        def rows(cat: Catalog[Any]) -> list[dict[str, str]]:
            return [
                {"name": e.name, "package": e.package, "version": e.version} for e in cat.entries()
            ]

        return {
            "samplers": rows(self.samplers),
            "backends": rows(self.backends),
            "env_packs": rows(self.env_packs),
        }


def _spwrap_version() -> str:
    try:
        return md.version("spwrap")
    except md.PackageNotFoundError:  # running from a source tree
        return "0+unknown"


def build_registry(
    extra_plugins: list[ModuleType | object] | None = None, autoload: bool | None = None
) -> Registry:
    """Load the built-in plugins, then the ``spwrap`` entry points, and return the registry.

    Args:
        extra_plugins: objects or modules with hook implementations to register as well
            (for tests and for library users with a plugin in their own script).
        autoload: load entry points; defaults to true unless ``SPWRAP_DISABLE_PLUGIN_AUTOLOAD``
            is set to a non-empty value other than ``0``.
    """
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    sources: dict[str, tuple[str, str]] = {}
    version = _spwrap_version()
    for modname in DEFAULT_PLUGINS:
        module = importlib.import_module(modname)
        pm.register(module, name=modname)
        sources[modname] = ("spwrap", version)
    if autoload is None:
        autoload = os.environ.get(DISABLE_ENV, "") in ("", "0")
    if autoload:
        for ep in md.entry_points(group=ENTRY_POINT_GROUP):
            dist = ep.dist
            package = dist.metadata["Name"] if dist is not None else ep.value
            dist_version = dist.version if dist is not None else "?"
            if pm.get_plugin(ep.name) is not None or pm.is_blocked(ep.name):
                continue
            try:
                plugin = ep.load()
            except Exception as exc:  # any failure of third-party code
                raise PluginError(
                    f"plugin {ep.name!r} of package {package} {dist_version} failed to load: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc
            pm.register(plugin, name=ep.name)
            sources[ep.name] = (package, dist_version)
    for i, plugin in enumerate(extra_plugins or []):
        name = getattr(plugin, "__name__", None) or f"extra-{i}"
        pm.register(plugin, name=name)
        sources[name] = ("<local>", "")
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        owner = sources.get(getattr(exc, "plugin_name", ""), ("?", "?"))[0]
        raise PluginError(f"plugin of package {owner} has an unknown hook: {exc}") from exc
    try:
        return Registry(pm, sources)
    except PluginError:
        raise
    except Exception as exc:
        raise PluginError(f"a plugin's register hook failed: {type(exc).__name__}: {exc}") from exc


_default: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, built on first use."""
    global _default
    if _default is None:
        _default = build_registry()
    return _default
