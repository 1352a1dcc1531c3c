"""The recent_weighted sampler: spwrap's check, its distribution, its parameters."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from spwrap.testing import check_sampler, synthetic_versions
from spwrap_capture.sampler import SPEC, RecentWeighted, recent_weights


@pytest.mark.parametrize("params", [None, {"power": 0.0}, {"power": 3.0, "latest_ratio": 0.2}])
def test_sampler_passes_the_spwrap_check(params):
    check_sampler(SPEC, params=params)


def frequencies(sampler: RecentWeighted, n: int, picks: int = 20_000) -> np.ndarray:
    versions = synthetic_versions(n)
    rng = np.random.default_rng(0)
    counts = np.zeros(n)
    for _ in range(picks):
        counts[sampler.pick(versions, rng)[0].idx] += 1
    return counts / picks


def test_probability_grows_linearly_with_the_version_index():
    np.testing.assert_allclose(frequencies(SPEC.make(), 4), [0.1, 0.2, 0.3, 0.4], atol=0.015)
    np.testing.assert_allclose(frequencies(SPEC.make({"power": 0}), 4), [0.25] * 4, atol=0.015)
    np.testing.assert_allclose(recent_weights([0, 1, 2], power=2.0), np.array([1, 4, 9]) / 14)


def test_versions_of_one_index_weigh_the_same_across_populations():
    versions = synthetic_versions(3, populations=2)  # idx 0, 0, 1, 1, 2, 2
    w = recent_weights([v.idx for v in versions], power=1.0)
    np.testing.assert_allclose(w, np.array([1, 1, 2, 2, 3, 3]) / 12)


def test_its_parameters_are_validated():
    assert SPEC.make({"power": 2}).params.power == 2.0
    with pytest.raises(ValidationError):
        SPEC.make({"power": -1})
    with pytest.raises(ValidationError):
        SPEC.make({"powr": 2})  # unknown keys are errors, as everywhere in spwrap
