"""A budget shield: never let the next move overspend what is left of c_hat.

The ledger (``info["risk_spent"]``, the ``p_hat`` summed over the moves made) has the episode's
failure probability as its expectation, so the budget left is ``c_hat - risk_spent``. The shield
turns a MOVE into a LOCALIZE when the next move's ``p_hat`` exceeds that, but never localizes
twice in a row (a second exact fix changes nothing). Once the budget is spent it therefore
localizes before every move: on a map whose floor lies above c_hat, getting as close to that
floor as possible is all a planner can do. A planner with memory of its own actions (the RL
adapter) must commit the shielded action to that memory, so the shield is a pure function.

``floor``, when given, is ``info["floor_ahead"]``: the risk the route will cost even with a
fix before every move. Reserving it (``shield=floor``) spends on a move only what is left of
the budget after the route's unavoidable risk, so a feasible budget is not spent early and
then overrun by the floor; where the floor alone exceeds the budget it localizes before every
move from the start.

Both overshoot small budgets on maps they never saw, for reasons outside the rule (measured on
the validation maps, ``scripts/diagnose_floor.py`` and ``BENCHMARKS.md``): the floor falls
short of what the localize-before-every-move play they fall back on costs (a drift leaves the
vehicle beside the route), so after the budget runs out they spend 1.1-1.4 times the floor
they saw there on most maps; on a few maps ``p_hat`` reads low; and a budget kept per
episode fails ``E[max(c_hat, floor_i)]`` on average, above ``max(c_hat, mean floor)``
wherever the routes' floors straddle ``c_hat``.

``shield=lm`` reserves ``info["floor_lm"]`` instead (:mod:`uwloc.estimation.lm_floor`): the
failure probability of that fallback itself, the navigator's replanning after every drift
included, so the reserve is what the fallback will really cost under the filter's model.
"""

from __future__ import annotations

from typing import Any

from uwloc.errors import UwlocError
from uwloc.planners.base import LOCALIZE, MOVE


def check_budget(c_hat: float, where: str) -> float:
    """A failure budget in (0, 1), or one clear error naming ``where``."""
    if not 0.0 < c_hat < 1.0:
        raise UwlocError(f"{where}: c must lie in (0, 1), got {c_hat:g}")
    return float(c_hat)


SHIELDS = {"0": "", "1": "budget", "floor": "floor", "lm": "lm"}  # spec value -> mode
RESERVES = {"floor": "floor_ahead", "lm": "floor_lm"}  # mode -> the info key it reserves


def reserve(mode: str, info: dict[str, Any]) -> float:
    """What shield ``mode`` keeps back for the route ahead: ``info[RESERVES[mode]]``, or 0
    for the plain budget shield."""
    key = RESERVES.get(mode)
    return 0.0 if key is None else info_value(info, key, f"shield={mode_spec(mode)}")


def info_value(info: dict[str, Any], key: str, reader: str) -> float:
    """``info[key]`` as a float, or one clear error naming ``reader`` (the spec that reads it)
    and, for ``floor_lm``, the env option that computes it."""
    if key not in info:
        raise UwlocError(f"{reader} reads info[{key!r}], which this env does not give"
                         + (" (run it with floor_lm=true: uwloc eval --env floor_lm=true)"
                            if key == "floor_lm" else ""))
    return float(info[key])


def mode_spec(mode: str) -> str:
    """The spec value of shield ``mode`` (``budget`` -> ``1``)."""
    return next(k for k, v in SHIELDS.items() if v == mode)


def check_env_gives(mode: str, env_config: Any, where: str) -> None:
    """Refuse, before any episode, a shield whose reserve the env config does not compute."""
    if mode == "lm":
        check_floor_lm("shield=lm reserves", env_config, where)


def check_floor_lm(reader: str, env_config: Any, where: str) -> None:
    """Refuse, before any episode, a spec (``reader``: what it does with it) that reads
    ``info["floor_lm"]`` where the env config does not compute it."""
    if env_config is not None and not getattr(env_config, "floor_lm", True):
        raise UwlocError(f"{where}: {reader} info['floor_lm'], which the env computes only "
                         "with floor_lm=true (uwloc eval/rollout --env floor_lm=true)")


def shielded(action: int, p_hat: float, risk_spent: float, c_hat: float, last: int,
             floor: float = 0.0) -> int:
    """``action``, or LOCALIZE where a MOVE would spend more than
    ``c_hat - risk_spent - floor`` (``floor`` 0: the budget left, no reserve)."""
    if action == MOVE and last != LOCALIZE and p_hat > c_hat - risk_spent - floor:
        return LOCALIZE
    return action
