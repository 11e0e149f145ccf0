"""A budget shield: never let the next move overspend what is left of c_hat.

The ledger (``info["risk_spent"]``, the ``p_hat`` summed over the moves made) has the episode's
failure probability as its expectation, so the budget left is ``c_hat - risk_spent``. The shield
turns a MOVE into a LOCALIZE when the next move's ``p_hat`` exceeds that, but never localizes
twice in a row (a second exact fix changes nothing). Once the budget is spent it therefore
localizes before every move: on a map whose floor lies above c_hat, getting as close to that
floor as possible is all a planner can do. A planner with memory of its own actions (the RL
adapter) must commit the shielded action to that memory, so the shield is a pure function.
"""

from __future__ import annotations

from uwloc.errors import UwlocError
from uwloc.planners.base import LOCALIZE, MOVE


def check_budget(c_hat: float, where: str) -> float:
    """A failure budget in (0, 1), or one clear error naming ``where``."""
    if not 0.0 < c_hat < 1.0:
        raise UwlocError(f"{where}: c must lie in (0, 1), got {c_hat:g}")
    return float(c_hat)


def shielded(action: int, p_hat: float, risk_spent: float, c_hat: float, last: int) -> int:
    """``action``, or LOCALIZE where a MOVE would spend more than ``c_hat - risk_spent``."""
    if action == MOVE and last != LOCALIZE and p_hat > c_hat - risk_spent:
        return LOCALIZE
    return action
