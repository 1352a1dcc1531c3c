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


#: The sampler grids (the stall sweep varies the env of one sampler instead).
GRIDS = sorted(p for p in THESIS.glob("*.yaml") if p.stem != "arena-stall")


@pytest.mark.parametrize("path", GRIDS, ids=lambda p: p.stem)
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


def test_the_stall_sweep_is_the_full_grid_latest_with_one_env_change(tmp_path):
    """arena-stall.yaml is arena-full.yaml's sampler=latest runs (its baseline on the page)
    with the reward shaped or the starts random in training, the same seeds."""
    full = plan_sweep([f"sweep_dir={tmp_path / 'f'}"], THESIS / "arena-full.yaml")
    stall = plan_sweep([f"sweep_dir={tmp_path / 's'}"], THESIS / "arena-stall.yaml")
    base = {c.cfg.raw.seed: c.cfg.raw for c in full.cells if c.cfg.sampler.name == "latest"}
    assert len(stall.cells) == 6 and stall.settings.threads == full.settings.threads
    changed = set()
    for c in stall.cells:
        ref = base[c.cfg.raw.seed].model_dump()
        mine = c.cfg.raw.model_dump()
        assert {k: v for k, v in mine.items() if k not in ("env", "run_dir")} == {
            k: v for k, v in ref.items() if k not in ("env", "run_dir")
        }
        diff = {k: v for k, v in mine["env"].items() if ref["env"].get(k) != v}
        changed.add(tuple(sorted(diff.items())))
    assert changed == {(("shaping", 1.0),), (("randomize", True),)}
