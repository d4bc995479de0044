"""Aggregates over seeds with 95 % bootstrap confidence intervals (rliable-style: the
interquartile mean once there are enough seeds, the mean below that)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

IQM_MIN_SEEDS = 4
"""From this many seeds on the point estimate is the interquartile mean (25 % trimmed)."""
CONFIDENCE = 0.95
RESAMPLES = 2000


@dataclass
class Estimate:
    """A point estimate with its confidence interval (None with a single seed)."""

    point: np.ndarray
    low: np.ndarray | None
    high: np.ndarray | None
    seeds: int
    statistic: str
    """'mean' or 'IQM'."""


def iqm(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % along `axis`."""
    return stats.trim_mean(values, 0.25, axis=axis)


def aggregate(values: np.ndarray, seed: int = 0) -> Estimate:
    """Estimate over seeds (axis 0) of `values`, shape (seeds, ...), with a percentile
    bootstrap CI; IQM from IQM_MIN_SEEDS seeds on, else the mean."""
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    if n == 0:
        raise ValueError("aggregate needs at least one seed")
    use_iqm = n >= IQM_MIN_SEEDS
    statistic = iqm if use_iqm else np.mean
    point = np.asarray(statistic(values, axis=0))
    name = "IQM" if use_iqm else "mean"
    if n == 1:
        return Estimate(point, None, None, n, name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant data (all 0 or all 1) is a valid answer here
        result = stats.bootstrap(
            (values,),
            statistic,
            axis=0,
            vectorized=True,
            n_resamples=RESAMPLES,
            confidence_level=CONFIDENCE,
            method="percentile",
            rng=np.random.default_rng(seed),
        )
    low = np.nan_to_num(result.confidence_interval.low, nan=point)
    high = np.nan_to_num(result.confidence_interval.high, nan=point)
    return Estimate(point, np.asarray(low), np.asarray(high), n, name)
