"""Running mean and variance of a stream of arrays, and their arrays read back checked.

:class:`RunningMeanStd` is Stable-Baselines3's ``RunningMeanStd`` in numpy (float64, the
parallel-variance update of ``stable_baselines3.common.running_mean_std``; initial count
``1e-4``), with :meth:`~RunningMeanStd.to_arrays` / :meth:`~RunningMeanStd.from_arrays` for a
safetensors file. :func:`batch_moments` is a batch's mean and variance, as numpy's, computed
faster; :func:`read_tensor` reads one float64 array back from a version's or checkpoint's
tensors and raises :class:`~spwrap.errors.ArchiveError` on a missing or malformed one. The
normalisers built on them are in :mod:`spwrap.policies.normalize`.

Example:
    >>> rms = RunningMeanStd((2,))
    >>> rms.update(np.array([[0.0, 1.0], [2.0, 3.0]]))
    >>> rms.mean.round(3).tolist(), round(rms.count, 4)
    ([1.0, 2.0], 2.0001)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from spwrap.errors import ArchiveError

#: initial count of a ``RunningMeanStd`` (its ``epsilon`` argument in SB3)
COUNT_EPSILON = 1e-4


class RunningMeanStd:
    """Running mean and variance of a stream of arrays, as SB3's ``RunningMeanStd``.

    Args:
        shape: the shape of one element of the stream (``()`` for scalars).
        epsilon: the initial count, which keeps the first update from dividing by zero.

    Attributes:
        mean, var: float64 arrays of ``shape``. count: how many elements were seen
            (plus ``epsilon``).
    """

    def __init__(self, shape: tuple[int, ...] = (), epsilon: float = COUNT_EPSILON) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = float(epsilon)

    def update(self, arr: np.ndarray) -> None:
        """Add a batch: the rows of ``arr`` (axis 0), each of ``shape``."""
        arr = np.asarray(arr)
        self.update_from_moments(*batch_moments(arr), arr.shape[0])

    def update_from_moments(
        self, batch_mean: np.ndarray, batch_var: np.ndarray, batch_count: float
    ) -> None:
        """Combine with a batch's mean, variance and count (Chan et al.'s parallel update).

        The expression is SB3's, operation for operation. For scalar statistics (the return
        of reward normalisation) it runs on Python floats: the same IEEE double arithmetic,
        without numpy's per-call overhead.
        """
        if self.mean.ndim == 0:
            self._update_scalar(float(batch_mean), float(batch_var), batch_count)
            return
        delta = batch_mean - self.mean
        tot_count = self.count + batch_count
        new_mean = self.mean + delta * batch_count / tot_count
        m_a = self.var * self.count
        m_b = batch_var * batch_count
        m_2 = m_a + m_b + np.square(delta) * self.count * batch_count / (self.count + batch_count)
        self.mean = new_mean
        self.var = m_2 / (self.count + batch_count)
        self.count = batch_count + self.count

    def _update_scalar(self, batch_mean: float, batch_var: float, batch_count: float) -> None:
        mean, var, count = float(self.mean), float(self.var), self.count
        delta = batch_mean - mean
        tot_count = count + batch_count
        new_mean = mean + delta * batch_count / tot_count
        m_2 = (
            var * count
            + batch_var * batch_count
            + delta * delta * count * batch_count / (count + batch_count)
        )
        self.mean = np.asarray(new_mean, np.float64)
        self.var = np.asarray(m_2 / (count + batch_count), np.float64)
        self.count = batch_count + count

    def copy(self) -> RunningMeanStd:
        """An independent copy (arrays copied)."""
        new = RunningMeanStd(self.mean.shape)
        new.mean, new.var, new.count = self.mean.copy(), self.var.copy(), float(self.count)
        return new

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """``{prefix.mean, prefix.var, prefix.count}`` as float64 arrays (count is 0-d)."""
        return {
            f"{prefix}.mean": np.array(self.mean, np.float64),
            f"{prefix}.var": np.array(self.var, np.float64),
            f"{prefix}.count": np.array(self.count, np.float64),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], prefix: str) -> RunningMeanStd:
        """Read back what :meth:`to_arrays` wrote.

        Raises:
            ArchiveError: a tensor is missing, has the wrong shape, or is not finite.
        """
        mean = read_tensor(arrays, f"{prefix}.mean")
        var = read_tensor(arrays, f"{prefix}.var", mean.shape)
        count = read_tensor(arrays, f"{prefix}.count", ())
        if (var < 0).any() or count <= 0:
            raise ArchiveError(f"tensor {prefix}.var or {prefix}.count is negative")
        rms = cls(mean.shape)
        rms.mean, rms.var, rms.count = mean, var, float(count)
        return rms

    @classmethod
    def from_sb3(cls, rms: Any) -> RunningMeanStd:
        """A copy of an SB3 ``RunningMeanStd`` (anything with ``mean``, ``var``, ``count``)."""
        new = cls(np.shape(rms.mean))
        new.mean = np.array(rms.mean, np.float64)
        new.var = np.array(rms.var, np.float64)
        new.count = float(rms.count)
        return new


def batch_moments(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(np.mean(arr, axis=0), np.var(arr, axis=0))``, the same values and dtypes, with
    the mean computed once (numpy's ``var`` computes it again): half the time on the small
    batches of a rollout step. tests/test_normalize.py checks it against numpy."""
    n = arr.shape[0]
    mean = np.add.reduce(arr, axis=0, keepdims=True) / n
    dev = arr - mean
    np.multiply(dev, dev, out=dev)
    return mean[0], np.add.reduce(dev, axis=0) / n


def read_tensor(
    arrays: Mapping[str, np.ndarray], key: str, shape: tuple[int, ...] | None = None
) -> np.ndarray:
    """``arrays[key]`` as a float64 copy, checked: there, numeric, finite and of ``shape``
    when given (a scalar may come as a 1-element 1-d array)."""
    try:
        value = np.array(arrays[key], dtype=np.float64, copy=True)
    except KeyError:
        raise ArchiveError(f"normalisation statistics lack tensor {key!r}") from None
    except (TypeError, ValueError):
        raise ArchiveError(f"tensor {key!r} is not numeric") from None
    if shape == () and value.shape == (1,):  # a scalar as a writer of 1-d arrays keeps it
        value = value.reshape(())
    if shape is not None and value.shape != shape:
        raise ArchiveError(f"tensor {key!r} has shape {value.shape}, expected {shape}")
    if not np.isfinite(value).all():
        raise ArchiveError(f"tensor {key!r} holds NaN or infinite values")
    return value
