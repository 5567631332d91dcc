"""Statistics over seeds shared by the reproduction scripts: mean, SD and a percentile-bootstrap interval.

``benchmarks/reproduce_point_goal.py`` and ``benchmarks/reproduce_building.py`` import :class:`Summary`,
:func:`bootstrap_mean_ci` and :func:`summarize` from here (pure numpy functions; a fixed RNG seed gives the
same interval on every call).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

N_BOOTSTRAP, BOOTSTRAP_SEED, CONFIDENCE = 10_000, 0, 0.95
"""Resamples, RNG seed and coverage of the bootstrap intervals."""


@dataclass(frozen=True)
class Summary:
    """Mean, sample SD and percentile-bootstrap interval of the mean over the finite values of ``n`` seeds."""

    n: int
    mean: float
    sd: float
    lo: float
    hi: float

    def format(self) -> str:
        """``mean +- SD [lo, hi]`` (``n/a`` where there is no finite value; SD ``n/a`` with one value)."""
        if self.n == 0:
            return "n/a"
        sd = f"{self.sd:.2f}" if math.isfinite(self.sd) else "n/a"
        return f"{self.mean:.2f} +- {sd} [{self.lo:.2f}, {self.hi:.2f}]"


def bootstrap_mean_ci(values: Sequence[float] | np.ndarray, n_resamples: int = N_BOOTSTRAP,
                      confidence: float = CONFIDENCE, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean: the ``(1 -+ confidence) / 2`` quantiles of the means of
    ``n_resamples`` resamples (with replacement, all drawn at once: ``n_resamples x N`` indices).

    :param values: ``N`` finite values, ``N >= 1``
    :param n_resamples: resamples, ``>= 1``
    :param confidence: the interval's coverage, in ``(0, 1)``
    :param seed: seed of the resampling RNG (a fixed seed gives the same interval on every call)
    :return: ``(lo, hi)``
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D sequence, got shape {v.shape}; pass one value per seed.")
    if not np.isfinite(v).all():
        raise ValueError(f"values must be finite, got {v.tolist()}; drop the NaN / inf values first (see summarize).")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 1:
        raise ValueError(f"n_resamples must be an int >= 1, got {n_resamples!r}; pass e.g. 10_000.")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}; pass e.g. 0.95.")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(n_resamples, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0])
    return float(lo), float(hi)


def summarize(values: Sequence[float] | np.ndarray, n_resamples: int = N_BOOTSTRAP, confidence: float = CONFIDENCE,
              seed: int = BOOTSTRAP_SEED) -> Summary:
    """The :class:`Summary` of the finite ``values`` (one per seed; NaN, e.g. no finished episode, is dropped).

    :param values: ``N`` values
    :param n_resamples: bootstrap resamples
    :param confidence: the interval's coverage
    :param seed: seed of the resampling RNG
    """
    v = np.asarray(values, dtype=float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Summary(0, math.nan, math.nan, math.nan, math.nan)
    lo, hi = bootstrap_mean_ci(v, n_resamples, confidence, seed)
    sd = float(v.std(ddof=1)) if v.size > 1 else math.nan
    return Summary(int(v.size), float(v.mean()), sd, lo, hi)


__all__ = ["BOOTSTRAP_SEED", "CONFIDENCE", "N_BOOTSTRAP", "Summary", "bootstrap_mean_ci", "summarize"]
