"""Are a candidate's recorded qualities normal?  Kolmogorov-Smirnov and Geary (table 6.5).

The analysis of chapter 4 assumes each candidate's test results are normal
(thesis 4.3.1); table 6.5 checks it on recorded runs with two tests:

Kolmogorov-Smirnov
    D = max |F_n(x) - Phi((x - xbar) / s)|, the largest gap between the
    empirical c.d.f. and the fitted normal one.  Rejected when D reaches the
    classical critical value for n points (0.24 for n = 30 at alpha = 0.05,
    as in the thesis; parameters are estimated, so the test is conservative).
Geary
    The ratio a = mean |x - xbar| / sqrt(mean (x - xbar)^2) is sqrt(2/pi) for
    a normal population; G = sqrt(n) (a - sqrt(2/pi)) / 0.2123 is about
    standard normal.  Rejected when |G| reaches the two-sided Student t
    quantile with n degrees of freedom (2.042 for n = 30 at alpha = 0.05, the
    thesis's threshold).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from knowledge_base.lazy import LazyModule

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")

__all__ = ["NormalityRow", "geary", "geary_threshold", "kolmogorov_smirnov", "ks_threshold",
           "normality_table"]

_GEARY_MEAN = float(np.sqrt(2.0 / np.pi))
_GEARY_SD = 0.2123  # asymptotic sd of sqrt(n) * (a - sqrt(2/pi))


def kolmogorov_smirnov(sample) -> float:
    """D of the sample against the normal with its own mean and standard deviation."""
    x = np.sort(np.asarray(sample, dtype=float))
    n = x.size
    sd = x.std(ddof=1)
    if n < 2 or sd == 0:
        return float("nan")
    cdf = special.ndtr((x - x.mean()) / sd)
    k = np.arange(1, n + 1)
    return float(max((k / n - cdf).max(), (cdf - (k - 1) / n).max()))


@lru_cache(maxsize=1024)
def ks_threshold(n: int, alpha: float = 0.05) -> float:
    """Critical D for n points (0.24 for n = 30, alpha = 0.05)."""
    from scipy import stats  # ~0.5 s to import: only `teacher normality` pays it

    return float(stats.kstwo.ppf(1.0 - alpha, n))


def geary(sample) -> float:
    """Standardised Geary statistic G (about N(0, 1) for a normal population)."""
    x = np.asarray(sample, dtype=float)
    n = x.size
    dev = x - x.mean()
    rms = np.sqrt((dev**2).mean())
    if n < 2 or rms == 0:
        return float("nan")
    ratio = np.abs(dev).mean() / rms
    return float(np.sqrt(n) * (ratio - _GEARY_MEAN) / _GEARY_SD)


@lru_cache(maxsize=1024)
def geary_threshold(n: int, alpha: float = 0.05) -> float:
    """Critical |G| for n points: the t quantile with n d.o.f. (2.042 for n = 30)."""
    return float(special.stdtrit(n, 1.0 - alpha / 2.0))


@dataclass(frozen=True)
class NormalityRow:
    """One line of table 6.5: a test's statistic over the candidates."""

    test: str
    alpha: float
    threshold: str
    minimum: float
    average: float
    maximum: float
    fails: int
    total: int


def normality_table(recorded: Mapping, *, alpha: float = 0.05, min_points: int = 8
                    ) -> tuple[list[NormalityRow], dict]:
    """Table 6.5 for recorded qualities ``{candidate_id: qualities}``.

    Candidates with fewer than ``min_points`` results (or all equal) are left out.

    Returns
    -------
    rows : list of NormalityRow
        Kolmogorov-Smirnov and Geary.
    per_candidate : dict
        ``{candidate_id: (n, D, D threshold, G, G threshold)}``.
    """
    per: dict = {}
    for cid, q in recorded.items():
        x = np.asarray(q, dtype=float)
        x = x[np.isfinite(x)]
        if x.size < min_points or np.ptp(x) == 0:
            continue
        per[cid] = (x.size, kolmogorov_smirnov(x), ks_threshold(int(x.size), float(alpha)),
                    geary(x), geary_threshold(int(x.size), float(alpha)))
    rows = []
    for name, col, thr in (("Kolmogorov-Smirnov", 1, 2), ("Geary", 3, 4)):
        if not per:
            rows.append(NormalityRow(name, alpha, "-", np.nan, np.nan, np.nan, 0, 0))
            continue
        vals = np.array([v[col] for v in per.values()])
        lims = np.array([v[thr] for v in per.values()])
        shown = np.abs(vals)
        fails = int((shown >= lims).sum())
        lo, hi = lims.min(), lims.max()
        label = f"{'|G|' if col == 3 else 'D'} < {lo:.3g}" if np.isclose(lo, hi) else \
            f"{'|G|' if col == 3 else 'D'} < {lo:.3g}..{hi:.3g}"
        rows.append(NormalityRow(name, alpha, label, float(shown.min()), float(shown.mean()),
                                 float(shown.max()), fails, len(per)))
    return rows, per
