"""The sampler check: picks from the archive, seeded, a state that round-trips; and
:func:`synthetic_versions`, fake version metadata for a sampler's own tests."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from spwrap.plugins.sampler import SamplerSpec
from spwrap.storage.store import VersionInfo


def synthetic_versions(n: int, team: str = "prey", populations: int = 1) -> list[VersionInfo]:
    """``n`` rounds of fake version metadata per population, oldest first (for sampler tests)."""
    out = []
    for r in range(n):
        for p in range(populations):
            out.append(
                VersionInfo(
                    id=f"{team}-p{p}-v{r:04d}",
                    team=team,
                    population=p,
                    idx=r,
                    round=r - 1,
                    timesteps=r * 100,
                    sha256="0" * 64,
                    path=f"archive/{team}/{team}-p{p}-v{r:04d}.safetensors",
                    created_at="",
                    metrics={},
                )
            )
    return out


def check_sampler(
    spec: SamplerSpec,
    sizes: Sequence[int] = (1, 2, 10),
    picks: int = 200,
    params: dict[str, Any] | None = None,
) -> None:
    """Check a sampler: picks come from the archive, its state round-trips, it is seeded."""
    for n in sizes:
        versions = synthetic_versions(n)
        ids = {v.id for v in versions}
        a, b = spec.make(params), spec.make(params)
        ra, rb = np.random.default_rng(0), np.random.default_rng(0)
        for _ in range(picks):
            pa, pb = a.pick(versions, ra), b.pick(versions, rb)
            assert pa and all(v.id in ids for v in pa), f"{spec.name} picked outside the archive"
            assert [v.id for v in pa] == [v.id for v in pb], f"{spec.name} is not seeded"
        c = spec.make(params)
        c.load_state_dict(a.state_dict())
        assert c.state_dict() == a.state_dict(), f"{spec.name}: state does not round-trip"
