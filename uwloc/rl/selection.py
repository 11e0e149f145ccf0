"""Choosing the policy to ship, without trusting one lucky evaluation: one mechanism.

Every screening offers its greedy actor to a pool of the ``pool`` best by one :class:`Rule`:
within budget first (failure rate <= c_hat - margin, timeouts <= ``max_timeout_rate``: a policy
that does not arrive is no solution), by fewest localizations; then the rest, least failing or
stalling first. The pool's head is the best so far (``best.pt`` while the run lasts). At the
end every member is scored on fresh held-out episodes at a few decision thresholds (each moves
it along its own trade-off curve), the best points are played again on a third fresh set, and
the choice is made on those pooled episodes by the same rule with the final margin: picking
the minimum of noisy estimates favours lucky points, and scoring each stage on episodes that
played no part in the one before shrinks that bias (``docs/rl.md``). BaseRL has no budget: its
rule ranks by mean return (``failure_reward`` on failure, -1 per fix).

A policy for any budget (``selection.budgets``) is within budget when at every budget c its
failure rate is at most ``max(c, floor + floor_slack)`` less the margin (``floor``: the mean
floor of those episodes' routes; below it no planner can keep c).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import torch

from uwloc.atomic import atomic_write_text
from uwloc.config import to_dict
from uwloc.rl.config import ConstraintConfig, SelectionConfig
from uwloc.rl.evaluate import Score
from uwloc.stats import wilson_interval

SUMMARY = ("eval", "env_steps", "wall_time", "episodes", "failures", "localizations",
           "timeouts", "lam", "threshold")  # a candidate's record (a policy's meta["eval"])


@dataclass(frozen=True)
class Candidate(Score):
    """A greedy actor, where it came from and its :class:`Score` on held-out episodes."""

    actor: dict[str, torch.Tensor] = field(default_factory=dict)
    eval: int = 0  # the screening it came from
    env_steps: int = 0
    wall_time: float = 0.0
    lam: float | None = None  # the Lagrange multiplier when the actor was screened
    threshold: float = 0.5  # LOCALIZE when P(localize) exceeds it (0.5: the likeliest action)

    def at_threshold(self, threshold: float, score: Score) -> Candidate:
        """The same actor with another decision threshold, scored only by ``score``."""
        return replace(self, threshold=threshold, **score.counts())

    def summary(self) -> dict[str, Any]:
        low, high = wilson_interval(self.failures, self.episodes)
        per_budget = {f"failure_c{b.c:g}": b.failure_rate for b in self.by_budget
                      if b.episodes}
        per_budget.update({f"floor_c{b.c:g}": b.floor for b in self.by_budget})
        return {**{k: getattr(self, k) for k in SUMMARY}, "failure_rate": self.failure_rate,
                "failure_low": low, "failure_high": high, "timeout_rate": self.timeout_rate,
                **per_budget}

    @classmethod
    def from_summary(cls, summary: dict[str, Any]) -> Candidate:
        """A candidate (without its actor or budgets) from :meth:`summary`, e.g. a policy's
        meta."""
        return cls(**{k: summary[k] for k in SUMMARY if k in summary})


@dataclass(frozen=True)
class Rule:
    """What makes one candidate better than another; ``limit`` None: no failure budget."""

    limit: float | None
    max_timeout_rate: float
    failure_reward: float = 0.0  # without a budget: the reward on failure (BaseRL: -256)
    margin: float = 0.0  # below each budget, for candidates scored at several
    floor_slack: float = 0.03  # a budget below a route's floor: within the floor plus this
    # priced policies (constraint.prices): no budget to keep; the cost is the Lagrangian
    # itself, localizations plus each budget's price times its failure rate, over the budgets
    prices: ConstraintConfig | None = None

    def feasible(self, c: Score) -> bool:
        return c.episodes > 0 and c.timeout_rate <= self.max_timeout_rate and (
            self.limit is None or self.excess(c) <= 0)

    def excess(self, c: Score) -> float:
        """How far the failure rate lies above what is allowed (the worst budget's)."""
        assert self.limit is not None
        if not c.by_budget:
            return c.failure_rate - self.limit
        return max(b.failure_rate - (max(b.c or 0.0, b.floor + self.floor_slack) - self.margin)
                   for b in c.by_budget)

    def cost(self, c: Score) -> float:
        """What a feasible candidate minimises: localizations (minus the mean return; priced:
        plus the price of its failures)."""
        if self.prices is not None:
            scores = c.by_budget or (c,)
            prices = self.prices.price(np.array([b.c or self.prices.c_hat for b in scores]))
            return float(np.mean([b.localizations + p * b.failure_rate
                                  for b, p in zip(scores, prices, strict=True)]))
        if self.limit is None:
            return c.localizations - self.failure_reward * c.failure_rate
        return c.localizations

    def key(self, c: Score) -> tuple[int, float, float]:
        if self.feasible(c):
            return 0, self.cost(c), c.failure_rate
        if self.limit is None:
            return 1, self.cost(c), c.timeout_rate
        return 1, self.excess(c) + c.timeout_rate, self.cost(c)  # the least failing or stalling

    def ranked(self, candidates: Sequence[C]) -> list[C]:
        return sorted(candidates, key=self.key)


def rule(constraint: ConstraintConfig, selection: SelectionConfig, margin: float,
         failure_reward: float) -> Rule:
    """The run's rule at ``margin`` below its budget."""
    if constraint.prices is not None:
        return Rule(None, selection.max_timeout_rate, 0.0, margin, selection.floor_slack,
                    constraint)
    limit = constraint.c_hat - margin if constraint.enabled else None
    return Rule(limit, selection.max_timeout_rate, 0.0 if constraint.enabled else failure_reward,
                margin, selection.floor_slack)


C = TypeVar("C", bound=Score)
Scorer = Callable[[dict[str, torch.Tensor], float, Sequence[int]], Score]


class FinalChoice(Protocol):
    """A final choice made elsewhere, among the points the final selection scored (each pool
    member at each decision threshold): ``uwloc.planners.calibrated_score`` for priced runs,
    whose own rule prices their failures at the training prices. ``how`` says how it chose."""

    how: str

    def __call__(self, points: Sequence[Candidate]) -> Candidate: ...


class Selection:
    """The pool of screened candidates and the final choice among them.

    ``first_seed``: the final selection's held-out seeds start there (after the screening's);
    ``failure_reward``: BaseRL's reward on failure (its rule ranks by return).
    """

    def __init__(self, config: SelectionConfig, constraint: ConstraintConfig, first_seed: int,
                 failure_reward: float = 0.0) -> None:
        self.config = config
        self.screen_rule = rule(constraint, config, config.screen_margin, failure_reward)
        self.shortlist_rule = rule(constraint, config, 0.0, failure_reward)
        self.final_rule = rule(constraint, config, config.margin, failure_reward)
        self.final_seeds = list(range(first_seed, first_seed + config.final_episodes))
        first = first_seed + config.final_episodes
        self.confirm_seeds = list(range(first, first + config.confirm_episodes))
        self.pool: list[Candidate] = []
        self.chosen: Candidate | None = None
        self.chosen_with: dict[str, Any] | None = None  # the config of the final choice

    @property
    def best(self) -> Candidate | None:
        """The final choice, or until then the pool's head."""
        return self.chosen or (self.pool[0] if self.pool else None)

    @property
    def done(self) -> bool:
        """Whether the final choice was made with this selection config."""
        return self.chosen is not None and self.chosen_with == to_dict(self.config)

    def offer(self, candidate: Candidate) -> bool:
        """Screen ``candidate`` into the pool; whether it is now the best. A final choice
        made before (a run resumed with a larger budget) is void: the pool has changed."""
        self.chosen = self.chosen_with = None
        self.pool = self.screen_rule.ranked([*self.pool, candidate])[:self.config.pool]
        return self.pool[0] is candidate

    def feasible(self, candidate: Candidate, final: bool = False) -> bool:
        return (self.final_rule if final else self.screen_rule).feasible(candidate)

    def reserve_episodes(self, chosen_elsewhere: bool = False) -> int:
        """Episodes the final selection of the pool as it stands will play (with a
        :class:`FinalChoice`: ``chosen_elsewhere``)."""
        return self.config.final_eval_episodes(len(self.pool), chosen_elsewhere)

    def choose(self, score: Scorer, final: FinalChoice | None = None) -> list[dict[str, Any]]:
        """The final choice (see the module), or ``final``'s among the same points; the rows
        of ``selection.csv``. The rule's shortlist is played again on fresh seeds and chosen
        from; ``final``'s pick, made on the points alone, is the one point played again
        (its counts pooled with the fresh ones, as the shortlist's are)."""
        cfg = self.config
        points = [member.at_threshold(t, score(member.actor, t, self.final_seeds))
                  for member in self.pool for t in cfg.final_thresholds]
        # within the budget itself: the margin is kept by the choice, made on more episodes
        pick = None if final is None else final(points)
        shortlist = (self.shortlist_rule.ranked(points) if pick is None else [pick])[
            :cfg.shortlist]
        confirmed = [p.pooled(score(p.actor, p.threshold, self.confirm_seeds))
                     for p in shortlist]
        if pick is None:
            chosen = self.final_rule.ranked(confirmed or points)[0]
        else:
            chosen = confirmed[0] if confirmed else pick
        self.chosen, self.chosen_with = chosen, to_dict(cfg)
        rows = [{**c.summary(), "stage": "final", "shortlisted": any(c is s for s in shortlist),
                 "chosen": c is chosen} for c in points]
        return rows + [{**c.summary(), "stage": "confirm", "shortlisted": True,
                        "chosen": c is chosen} for c in confirmed]

    def state_dict(self) -> dict[str, Any]:
        return {"pool": [asdict(c) for c in self.pool],
                "chosen": asdict(self.chosen) if self.chosen else None,
                "chosen_with": self.chosen_with}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.pool = [Candidate(**c) for c in state["pool"]]
        self.chosen = Candidate(**state["chosen"]) if state["chosen"] else None
        self.chosen_with = state["chosen_with"]


def write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """``rows`` as a CSV file, written atomically (the header from the first row)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())
