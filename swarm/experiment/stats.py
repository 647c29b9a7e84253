"""The statistics of the report: means with 95% confidence intervals, and tests (scipy)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class MeanCI:
    mean: float
    low: float
    high: float
    n: int


def mean_ci(values: Sequence[float], level: float = 0.95) -> MeanCI:
    """Mean and Student-t confidence interval (the interval is the mean when n < 2)."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        return MeanCI(math.nan, math.nan, math.nan, 0)
    m = float(x.mean())
    if n < 2:
        return MeanCI(m, m, m, n)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return MeanCI(m, m - half, m + half, n)


@dataclass(frozen=True)
class Comparison:
    a: str
    b: str
    welch_t: float
    welch_p: float
    mannwhitney_u: float
    mannwhitney_p: float


def compare(name_a: str, a: Sequence[float], name_b: str, b: Sequence[float]) -> Comparison:
    """Welch's t-test and the Mann-Whitney U test of a against b (two-sided)."""
    if len(a) < 2 or len(b) < 2:
        return Comparison(name_a, name_b, math.nan, math.nan, math.nan, math.nan)
    with warnings.catch_warnings():
        # Trials with the same value (every trial's robots living to the end, say) make
        # scipy warn of precision loss on the user's terminal; the test stands as it is.
        warnings.filterwarnings("ignore", "Precision loss", RuntimeWarning)
        t = stats.ttest_ind(a, b, equal_var=False)
        u = stats.mannwhitneyu(a, b, alternative="two-sided")
    return Comparison(
        name_a, name_b, float(t.statistic), float(t.pvalue), float(u.statistic), float(u.pvalue)
    )


def first_lasting_lead(
    times: Sequence[float],
    a: Sequence[Sequence[float]],
    b: Sequence[Sequence[float]],
    alpha: float = 0.05,
) -> float | None:
    """The first time after which a stays significantly ahead of b (one-sided Welch test
    at every later time), or None. ``a[k]`` and ``b[k]`` are the trials' values at times[k]."""
    lead_from = None
    for k, t in enumerate(times):
        ahead = False
        if len(a[k]) >= 2 and len(b[k]) >= 2:
            with warnings.catch_warnings():  # at t = 0 every trial has the same values
                warnings.simplefilter("ignore", RuntimeWarning)
                res = stats.ttest_ind(a[k], b[k], equal_var=False, alternative="greater")
            ahead = bool(res.pvalue < alpha)
        if ahead and lead_from is None:
            lead_from = t
        elif not ahead:
            lead_from = None
    return lead_from
