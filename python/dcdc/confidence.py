"""Upper confidence bounds of a quantile from independent draws.

The argument. Let X_1..X_n be independent draws of a random variable X
(here: the largest tracking error of one flight of the team, each flight
with its own random draws) and X_(1) <= ... <= X_(n) their order. For the
q-quantile x_q of X (P(X < x_q) <= q), the number of draws below x_q is
at most Binomial(n, q) in distribution, so

    P(X_(r) >= x_q) = P(fewer than r draws below x_q) >= P(Bin(n, q) <= r - 1).

The upper bound at confidence c is the smallest order statistic X_(r) with
P(Bin(n, q) <= r - 1) >= c. It holds for any distribution of X (ties and
atoms included; nothing is assumed about its shape), and is the same as the
Clopper-Pearson bound on the chance of exceeding it: X_(r) is the bound
exactly when the one-sided Clopper-Pearson upper limit of P(X > X_(r)),
from the m = n - r draws above it, is at most 1 - q (the binomial CDF is
decreasing in p). There is no such r when even r = n is not enough:
1 - q^n < c, i.e. n < log(1 - c) / log q. The 95% bound of the p99 needs
n >= 299 and is then the largest draw; the p95 needs 59.

Pure Python, exact sums in log space (no SciPy: tests/test_confidence.py
checks it against scipy.stats.beta).
"""
from __future__ import annotations

import math
from typing import Sequence


def _check(quantile: float, confidence: float) -> None:
    if not (isinstance(quantile, (int, float)) and 0.0 < quantile < 1.0):
        raise ValueError(f"quantile must be in (0, 1), got {quantile!r}")
    if not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def binomial_cdf(k: int, n: int, p: float) -> float:
    """P(Bin(n, p) <= k), summed exactly in log space."""
    if not (isinstance(n, int) and n >= 0):
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"p must be in [0, 1], got {p!r}")
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p == 0.0:
        return 1.0
    if p == 1.0:
        return 0.0
    lp, lq = math.log(p), math.log1p(-p)
    terms = [math.lgamma(n + 1) - math.lgamma(j + 1) - math.lgamma(n - j + 1) + j * lp + (n - j) * lq
             for j in range(k + 1)]
    top = max(terms)
    return min(1.0, math.exp(top) * math.fsum(math.exp(t - top) for t in terms))


def clopper_pearson_upper(successes: int, n: int, confidence: float) -> float:
    """The one-sided Clopper-Pearson upper limit of a binomial proportion
    from `successes` of `n` trials at `confidence`: the p with
    P(Bin(n, p) <= successes) = 1 - confidence (1 when successes = n), the
    Beta(successes + 1, n - successes) quantile at `confidence`."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not (isinstance(successes, int) and 0 <= successes <= n):
        raise ValueError(f"successes must be an integer in [0, {n}], got {successes!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if successes == n:
        return 1.0
    alpha = 1.0 - confidence
    lo, hi = successes / n, 1.0
    for _ in range(200):  # bisection: the CDF falls with p
        mid = 0.5 * (lo + hi)
        if binomial_cdf(successes, n, mid) > alpha:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


def min_draws(quantile: float, confidence: float) -> int:
    """The fewest draws for which the bound exists: 1 - q^n >= c."""
    _check(quantile, confidence)
    n = max(1, math.ceil(math.log1p(-confidence) / math.log(quantile)))
    while 1.0 - quantile ** n < confidence:   # guard the float rounding of the ceil
        n += 1
    while n > 1 and 1.0 - quantile ** (n - 1) >= confidence:
        n -= 1
    return n


def bound_rank(n: int, quantile: float, confidence: float) -> int | None:
    """The 1-based rank r of the order statistic X_(r) that bounds the
    `quantile` from above at `confidence` from n draws, or None when n is
    too small (n < min_draws)."""
    _check(quantile, confidence)
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"the number of draws must be a positive integer, got {n!r}")
    # The smallest r with P(Bin(n, q) <= r - 1) >= c; the CDF rises with r.
    lo, hi = 1, n
    if binomial_cdf(n - 1, n, quantile) < confidence:
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if binomial_cdf(mid - 1, n, quantile) >= confidence:
            hi = mid
        else:
            lo = mid + 1
    return lo


def quantile_upper_bound(values: Sequence[float], quantile: float, confidence: float) -> dict:
    """The upper confidence bound of the `quantile` of the distribution
    `values` were drawn from (independent draws). Returns {"bound", "rank"
    (1-based, of n), "n", "quantile", "confidence", "exceed" (draws above
    the bound), "coverage" (the exact confidence P(Bin(n, q) <= rank - 1))}.
    Raises ValueError when there are too few values (naming how many the
    quantile and confidence need)."""
    n = len(values)
    if n == 0:
        raise ValueError("no draws to bound")
    rank = bound_rank(n, quantile, confidence)
    if rank is None:
        raise ValueError(f"{n} draws are too few for a {100 * confidence:g}% upper bound of the "
                         f"p{100 * quantile:g}: it needs at least {min_draws(quantile, confidence)}")
    ordered = sorted(math.inf if math.isnan(v) else float(v) for v in values)  # NaN: a flight lost, worst
    bound = ordered[rank - 1]
    return {"bound": bound, "rank": rank, "n": n, "quantile": quantile, "confidence": confidence,
            "exceed": sum(1 for v in ordered if v > bound),
            "coverage": binomial_cdf(rank - 1, n, quantile)}
