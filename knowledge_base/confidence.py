"""How sure we are of a candidate's sample mean (thesis 5.5).

A candidate is well-tested when the probability that its sample mean lies
within delta of its population mean is at least gamma.  With n tests, sample
mean m and sample variance s^2, (m - mu) / (s / sqrt(n)) follows Student's t
with n - 1 degrees of freedom, so that probability is 2 F_t(delta sqrt(n) / s) - 1.
delta here is relative: delta_rel * |m|, so the flag means the same thing
whatever the scale of the user's objective.
"""

from __future__ import annotations

import math

from knowledge_base.lazy import LazyModule

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")


def mean_confidence(n: int, mean: float, var: float, delta_rel: float) -> float:
    """P(|sample mean - population mean| < delta_rel * |mean|) under Student t."""
    if n < 2 or not math.isfinite(var):
        return 0.0
    delta = delta_rel * abs(mean)
    if var <= 0:
        return 1.0 if delta > 0 else 0.0
    if delta <= 0:
        return 0.0
    t = delta * math.sqrt(n) / math.sqrt(var)
    return float(2.0 * special.stdtr(n - 1, t) - 1.0)


def is_well_tested(n: int, mean: float, var: float, delta_rel: float, gamma: float) -> bool:
    return mean_confidence(n, mean, var, delta_rel) >= gamma


def interval(n: int, mean: float, var: float, level: float = 0.95) -> float:
    """Half-width of the Student-t confidence interval of the mean (nan below 2 tests)."""
    if n < 2 or not math.isfinite(var):
        return math.nan
    return float(special.stdtrit(n - 1, 0.5 + level / 2) * math.sqrt(max(var, 0.0) / n))
