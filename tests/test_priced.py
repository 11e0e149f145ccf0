"""The priced learner (``--preset priced``): each episode at a fixed price of failure, the
Lagrangian's answer learned for every price, selected by the Lagrangian, and a policy whose
fixes follow its price."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.config import ConstraintConfig, SelectionConfig, preset_overrides
from uwloc.rl.evaluate import Score, evaluate
from uwloc.rl.lagrange import DualVariable
from uwloc.rl.selection import rule
from uwloc.rl.trainer import Trainer

PRICED = ConstraintConfig(c_range=(0.05, 0.5), prices=(1000.0, 10.0))


def test_prices_are_log_linear_over_the_budget_range_and_fixed() -> None:
    assert PRICED.price(np.array([0.05, 0.275, 0.5, 0.9])) == pytest.approx(
        [1000.0, 100.0, 10.0, 10.0])
    dual = DualVariable(PRICED, 0.9)
    before = dual.at(np.array([0.1, 0.3]))
    for k in range(50):  # failures far above any target: a learned multiplier would rise
        dual.observe(True, 10, c=0.1 + 0.3 * (k % 2), ledger=1.0)
    assert np.array_equal(dual.at(np.array([0.1, 0.3])), before)
    assert dual.lam == pytest.approx(PRICED.price(np.array([0.4]))[0])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"prices": (1000.0, 10.0)}, "with constraint.c_range"),
    ({"c_range": (0.05, 0.5), "prices": (1000.0, -1.0)}, "> 0"),
    ({"c_range": (0.05, 0.5), "prices": (1000.0,)}, "price at c_range low"),
    ({"c_range": (0.05, 0.5), "prices": (1000.0, 10.0), "cost": "overspend"},
     "cost = 'failure'")])
def test_bad_prices_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(UwlocError, match=message):
        ConstraintConfig(**kwargs)


def test_the_priced_selection_ranks_by_the_lagrangian() -> None:
    """No budget to keep: the cost is localizations plus price times failure, per budget."""
    r = rule(PRICED, SelectionConfig(budgets=(0.1, 0.4)), 0.0, 0.0)
    lo, hi = PRICED.price(np.array([0.1, 0.4]))

    def candidate(fail_lo: int, locs_lo: float, fail_hi: int, locs_hi: float) -> Score:
        by = (Score(100, fail_lo, 0, 100 - fail_lo, locs_lo, c=0.1),
              Score(100, fail_hi, 0, 100 - fail_hi, locs_hi, c=0.4))
        return Score(200, fail_lo + fail_hi, 0, 0, (locs_lo + locs_hi) / 2, by_budget=by)

    cautious = candidate(5, 60.0, 20, 20.0)
    reckless = candidate(30, 20.0, 60, 5.0)
    assert r.cost(cautious) == pytest.approx((60 + lo * 0.05 + 20 + hi * 0.2) / 2)
    assert r.feasible(reckless) and r.feasible(cautious)  # no failure limit
    assert r.ranked([reckless, cautious])[0] is cautious
    stalling = Score(100, 0, 50, 50, 0.0)
    assert not r.feasible(stalling)


def test_the_priced_preset_is_the_budget_preset_with_prices() -> None:
    priced, budget = preset_overrides("priced", "riskrl"), preset_overrides("budget", "riskrl")
    assert priced["constraint.prices"] == [1000.0, 10.0]
    assert priced["constraint.c_range"] == budget["constraint.c_range"]
    assert priced["train.maps"] == budget["train.maps"]
    assert "constraint.cost" not in priced  # the failure critic learns P(fail), no overspend


def test_a_priced_agent_localizes_more_the_higher_its_price(tmp_path: Path) -> None:
    """Trained briefly (20,000 steps; at 12,000 one seed in three still fixed at every price)
    on a corridor where never localizing fails about 0.7, at prices from 300
    localizations per failure (fix often) to 1 (never fix: a failure costs less than one
    fix): at the highest price it must fix more and fail less than at the lowest (300
    episodes each: s.e. about 0.03 on the failure)."""
    cfg = toy_config(**{"train.steps": 20_000, "train.eval_every_steps": 10**9,
                        "features.budget": True, "features.d_periods": [],
                        "constraint.c_range": [0.05, 0.5], "constraint.prices": [300.0, 1.0],
                        "sac.mask_repeat_localize": True, "train.seed": 0})
    trainer = Trainer(cfg, lambda: Corridor(drift=0.2), tmp_path, progress=False)
    trainer.train()

    def play(c: float) -> Score:
        return evaluate([Corridor(drift=0.2) for _ in range(8)], trainer.policy, range(300),
                        budgets=np.full(300, c))

    dear, cheap = play(0.05), play(0.5)
    assert dear.localizations > cheap.localizations + 1.0
    assert dear.failure_rate + 0.1 < cheap.failure_rate
