"""The experiment plan of the thesis (examples/thesis/*.yaml) plans as valid sweeps."""

from __future__ import annotations

from pathlib import Path

import pytest

from spwrap.sweep.plan import plan_sweep

THESIS = Path(__file__).resolve().parents[2] / "examples" / "thesis"
SAMPLERS = {
    "latest",
    "uniform",
    "delta_uniform",
    "cyclic",
    "reverse_cyclic",
    "gauss",
    "pfsp",
    "competitive",
    "ensemble",
    "population",
}


@pytest.mark.parametrize("path", sorted(THESIS.glob("*.yaml")), ids=lambda p: p.stem)
def test_thesis_sweep_file_plans_every_sampler_and_three_seeds(path, tmp_path):
    plan = plan_sweep([f"sweep_dir={tmp_path / 's'}"], path)
    assert len(plan.cells) == 30
    assert len({c.name for c in plan.cells}) == 30
    pairs = [(c.cfg.sampler.name, c.cfg.raw.seed) for c in plan.cells]
    assert sorted(pairs) == sorted((s, seed) for s in SAMPLERS for seed in (0, 1, 2))
    assert plan.settings.threads == 1


def test_the_plan_has_both_scales_for_arena_and_mpe_tag():
    stems = {p.stem for p in THESIS.glob("*.yaml")}
    assert {"arena-small", "arena-full", "mpe_tag-small", "mpe_tag-full"} <= stems
