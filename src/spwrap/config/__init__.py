"""A run's config: the schema and its resolution (:mod:`.schema`, re-exported here), the
config as a plain tree (:mod:`.tree`: ``key=value`` overrides, files, merging) and a
section checked against its model (:mod:`.validation`)."""

from __future__ import annotations

from spwrap.config.schema import (
    MAX_COUNT,
    MAX_SEED,
    RESUMABLE_KEYS,
    P,
    PluginChoice,
    RayConfig,
    ResolvedConfig,
    RunConfig,
    TeamConfig,
    load_config,
    resolve,
    run_identity,
    split_section,
)

__all__ = [
    "MAX_COUNT",
    "MAX_SEED",
    "RESUMABLE_KEYS",
    "P",
    "PluginChoice",
    "RayConfig",
    "ResolvedConfig",
    "RunConfig",
    "TeamConfig",
    "load_config",
    "resolve",
    "run_identity",
    "split_section",
]
