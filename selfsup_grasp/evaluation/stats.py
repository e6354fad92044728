"""Binomial rates with Wilson score intervals, and paired comparisons of two classifiers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Rate:
    """k successes out of n, with a 95% Wilson score interval."""

    k: int
    n: int

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.k, self.n)

    def __str__(self) -> str:
        lo, hi = self.interval
        return f"{100 * self.value:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({self.k}/{self.n})"


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (nan, nan for n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    from scipy.stats import binomtest  # here: scipy.stats costs every command ~1.5 s to import

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class PairedComparison:
    """Two classifiers judged on the same points: B's accuracy minus A's, from the points where
    they disagree. Paired, so it resolves differences far smaller than two separate intervals do."""

    n: int
    b_only: int
    """Points B gets right and A wrong."""
    a_only: int
    """Points A gets right and B wrong."""

    @classmethod
    def of(cls, a_correct: np.ndarray, b_correct: np.ndarray) -> "PairedComparison":
        a, b = np.asarray(a_correct, bool), np.asarray(b_correct, bool)
        if a.shape != b.shape:
            raise ValueError(f"paired comparison needs the same points, got {a.shape} and {b.shape}")
        return cls(int(a.size), int((b & ~a).sum()), int((a & ~b).sum()))

    @property
    def difference(self) -> float:
        return (self.b_only - self.a_only) / self.n if self.n else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        """95% normal interval of the paired difference of proportions."""
        if not self.n:
            return float("nan"), float("nan")
        d = self.difference
        var = ((self.b_only + self.a_only) / self.n - d * d) / self.n
        half = 1.959964 * math.sqrt(max(var, 0.0))
        return d - half, d + half

    @property
    def p_value(self) -> float:
        """Exact two-sided McNemar test: is the split of the disagreements off 50/50?"""
        from scipy.stats import binomtest

        m = self.b_only + self.a_only
        return float(binomtest(self.b_only, m, 0.5).pvalue) if m else 1.0

    def __str__(self) -> str:
        lo, hi = self.interval
        return (f"{100 * self.difference:+.1f} points [{100 * lo:+.1f}, {100 * hi:+.1f}], "
                f"McNemar p = {self.p_value:.3g}")
