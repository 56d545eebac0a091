"""Summary statistics for a population of runs: the mean and a Student-t 95% interval,
and whether outcomes are among the optima (the report's, compare's and sweep's test).

The t quantile is computed here from the regularised incomplete beta function (a
continued fraction, as in Numerical Recipes) and bisection, so summarising a run never
imports scipy (only ``relnet design``'s linear programme does).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        for num in (
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b) for 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    )
    front = math.exp(log_front)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t (bisection on ``t_cdf``, to ~1e-12)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    lo, hi = -1e6, 1e6
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def mean_ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and 95% confidence half-width (Student t); the half-width is 0 for one run."""
    n = len(values)
    if n == 0:
        raise ValueError("mean_ci95 needs at least one value")
    mean = math.fsum(values) / n
    if n == 1:
        return mean, 0.0
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, t_quantile(0.975, n - 1) * math.sqrt(var / n)


def still_rising(curve_ST: Sequence[Sequence[float]]) -> tuple[float, float] | None:
    """``(before, last)`` when a population's test curves (seed x test) were still
    rising at the end, else None: the mean over the last fifth of the tests against the
    fifth before, rising when the gain is over a tenth of the curves' range on average
    and positive in at least three seeds of four, so test noise alone does not count.
    Needs ten tests."""
    n_tests = min(len(curve) for curve in curve_ST)
    if n_tests < 10:
        return None
    k = n_tests // 5
    last = [math.fsum(c[n_tests - k : n_tests]) / k for c in curve_ST]
    before = [math.fsum(c[n_tests - 2 * k : n_tests - k]) / k for c in curve_ST]
    gains = [b - a for a, b in zip(before, last, strict=True)]
    values = [v for c in curve_ST for v in c[:n_tests]]
    big = math.fsum(gains) / len(gains) > 0.1 * (max(values) - min(values))
    if not big or 4 * sum(g > 0 for g in gains) < 3 * len(gains):
        return None
    return math.fsum(before) / len(before), math.fsum(last) / len(last)


OUTCOME_TOL = 1e-6
"""Returns within this of an optimum's count as it (the solver rounds to 1e-6)."""


def is_one_of(
    returns: Mapping[str, Any], optima: Sequence[Mapping[str, float]], collective: bool = False
) -> np.ndarray:
    """Whether each outcome is one of ``optima``: ``returns`` maps every agent to its
    returns, an array of any shape (one entry per seed, or per seed and test); the result
    has that shape. ``collective``: when its summed return is an optimum's. A missing
    return (None or NaN: a failed seed) never is one."""
    agents = list(returns)
    values = np.stack([np.array(returns[a], dtype=float) for a in agents], axis=-1)  # (..., A)
    targets = np.array([[o[a] for a in agents] for o in optima])  # (O, A)
    if collective:
        hits = np.abs(values.sum(-1)[..., None] - targets.sum(1)) < OUTCOME_TOL
    else:
        hits = (np.abs(values[..., None, :] - targets) < OUTCOME_TOL).all(axis=-1)
    return hits.any(axis=-1)
