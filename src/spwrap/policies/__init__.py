"""Policies and what is made of them: a frozen version acting in numpy (:mod:`.frozen`,
re-exported here), a learner's opponent pool drawing versions with its samplers
(:mod:`.pool`), the outcomes it counts (:mod:`.outcomes`), normalisation travelling inside a
version (:mod:`.normalize`, :mod:`.running_stats`), any SB3 model frozen into a version
(:mod:`.freeze`) and a version as an ONNX model (:mod:`.export`)."""

from __future__ import annotations

from spwrap.policies.frozen import (
    ARCH_FORMAT,
    ARCH_KEY,
    DISTS,
    EnsembleOpponent,
    FrozenPolicy,
    RandomOpponent,
    arch_metadata,
    make_arch,
)

__all__ = [
    "ARCH_FORMAT",
    "ARCH_KEY",
    "DISTS",
    "EnsembleOpponent",
    "FrozenPolicy",
    "RandomOpponent",
    "arch_metadata",
    "make_arch",
]
