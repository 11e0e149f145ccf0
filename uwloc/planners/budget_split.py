"""Split a map's failure budget over its routes: ``riskrl:c=0.2,shield=lm,split=map``.

The chance constraint of a map, P(failure) <= c_hat over the tasks it poses, is a bound on the
*mean* over routes. A budget kept per episode fails ``E[max(c_hat, floor_i)]`` at best, above
``c_hat`` wherever some routes' floors (the failure of localizing before every move,
``info["floor_lm"]``) lie above it: those routes overrun and nothing is saved on the others
(``BENCHMARKS.md``, "Why the shields overshoot small budgets"). Splitting the budget pays for
the hard routes with the easy ones: each episode gets ``max(b, floor_i)``, the one level ``b``
chosen so that the mean over the map's routes is ``c_hat - margin``. A route whose floor lies
at or above ``b`` has nothing to spare and plays the floor's own play (a fix before every move,
as ``static:1``). Where even ``b = 0`` costs more than the target (the map's mean floor lies
above it), every route does: the closest a planner can get to an infeasible budget.

The routes' floors come from the map alone: the env's own task draw on private seeds (far from
any episode seed evaluation or training uses), each task's ``floor_lm`` at its start, from the
belief side (:mod:`uwloc.estimation.lm_floor`). No outcome of any episode is read, so a map the
planner never saw is split as well as any other. A robot that knows its chart and the missions
it will be sent on can do the same; one that is given a single mission cannot, and keeps the
plain per-episode budget.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from uwloc.errors import UwlocError

SPLIT_TASKS = 200  # tasks drawn per map: the level's standard error is about 0.01 on a harbour
SPLIT_SEED = 1 << 40  # the private task seeds: SPLIT_SEED + k, k < SPLIT_TASKS
# the mean budget aims this far below c_hat: chosen on the validation maps judged on seeds
# 30000..30199 (0.04 before, chosen on the lucky seeds 0..99; BENCHMARKS.md, issue 16)
SPLIT_MARGIN = 0.06


def split_level(floors: np.ndarray, target: float) -> float:
    """The level ``b >= 0`` with ``mean(max(b, floors)) == target``; 0 where the floors alone
    cost ``target`` or more (no level helps: every route gets its floor)."""
    floors = np.sort(np.asarray(floors, dtype=np.float64).ravel())
    if floors.size == 0:
        raise UwlocError("budget split: no route floors")
    n = floors.size
    if floors.mean() >= target:
        return 0.0
    # mean(max(b, F)) is piecewise linear in b: with the k smallest floors below b it reads
    # (k * b + sum of the others) / n; find the piece where it crosses the target
    above = np.concatenate([np.cumsum(floors[::-1])[::-1], [0.0]])  # sum of floors[k:]
    for k in range(1, n + 1):
        b = (target * n - above[k]) / k
        upper = floors[k] if k < n else np.inf
        if floors[k - 1] <= b <= upper:
            return float(b)
    return float(target)  # unreachable: the pieces cover [floors[0], inf)


@dataclass(frozen=True)
class BudgetSplit:
    """One map's split of ``c_hat``: ``level`` for the easy routes, the floor for the others."""

    c_hat: float
    level: float
    floors: np.ndarray  # the routes' floors it was chosen on (the private task draw)

    @property
    def feasible(self) -> bool:
        """Does the map's mean floor leave room below the target at all?"""
        return self.level > 0.0

    def spares(self, floor: float) -> bool:
        """Is anything left above a route's ``floor`` to spend? Where not, the route plays
        its floor's own play: a fix before every move."""
        return self.level > float(floor)

    def episode_budget(self, floor: float) -> float:
        """The budget of an episode whose route's floor at its start is ``floor``."""
        return max(self.level, float(floor))


def budget_split(env_config: Any, c_hat: float, margin: float | None = None,
                 tasks: int | None = None) -> BudgetSplit:
    """The split of ``c_hat`` on the map (or family) of ``env_config`` (an ``EnvConfig``),
    over ``tasks`` tasks (defaults :data:`SPLIT_MARGIN`, :data:`SPLIT_TASKS`)."""
    margin = SPLIT_MARGIN if margin is None else margin
    if env_config is None:
        raise UwlocError("split=map needs the env config of the map it plays (make_planner("
                         "..., env_config=...)); uwloc eval and rollout pass it")
    if not 0.0 <= margin < c_hat:
        raise UwlocError(f"budget split: margin {margin:g} must lie in [0, c_hat={c_hat:g}) "
                         "(a smaller one goes in the spec: split=map,margin=M)")
    floors = route_floors(_config_key(env_config), tasks or SPLIT_TASKS)
    return BudgetSplit(float(c_hat), split_level(floors, c_hat - margin), floors)


def _config_key(env_config: Any) -> str:
    from uwloc.config import to_dict

    return json.dumps(to_dict(env_config), sort_keys=True)


@lru_cache(maxsize=16)
def route_floors(config_json: str, tasks: int = SPLIT_TASKS) -> np.ndarray:
    """``floor_lm`` at the start of ``tasks`` tasks of the env config ``config_json``, drawn
    by the env itself on the private seeds (once per map and process)."""
    from uwloc.sim.env import LocalizeEnv, make_config

    config = make_config(json.loads(config_json), floor_lm=True)
    env = LocalizeEnv(config)
    floors = np.empty(tasks)
    for k in range(tasks):
        _, info = env.reset(seed=SPLIT_SEED + k)
        floors[k] = info["floor_lm"]
    env.close()
    floors.flags.writeable = False
    return floors
