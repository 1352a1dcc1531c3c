"""Thread pools of the numeric libraries while a learner trains.

torch's OpenMP pool and numpy's BLAS pool (OpenBLAS) both spin while they wait for work.
In one process on few cores they spin against each other: a frozen opponent's numpy
matmuls beside a torch learner ran 9x slower at 128 env copies on 2 cores
(``bench/bench_train.py``: 10k instead of 128k timesteps/s). The opponents' matrices are
small (a batch of observations times a 64- or 256-wide layer), where one BLAS thread is as
fast as several, so wherever spwrap trains, numpy's BLAS keeps one thread: the trainer's
loop, a phase on a worker, and a user's ``model.learn`` with a
:class:`~spwrap.wrapper.SelfPlayWrapper` callback. torch keeps the threads it is given.

The limit is set with ``threadpoolctl`` (the library scikit-learn uses for the same reason),
which changes the loaded BLAS library's own setting; ``OPENBLAS_NUM_THREADS`` only acts on
a process that has not imported numpy yet.
"""

from __future__ import annotations

import numpy  # noqa: F401 - loads the BLAS library that the limit acts on
from threadpoolctl import threadpool_limits

#: numpy's BLAS threads while spwrap trains.
BLAS_THREADS = 1


def one_blas_thread() -> threadpool_limits:
    """Limit numpy's BLAS to :data:`BLAS_THREADS` until the returned object's
    ``restore_original_limits()`` (or the end of its ``with`` block)."""
    return threadpool_limits(limits=BLAS_THREADS, user_api="blas")
