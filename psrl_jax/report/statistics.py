"""The report's statistics over seeds: Welch's comparison of two methods, the equivalence test of a
claim of equality, and the interquartile mean with a stratified-bootstrap confidence interval.

    compare(x, y)                 +1 / 0 / -1: x above y, neither, below (two standard errors)
    equivalence(x, y, margin)     "equal" / "differ" / "inconclusive" (two one-sided tests, alpha 0.05)
    iqm(x), iqm_interval(runs)    the mean of the middle half, and its 95% interval over runs
"""

from __future__ import annotations

import numpy as np
from scipy import stats

ALPHA = 0.05  # each one-sided test of an equivalence
BOOTSTRAP = 2000  # resamples of the interval estimates
BOOTSTRAP_SEED = 0  # fixed, so that a report written twice reads the same


def welch(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """-> (mean(x) - mean(y), its standard error, Welch-Satterthwaite degrees of freedom) over
    seeds; a single seed contributes no variance."""
    parts = [np.var(v, ddof=1) / len(v) if len(v) > 1 else 0.0 for v in (x, y)]
    se = float(np.sqrt(sum(parts)))
    dof = [len(v) - 1 for v in (x, y)]
    df = sum(parts) ** 2 / sum(p * p / d for p, d in zip(parts, dof) if d > 0 and p > 0) if se > 0 else np.inf
    return float(np.mean(x) - np.mean(y)), se, float(df)


def compare(x: np.ndarray, y: np.ndarray) -> int:
    """+1 if mean(x) exceeds mean(y) by more than two standard errors (Welch, over seeds), -1 if
    it falls short by more, 0 (comparable) otherwise."""
    diff, se, _ = welch(x, y)
    return int(diff > 2 * se) - int(diff < -2 * se)


def difference_bounds(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The 90% interval of mean(x) - mean(y) (Welch's t): the bounds of the two one-sided tests at ALPHA."""
    diff, se, df = welch(x, y)
    half = float(stats.t.ppf(1 - ALPHA, df)) * se if se > 0 else 0.0
    return diff - half, diff + half


def equivalence(x: np.ndarray, y: np.ndarray, margin: float, one_sided: bool = False) -> str:
    """Whether x and y are equal within `margin` (a claim of equality): "equal" where the two one-sided
    tests put mean(x) - mean(y) inside (-margin, margin); one_sided (x has no advantage over y): only
    below +margin. Else "differ" where compare finds the difference the claim denies, "inconclusive"
    where neither is shown. A difference smaller than the margin counts as equal."""
    low, high = difference_bounds(x, y)
    if high < margin and (one_sided or low > -margin):
        return "equal"
    c = compare(x, y)
    return "differ" if (c > 0 if one_sided else c != 0) else "inconclusive"


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% of the values (a quarter trimmed at each end)."""
    return stats.trim_mean(x, 0.25, axis=axis)


def iqm_interval(runs: list[np.ndarray], level: float = 0.95) -> tuple[float, float, float]:
    """The IQM of every run of several tasks (a list of f64[seeds], one per env, scores on one scale)
    -> (IQM, low, high): the percentile interval of `level` over BOOTSTRAP stratified resamples
    (the seeds of each task resampled with replacement, each task kept)."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    pooled = np.concatenate(runs)
    draws = np.concatenate([r[rng.integers(0, len(r), (BOOTSTRAP, len(r)))] for r in runs], axis=1)
    low, high = np.quantile(iqm(draws, axis=1), [(1 - level) / 2, (1 + level) / 2])
    return float(iqm(pooled)), float(low), float(high)
