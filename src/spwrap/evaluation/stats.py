"""Statistics over seeds: the mean of a few values and its Student-t confidence interval.

:func:`mean_ci` gives a :class:`MeanCI`: ``mean +- t((1 + level) / 2, n - 1) * sd / sqrt(n)``
(``sd`` the sample standard deviation); with one value (n = 1) the interval is undefined and
shown as such. The grouped crosstest of a sweep (:mod:`.grouped`), the sweep's report
(:mod:`.report.sweep`) and its results page (:mod:`.results.page`) summarise seeds with it.

Example:
    >>> s = mean_ci([0.1, 0.3, 0.2])
    >>> s.text()
    '+0.200 +- 0.248'
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["MeanCI", "mean_ci"]


@dataclass(frozen=True)
class MeanCI:
    """The mean of ``n`` values and its Student-t confidence interval.

    ``sd`` is the sample standard deviation (ddof = 1) and ``half_width`` is
    ``t((1 + level) / 2, n - 1) * sd / sqrt(n)``; both are None when n = 1 (undefined).
    """

    n: int
    mean: float
    sd: float | None
    half_width: float | None
    level: float = 0.95

    @property
    def interval(self) -> tuple[float, float] | None:
        if self.half_width is None:
            return None
        return (self.mean - self.half_width, self.mean + self.half_width)

    def as_dict(self) -> dict[str, Any]:
        lo, hi = self.interval or (None, None)
        return {
            "n": self.n,
            "mean": self.mean,
            "sd": self.sd,
            "half_width": self.half_width,
            "low": lo,
            "high": hi,
            "level": self.level,
        }

    def text(self, fmt: str = "+.3f") -> str:
        """``+0.125 +- 0.310`` or ``+0.125 (n=1: no CI)``."""
        if self.half_width is None:
            return f"{self.mean:{fmt}} (n=1: no CI)"
        return f"{self.mean:{fmt}} +- {self.half_width:.3f}"

    def interval_text(self) -> str:
        iv = self.interval
        return "undefined (n=1)" if iv is None else f"[{iv[0]:+.3f}, {iv[1]:+.3f}]"


def mean_ci(values: Sequence[float] | np.ndarray, level: float = 0.95) -> MeanCI:
    """Mean and Student-t confidence interval of ``values`` (at least one).

    Example:
        >>> round(mean_ci([0.1, 0.3, 0.2]).half_width, 4)  # 4.303 * 0.1 / sqrt(3)
        0.2484
        >>> mean_ci([0.5]).interval is None
        True
    """
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("mean_ci needs at least one value")
    n, mean = int(x.size), float(x.mean())
    if n == 1:
        return MeanCI(1, mean, None, None, level)
    sd = float(x.std(ddof=1))
    t = float(stats.t.ppf((1 + level) / 2, n - 1))
    return MeanCI(n, mean, sd, t * sd / math.sqrt(n), level)
