"""Choosing the policy to ship, feasibility first, without trusting one lucky evaluation.

Every periodic evaluation (100 held-out episodes: a screening, the failure rate is +-0.1 but the
localizations are +-0.4) that meets the budget offers its greedy actor to a small pool that
keeps the ones with the fewest localizations. At the end of a run every candidate is scored
afresh on a second held-out set (400 episodes) at a few decision thresholds (each moves it along
its own trade-off curve, so one point lands nearer the budget); the best points within the
budget are played once more on a third, fresh set, and the choice is made on those pooled
episodes: among points whose failure rate is within ``c_hat - margin``, the fewest
localizations; if none is, the lowest failure rate. Picking the minimum of noisy estimates
favours points that were lucky; scoring each stage on episodes that played no part in the
stage before is what shrinks that bias (``docs/rl.md``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import torch

from uwloc.rl.evaluate import EvalResult, wilson_interval


@dataclass
class Candidate:
    """A greedy actor and how it scored (``episodes`` held-out episodes so far)."""

    eval: int
    env_steps: int
    wall_time: float
    episodes: int
    failures: int
    localizations: float  # mean over the episodes
    actor: dict[str, torch.Tensor]
    lam: float | None = None  # the Lagrange multiplier when the actor was screened
    threshold: float = 0.5  # LOCALIZE when P(localize) exceeds it (0.5: the likeliest action)

    @property
    def failure_rate(self) -> float:
        return self.failures / self.episodes

    def pooled(self, more: EvalResult) -> Candidate:
        n = self.episodes + more.episodes
        fails = self.failures + round(more.failure_rate * more.episodes)
        locs = (self.localizations * self.episodes + more.localizations * more.episodes) / n
        return replace(self, episodes=n, failures=fails, localizations=locs)

    def at_threshold(self, threshold: float, result: EvalResult) -> Candidate:
        """The same actor with another decision threshold, scored only by ``result``."""
        unscored = replace(self, threshold=threshold, episodes=0, failures=0, localizations=0.0)
        return unscored.pooled(result)

    def summary(self) -> dict[str, float | int]:
        low, high = wilson_interval(self.failures, self.episodes)
        row = {k: v for k, v in asdict(self).items() if k != "actor"}
        return {**row, "failure_rate": self.failure_rate, "failure_low": low,
                "failure_high": high}


def ranked(candidates: list[Candidate], threshold: float) -> list[Candidate]:
    """Feasible (failure rate <= threshold) first, by fewest localizations; then the rest,
    safest first."""
    feasible = sorted((c for c in candidates if c.failure_rate <= threshold),
                      key=lambda c: (c.localizations, c.failure_rate))
    rest = sorted((c for c in candidates if c.failure_rate > threshold),
                  key=lambda c: (c.failure_rate, c.localizations))
    return feasible + rest


def choose(candidates: list[Candidate], threshold: float) -> Candidate:
    """Feasible (failure rate <= threshold) first, then fewest localizations; else safest."""
    return ranked(candidates, threshold)[0]


class CandidatePool:
    """The ``size`` candidates with the fewest localizations among those within ``limit``."""

    def __init__(self, size: int, limit: float) -> None:
        self.size, self.limit = size, limit
        self.items: list[Candidate] = []

    def offer(self, candidate: Candidate) -> None:
        if self.size <= 0 or candidate.failure_rate > self.limit:
            return
        self.items.append(candidate)
        self.items.sort(key=lambda c: (c.localizations, c.failure_rate))
        del self.items[self.size:]

    def state_dict(self) -> list[dict[str, object]]:
        return [asdict(c) for c in self.items]

    def load_state_dict(self, state: list[dict[str, object]]) -> None:
        self.items = [Candidate(**c) for c in state]  # type: ignore[arg-type]
