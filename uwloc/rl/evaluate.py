"""Greedy evaluation of a policy on fixed seeds, at one budget or several, and its score."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, TypeVar

import numpy as np

from uwloc.rl.collect import BatchEnv, EnvLike, collect
from uwloc.rl.policy import RecurrentPolicy
from uwloc.rl.replay import Episode
from uwloc.stats import wilson_interval


@dataclass(frozen=True)
class Score:
    """Greedy episodes counted: all of them (``by_budget``: per budget, where they had one),
    or those at one budget ``c`` (``floor``: the mean ``info["floor_ahead"]`` of their routes
    at the start)."""

    episodes: int = 0
    failures: int = 0
    timeouts: int = 0
    successes: int = 0
    localizations: float = 0.0  # mean per episode
    c: float | None = None
    floor: float = 0.0
    by_budget: tuple[Score, ...] = ()

    def __post_init__(self) -> None:  # from a checkpoint: the budgets as dicts
        object.__setattr__(self, "by_budget", tuple(
            b if isinstance(b, Score) else Score(**b) for b in self.by_budget))

    @property
    def failure_rate(self) -> float:
        return self.failures / self.episodes if self.episodes else 1.0

    @property
    def timeout_rate(self) -> float:
        return self.timeouts / self.episodes if self.episodes else 1.0

    def pooled(self: S, more: Score) -> S:
        """The episodes of ``more`` added (budget by budget); the rest of ``self`` kept."""
        n = self.episodes + more.episodes

        def mean(a: float, b: float) -> float:
            return (a * self.episodes + b * more.episodes) / n if n else 0.0

        by_c = {b.c: b for b in self.by_budget}
        for b in more.by_budget:
            by_c[b.c] = by_c[b.c].pooled(b) if b.c in by_c else b
        return replace(self, episodes=n, failures=self.failures + more.failures,
                       timeouts=self.timeouts + more.timeouts,
                       successes=self.successes + more.successes,
                       localizations=mean(self.localizations, more.localizations),
                       floor=mean(self.floor, more.floor),
                       by_budget=tuple(by_c[c] for c in sorted(by_c)))  # type: ignore[type-var]

    def counts(self) -> dict[str, Any]:
        """The fields of a :class:`Score` alone (of a subclass too)."""
        return {f.name: getattr(self, f.name) for f in fields(Score)}

    def row(self) -> dict[str, float]:
        """The columns of ``evals.csv``."""
        low, high = wilson_interval(self.failures, self.episodes)
        return {"episodes": float(self.episodes), "success_rate": self.successes / self.episodes,
                "failure_rate": self.failure_rate, "failure_low": low, "failure_high": high,
                "timeout_rate": self.timeout_rate, "localizations": self.localizations}


S = TypeVar("S", bound=Score)


def budgets_for(budgets: Sequence[float], n: int) -> np.ndarray | None:
    """``n`` episodes split evenly across ``budgets`` in consecutive blocks; None: no budgets.

    Blocks, not a cycle: consecutive seeds visit a map family's members in turn (seed mod
    size), so a cycle of four budgets would play each budget on a quarter of the members."""
    if not len(budgets):
        return None
    return np.asarray(budgets, dtype=float)[np.arange(n) * len(budgets) // n]


def evaluate(envs: BatchEnv | Sequence[EnvLike], policy: RecurrentPolicy, seeds: Sequence[int],
             max_steps: int | None = None,
             budgets: Sequence[float] | np.ndarray | None = None) -> Score:
    """The deterministic (greedy) policy on every seed, episode i at c_hat ``budgets[i]``."""
    eps = collect(envs, seeds, policy, np.ones(len(seeds), dtype=bool), max_steps=max_steps,
                  budgets=budgets)
    by_budget = []
    if budgets is not None:
        c = np.array([e.budget for e in eps])
        for b in np.unique(c[~np.isnan(c)]):
            group = [e for e, ci in zip(eps, c, strict=True) if ci == b]
            by_budget.append(replace(_score(group), c=float(b),
                                     floor=float(np.mean([e.floor0 for e in group]))))
    return replace(_score(eps), by_budget=tuple(by_budget))


def _score(eps: Sequence[Episode]) -> Score:
    return Score(len(eps), sum(e.failed for e in eps), sum(not e.terminated for e in eps),
                 sum(e.success for e in eps), float(np.mean([e.localizations for e in eps])))
