"""Greedy evaluation of a policy on fixed seeds, at one budget or several."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uwloc.rl.collect import EnvLike, collect
from uwloc.rl.policy import RecurrentPolicy
from uwloc.stats import wilson_interval


@dataclass(frozen=True)
class BudgetScore:
    """The episodes played at one budget c: counts, and the mean floor of their routes."""

    c: float
    episodes: int
    failures: int
    floor: float  # mean info["floor_ahead"] at the start
    localizations: float

    def pooled(self, more: BudgetScore) -> BudgetScore:
        n = self.episodes + more.episodes
        mean = (lambda a, b: (a * self.episodes + b * more.episodes) / n) if n else (
            lambda a, b: 0.0)
        return BudgetScore(self.c, n, self.failures + more.failures,
                           mean(self.floor, more.floor),
                           mean(self.localizations, more.localizations))


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    success_rate: float
    failure_rate: float
    failure_low: float
    failure_high: float
    timeout_rate: float
    localizations: float
    by_budget: tuple[BudgetScore, ...] = ()  # per budget, where the episodes had one

    @property
    def failures(self) -> int:
        return round(self.failure_rate * self.episodes)

    @property
    def timeouts(self) -> int:
        return round(self.timeout_rate * self.episodes)

    def row(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items() if k != "by_budget"}


def budgets_for(budgets: Sequence[float], n: int) -> np.ndarray | None:
    """``n`` episodes split evenly across ``budgets`` in consecutive blocks; None: no budgets.

    Blocks, not a cycle: consecutive seeds visit a map family's members in turn (seed mod
    size), so a cycle of four budgets would play each budget on a quarter of the members."""
    if not len(budgets):
        return None
    return np.asarray(budgets, dtype=float)[np.arange(n) * len(budgets) // n]


def evaluate(envs: Sequence[EnvLike], policy: RecurrentPolicy, seeds: Sequence[int],
             max_steps: int | None = None,
             budgets: Sequence[float] | np.ndarray | None = None) -> EvalResult:
    """The deterministic (greedy) policy on every seed, episode i at c_hat ``budgets[i]``."""
    eps = collect(envs, seeds, policy, np.ones(len(seeds), dtype=bool), max_steps=max_steps,
                  budgets=budgets)
    n = len(eps)
    fails = sum(e.failed for e in eps)
    low, high = wilson_interval(fails, n)
    by_budget = []
    if budgets is not None:
        c = np.array([e.budget for e in eps])
        for b in np.unique(c[~np.isnan(c)]):
            group = [e for e, ci in zip(eps, c, strict=True) if ci == b]
            by_budget.append(BudgetScore(
                float(b), len(group), sum(e.failed for e in group),
                float(np.mean([e.floor0 for e in group])),
                float(np.mean([e.localizations for e in group]))))
    return EvalResult(
        episodes=n,
        success_rate=sum(e.success for e in eps) / n,
        failure_rate=fails / n,
        failure_low=low,
        failure_high=high,
        timeout_rate=sum(not e.terminated for e in eps) / n,
        localizations=float(np.mean([e.localizations for e in eps])),
        by_budget=tuple(by_budget),
    )
