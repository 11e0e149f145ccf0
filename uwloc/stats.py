"""Binomial statistics for success and failure rates, and the risk-constraint verdict.

Evaluations run 50-1,000 episodes, where a rate's sampling error (about +-0.1 at 100) is as
large as the differences between planners; every rate is therefore reported with an interval,
and "the planner meets c_hat" is a one-sided exact test, not a comparison of point estimates.
All of it is ``scipy.stats.binomtest``; with no episodes every interval is the honest [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy import stats

CONFIDENCE = 0.95


def _check(k: int, n: int) -> None:
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"binomial counts need 0 <= k <= n, got k={k}, n={n}")


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Two-sided Wilson score interval of k successes in n: well behaved near 0, 1 and small n."""
    _check(k, n)
    if n == 0:
        return 0.0, 1.0
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return max(0.0, float(ci.low)), min(1.0, float(ci.high))


def _one_sided(k: int, n: int, confidence: float, alternative: str) -> float:
    """The exact (Clopper-Pearson) one-sided bound: upper for ``less``, lower for ``greater``."""
    _check(k, n)
    if n == 0:
        return 1.0 if alternative == "less" else 0.0
    ci = stats.binomtest(k, n, alternative=alternative).proportion_ci(confidence_level=confidence)
    return float(ci.high if alternative == "less" else ci.low)


def upper_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided exact (Clopper-Pearson) upper confidence bound of a binomial rate."""
    return _one_sided(k, n, confidence, "less")


def lower_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided exact (Clopper-Pearson) lower confidence bound of a binomial rate."""
    return _one_sided(k, n, confidence, "greater")


@dataclass(frozen=True)
class ConstraintCheck:
    """Does P(failure) <= c_hat hold, judged from ``failures`` out of ``n`` episodes?

    ``confidence`` is one minus the p-value of the exact one-sided binomial test of
    "the true failure rate exceeds c_hat": near 1 the data rule a violation out. ``verdict`` is
    ``holds`` when the 95 % upper bound is within c_hat, ``violated`` when the 95 % lower bound
    exceeds it, else ``unclear`` (more episodes needed to tell).
    """

    c_hat: float
    failure_rate: float
    upper_bound: float
    confidence: float
    verdict: str

    @property
    def met(self) -> bool:
        """The point estimate is within the budget (what a quick reading wants)."""
        return self.failure_rate <= self.c_hat


def check_constraint(failures: int, n: int, c_hat: float,
                     confidence: float = CONFIDENCE) -> ConstraintCheck:
    """The verdict on P(failure) <= c_hat; with no episodes it is ``unclear``."""
    _check(failures, n)
    if n == 0:
        return ConstraintCheck(c_hat, float("nan"), 1.0, 0.0, "unclear")
    ucb = upper_bound(failures, n, confidence)
    # P(X <= failures | p = c_hat): small when so few failures are unlikely under a violation
    p_value = float(stats.binomtest(failures, n, c_hat, alternative="less").pvalue)
    if ucb <= c_hat:
        verdict = "holds"
    elif lower_bound(failures, n, confidence) > c_hat:
        verdict = "violated"
    else:
        verdict = "unclear"
    return ConstraintCheck(c_hat=c_hat, failure_rate=failures / n, upper_bound=ucb,
                           confidence=1.0 - p_value, verdict=verdict)
