"""Greedy evaluation of a policy on fixed seeds."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uwloc.rl.collect import EnvLike, collect
from uwloc.rl.policy import RecurrentPolicy
from uwloc.stats import wilson_interval


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    success_rate: float
    failure_rate: float
    failure_low: float
    failure_high: float
    timeout_rate: float
    localizations: float

    @property
    def failures(self) -> int:
        return round(self.failure_rate * self.episodes)

    @property
    def timeouts(self) -> int:
        return round(self.timeout_rate * self.episodes)

    def row(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def evaluate(envs: Sequence[EnvLike], policy: RecurrentPolicy, seeds: Sequence[int],
             max_steps: int | None = None) -> EvalResult:
    """The deterministic (greedy) policy on every seed."""
    eps = collect(envs, seeds, policy, np.ones(len(seeds), dtype=bool), max_steps=max_steps)
    n = len(eps)
    fails = sum(e.failed for e in eps)
    low, high = wilson_interval(fails, n)
    return EvalResult(
        episodes=n,
        success_rate=sum(e.success for e in eps) / n,
        failure_rate=fails / n,
        failure_low=low,
        failure_high=high,
        timeout_rate=sum(not e.terminated for e in eps) / n,
        localizations=float(np.mean([e.localizations for e in eps])),
    )
