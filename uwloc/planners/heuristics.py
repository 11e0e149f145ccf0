"""Heuristic planners from the paper's baselines, plus never/always references.

(M2x,L) and (M3x,L) move twice (three times) and then localize, repeatedly. The threshold
planner (TP) localizes when the predicted collision probability ``p_hat`` exceeds a threshold;
it never localizes twice in a row, since a second fix right after the first adds nothing to an
exact fix and would otherwise loop forever next to a rock.

The budget-pacing planner (BP, ``bp:K`` or ``bp:K,c=C``) is the threshold planner with a
moving threshold: it localizes when ``p_hat`` exceeds ``K`` times the budget left per step to
go, ``K * (c_hat - risk_spent) / d_hat``, never twice in a row. ``risk_spent`` is the ledger,
the sum of the ``p_hat`` it saw before each of its moves, whose expectation is the episode's
failure probability (optional stopping); so it spends the budget on purpose instead of holding
one threshold everywhere. ``K`` > 1 spends early (the last steps are rarely the riskiest);
``c`` defaults to the paper's budget 0.4. It is the baseline a budget-aware learner must beat.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from uwloc.errors import UwlocError
from uwloc.planners.base import LOCALIZE, MOVE, parse_args, register


class Constant:
    """``never`` (MOVE at every step) and ``always`` (LOCALIZE at every step): the references."""

    acts_on_observations: ClassVar[bool] = True  # batches as Replicas

    def __init__(self, action: int, name: str) -> None:
        self.action, self.name = action, name

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        return self.action


class Static:
    """(Mk x, L): ``moves`` moves, then one localization, repeated."""

    acts_on_observations: ClassVar[bool] = True  # batches as Replicas

    def __init__(self, moves: int) -> None:
        if moves < 1:
            raise UwlocError(f"static planner needs at least one move per cycle, got {moves}")
        self.moves = moves
        self.name = f"m{moves}xl"
        self._since = 0

    def reset(self, seed: int | None = None) -> None:
        self._since = 0

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        if self._since >= self.moves:
            self._since = 0
            return LOCALIZE
        self._since += 1
        return MOVE


class Threshold:
    """TP: localize when ``p_hat`` > ``threshold`` (not twice in a row)."""

    acts_on_observations: ClassVar[bool] = True  # batches as Replicas

    def __init__(self, threshold: float) -> None:
        if not 0.0 <= threshold <= 1.0:
            raise UwlocError(f"threshold planner needs a threshold in [0, 1], got {threshold}")
        self.threshold = threshold
        self.name = f"tp:{threshold:g}"
        self._last = MOVE

    def reset(self, seed: int | None = None) -> None:
        self._last = MOVE

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        action = LOCALIZE if obs[0] > self.threshold and self._last != LOCALIZE else MOVE
        self._last = action
        return action


class BudgetPacing:
    """BP: localize when ``p_hat`` > ``share * (c_hat - risk_spent) / d_hat`` (not twice in a
    row); ``risk_spent`` sums the ``p_hat`` seen before each move, from the observations alone."""

    acts_on_observations: ClassVar[bool] = True  # batches as Replicas

    def __init__(self, share: float, c_hat: float = 0.4) -> None:
        if not share > 0:
            raise UwlocError(f"budget-pacing planner needs a positive share K, got {share}")
        if not 0.0 <= c_hat <= 1.0:
            raise UwlocError(f"budget-pacing planner needs c in [0, 1], got {c_hat}")
        self.share = share
        self.c_hat = c_hat
        self.name = f"bp:{share:g},c={c_hat:g}"
        self.spent = 0.0
        self._last = MOVE

    def reset(self, seed: int | None = None) -> None:
        self.spent = 0.0
        self._last = MOVE

    def threshold(self, d_hat: float) -> float:
        """The ``p_hat`` above which it localizes, given ``d_hat`` steps to go."""
        return self.share * max(self.c_hat - self.spent, 0.0) / max(float(d_hat), 1.0)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        p_hat = float(obs[0])
        if p_hat > self.threshold(obs[1]) and self._last != LOCALIZE:
            action = LOCALIZE
        else:
            action = MOVE
            self.spent += p_hat
        self._last = action
        return action


def _number(arg: str | None, default: float, where: str) -> float:
    if arg is None:
        return default
    try:
        return float(arg)
    except ValueError:
        raise UwlocError(f"{where}: expected a number, got {arg!r}") from None


@register("never")
def _never(arg: str | None, ctx: dict[str, Any]) -> Constant:
    return Constant(MOVE, "never")


@register("always")
def _always(arg: str | None, ctx: dict[str, Any]) -> Constant:
    return Constant(LOCALIZE, "always")


@register("m2xl")
def _m2xl(arg: str | None, ctx: dict[str, Any]) -> Static:
    return Static(2)


@register("m3xl")
def _m3xl(arg: str | None, ctx: dict[str, Any]) -> Static:
    return Static(3)


@register("static")
def _static(arg: str | None, ctx: dict[str, Any]) -> Static:
    return Static(int(_number(arg, 3, "static:K")))


@register("tp")
def _tp(arg: str | None, ctx: dict[str, Any]) -> Threshold:
    return Threshold(_number(arg, 0.1, "tp:THRESHOLD"))


@register("bp")
def _bp(arg: str | None, ctx: dict[str, Any]) -> BudgetPacing:
    where = "bp:K[,c=C]"
    positional, keywords = parse_args(arg, where)
    unknown = sorted(set(keywords) - {"c"})
    if len(positional) > 1 or unknown:
        raise UwlocError(f"{where}: takes one share K and optionally c=BUDGET, got {arg!r}")
    share = _number(positional[0] if positional else None, 2.0, where)
    # no c in the spec: the budget of the run (``uwloc eval --c-hat``), else 0.4
    default_c = float(ctx.get("c_hat") or 0.4)
    return BudgetPacing(share, _number(keywords.get("c"), default_c, f"{where} c"))
