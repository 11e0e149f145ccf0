"""What the planned route will cost: the risk no planner can avoid from here on.

A budget says what is left to spend, not what the route will take. ``route_fix_risk`` gives,
for every remaining move of the navigator's route, the probability that the move fails when
the vehicle starts it from exactly its waypoint (what a fresh, exact fix would leave). Its sum
over the moves still ahead (``floor_ahead``) is the least risk any planner must still spend,
up to the filter's model: localizing before every move (``static:1``) spends about that much.
Computed from the planned route and the filter's own motion model and collision field only,
never from the truth, once per replan; afterwards each step reads a suffix sum.
"""

from __future__ import annotations

import numpy as np

from uwloc.estimation.field import CollisionField
from uwloc.estimation.goal import Goal, first_goal_probe
from uwloc.estimation.noise import MotionModel


def route_fix_risk(field: CollisionField, motion: MotionModel, waypoints: np.ndarray,
                   spacing: float, goal: Goal | None = None) -> np.ndarray:
    """P(move i fails | it starts exactly at ``waypoints[i]``), for each of the (m - 1) moves."""
    waypoints = np.asarray(waypoints, dtype=float)
    if len(waypoints) < 2:
        return np.zeros(0)
    starts = waypoints[:-1]
    disp, probs = motion.outcomes_many(np.diff(waypoints, axis=0))  # (m-1, M, 2), (M,)
    risk = np.zeros(len(starts))
    # a move that starts farther from rock than it is long (plus the radius and twice the grid
    # resolution, the bound of a 1-Lipschitz field's interpolation error) cannot hit: in open
    # water this skips nearly every move, as the filter's own sweeps do
    reach = np.sqrt((disp * disp).sum(-1)).max(axis=1) + field.radius + 2 * field.resolution
    near = np.flatnonzero(field.distance(starts) < reach)
    if not len(near):
        return risk
    probes = field.probes(starts[near, None, :], disp[near], spacing)  # (u, M, K, 2)
    k = probes.shape[-2]
    first_hit = field.first_hit(probes)  # (u, M)
    fail = first_hit < k
    if goal is not None:
        fail &= ~(first_goal_probe(probes, goal) < first_hit)  # reached the goal first
    risk[near] = fail.astype(float) @ probs
    return risk


class RouteRisk:
    """Suffix sums of :func:`route_fix_risk` over a route, read at the navigator's index."""

    def __init__(self, risk: np.ndarray) -> None:
        # ahead[i] = sum of risk[i:], with ahead[m - 1] = 0 at the end of the route
        self.ahead = np.concatenate([np.cumsum(risk[::-1])[::-1], [0.0]])

    def floor_ahead(self, index: int) -> float:
        """The least risk still to spend from waypoint ``index`` on (0 past the end)."""
        return float(self.ahead[min(max(index, 0), len(self.ahead) - 1)])
