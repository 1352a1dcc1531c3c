"""A run trained from its config, or resumed from its directory, in this process: what
``spwrap run`` and ``spwrap resume`` do under :mod:`spwrap.api`, and what each task of a sweep
(:func:`spwrap.sweep.driver.train_run`) does on its worker.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from spwrap.config.schema import RESUMABLE_KEYS, ResolvedConfig
from spwrap.config.tree import parse_overrides
from spwrap.errors import ConfigError, RunStateError
from spwrap.plugins.registry import Registry

if TYPE_CHECKING:  # the trainer imports torch: load it only when training starts
    from spwrap.training.trainer import Reporter


def train(cfg: ResolvedConfig, reporter: Reporter | None = None) -> dict[str, Any]:
    """Start the run of ``cfg`` and train it to the end; return its summary."""
    from spwrap.training.trainer import Trainer

    return Trainer(cfg, reporter=reporter).run()


def load_run_config(
    run_dir: str | Path, overrides: Sequence[str] = (), registry: Registry | None = None
) -> ResolvedConfig:
    """``RUN/config.yaml`` resolved, with the ``overrides`` a resume may make
    (:data:`~spwrap.config.schema.RESUMABLE_KEYS`)."""
    from spwrap.storage.run_reader import open_run_config

    extra = parse_overrides(overrides)
    bad = [k for k in extra if k not in RESUMABLE_KEYS]
    if bad:
        raise ConfigError(f"resume can only change {', '.join(RESUMABLE_KEYS)}; got {bad[0]}")
    return open_run_config(Path(run_dir), registry, extra, need_db=False)


def resume(
    run_dir: str | Path,
    overrides: Sequence[str] = (),
    reporter: Reporter | None = None,
    registry: Registry | None = None,
) -> dict[str, Any]:
    """Train the run in ``run_dir`` on from its last committed phase (what
    :func:`spwrap.api.resume` does); a run a wrapper made is refused."""
    cfg = load_run_config(run_dir, overrides, registry)
    refuse_wrapper_run(Path(run_dir))
    from spwrap.training.trainer import Trainer

    return Trainer(cfg, reporter=reporter, resume=True).run()


def refuse_wrapper_run(run_dir: Path) -> None:
    """A run a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper` made has no trainer phases: resume
    would start it over and drop its versions."""
    from spwrap.storage.wrapper_run import ORIGIN, made_by

    if not (run_dir / "run.db").is_file():
        return  # the trainer says what is wrong
    if made_by(run_dir) == ORIGIN:
        raise RunStateError(
            f"{run_dir} was made by SelfPlayWrapper in a training loop of its own: continue "
            f"it with SelfPlayWrapper.open({str(run_dir)!r}), not spwrap resume"
        )
