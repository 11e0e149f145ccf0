"""Risk features the high-level planner sees, computed from the belief alone.

``p_hat`` is the predicted probability that the next MOVE fails: the particle weight whose next
commanded move, under the filter's motion model, hits a rock or leaves the map before reaching
the goal region; for the final approach move (the planned path is used up) it also counts
ending outside the goal region, because that move ends the mission. The expectation over the
motion noise is taken exactly (all outcomes of the paper's model, or a quadrature of the
Gaussian one), which removes Monte Carlo noise on top of the particle approximation. Many
beliefs' ``p_hat`` come from one compiled call (:func:`uwloc.estimation.particle_filter.assess`,
the vector env's batch).
"""

from __future__ import annotations

import numpy as np

from uwloc.estimation.goal import Goal
from uwloc.estimation.particle_filter import ParticleBelief, assess

__all__ = ["Goal", "assess", "failure_probability", "move_events"]


def move_events(
    belief: ParticleBelief, u: np.ndarray, goal: Goal | None
) -> tuple[np.ndarray, np.ndarray, int]:
    """For each distinct particle position and motion outcome of command ``u``: the index of
    the first colliding probe and of the first probe inside the goal region (K when never)."""
    sw = belief.outcome_sweeps(u, goal)
    return sw.first_hit, sw.first_goal, sw.k


def failure_probability(
    belief: ParticleBelief, u: np.ndarray, goal: Goal | None = None, final: bool = False
) -> float:
    """``p_hat`` for command ``u``: probability under the belief that this move fails."""
    return belief.outcome_sweeps(u, goal, final).p_hat
