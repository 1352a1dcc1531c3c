"""numpy's BLAS keeps one thread wherever spwrap trains (spwrap.threads), and gets back the
threads it had afterwards."""

from __future__ import annotations

from functools import partial

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from threadpoolctl import threadpool_info, threadpool_limits

from spwrap import SelfPlayWrapper, api
from spwrap.executors import make_executor
from spwrap.training.trainer import Trainer
from spwrap_mpe.simple_tag import simple_tag

SIMPLE_TAG = simple_tag()  # mpe2 1.2: simple_tag_v4, before: simple_tag_v3


def blas_threads() -> set[int]:
    return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


class Seen(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.threads: set[int] = set()

    def _on_step(self) -> bool:
        self.threads |= blas_threads()
        return True


def test_the_trainer_trains_with_one_blas_thread_and_restores_it(tmp_path, monkeypatch):
    seen: list[set[int]] = []
    phases = Trainer._run_phases

    def spy(self):
        seen.append(blas_threads())
        return phases(self)

    monkeypatch.setattr(Trainer, "_run_phases", spy)
    with threadpool_limits(limits=2, user_api="blas"):
        api.run(["env=toy", "rounds=1", "steps_per_round=64", f"run_dir={tmp_path / 'r'}"])
        assert seen == [{1}]
        assert blas_threads() == {2}


def test_a_wrapper_callback_trains_with_one_blas_thread_and_restores_it(tmp_path):
    env_fn = partial(
        SIMPLE_TAG.parallel_env, num_obstacles=0, max_cycles=25, continuous_actions=True
    )
    with (
        threadpool_limits(limits=2, user_api="blas"),
        SelfPlayWrapper(
            env_fn, {"predator": "adversary_*", "prey": "agent_*"}, run_dir=tmp_path / "w", n_envs=2
        ) as sp,
    ):
        before = th.get_num_threads()
        th.set_num_threads(1)
        try:
            model = PPO(
                "MlpPolicy", sp.vec_env("predator"), n_steps=32, batch_size=32, n_epochs=1, seed=0
            )
            sp.add_version("prey", PPO("MlpPolicy", sp.vec_env("prey"), n_steps=32, seed=0))
            seen = Seen()
            model.learn(64, callback=[sp.callback("predator"), seen])
        finally:
            th.set_num_threads(before)
        assert seen.threads == {1}
        assert blas_threads() == {2}


def _worker_blas(_: int) -> set[int]:
    return blas_threads()


def test_a_worker_process_has_one_blas_thread():
    with make_executor("local", 1, threads=2) as ex:
        assert [r for _, r in ex.map(_worker_blas, [0])] == [{1}]
