"""``riskrl:c=...,shield=1``: parsing, range errors, budgets from the spec or the context, and
the shield committed to the policy's memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.planners.base import LOCALIZE, MOVE, make_planner
from uwloc.planners.rl_policy import RLPlanner, Spec, parse_spec
from uwloc.rl.sac import DiscreteSAC
from uwloc.rl.trainer import Trainer


def test_spec_parsing() -> None:
    assert parse_spec("riskrl", None) == Spec(None, None, "", False, None)
    assert parse_spec("riskrl", "paper") == Spec("paper", None, "", False, None)
    assert parse_spec("riskrl", "c=0.2") == Spec(None, 0.2, "", False, None)
    assert parse_spec("riskrl", "name=paper,c=0.3") == Spec("paper", 0.3, "", False, None)
    assert parse_spec("riskrl", "c=0.2,shield=1") == Spec(None, 0.2, "budget", False, None)
    assert parse_spec("riskrl", "c=0.2,shield=floor") == Spec(None, 0.2, "floor", False, None)
    assert parse_spec("riskrl", "c=0.2,skip=0.002") == Spec(None, 0.2, "", False, None, None,
                                                            0.002)


@pytest.mark.parametrize(("arg", "message"), [
    ("c=0", "c must lie in"), ("c=1.5", "c must lie in"), ("c=-0.1", "c must lie in"),
    ("c=abc", "c must be a number"), ("budget=0.2", "unknown key 'budget'"),
    ("shield=2", "shield must be 0, 1, floor or lm"), ("c=0.2,shield", "key=value"),
    ("skip=1", "skip must lie in"), ("skip=-0.1", "skip must lie in"),
    ("skip=x", "skip must be a number")])
def test_spec_errors_are_one_line(arg: str, message: str) -> None:
    with pytest.raises(UwlocError, match=message) as err:
        make_planner(f"riskrl:{arg}")
    assert "\n" not in str(err.value)


def test_a_budget_blind_shipped_policy_takes_c_only_with_the_shield() -> None:
    """``riskrl:paper`` (the paper's inputs) knows no budget; the shipped ``riskrl`` does."""
    with pytest.raises(UwlocError, match="budget-blind"):
        make_planner("riskrl:name=paper,c=0.2")
    plain = make_planner("riskrl:paper", c_hat=0.3)  # the context's c_hat: ignored
    assert isinstance(plain, RLPlanner) and plain.c_hat is None and not plain.shield
    shielded = make_planner("riskrl:name=paper,c=0.2,shield=1")
    assert isinstance(shielded, RLPlanner) and shielded.c_hat == 0.2
    assert shielded.shield == "budget"
    aware = make_planner("riskrl", c_hat=0.3)
    assert isinstance(aware, RLPlanner) and aware.c_hat == 0.3 and not aware.shield
    assert make_planner("riskrl").c_hat == 0.4  # type: ignore[attr-defined]
    from_context = make_planner("baserl:shield=1", c_hat=0.3)
    assert isinstance(from_context, RLPlanner) and from_context.c_hat == 0.3
    with pytest.raises(UwlocError, match="c must lie in"):
        make_planner("riskrl", c_hat=1.2)


@pytest.fixture(scope="module")
def budget_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("budget")
    cfg = toy_config(**{"train.steps": 200, "features.budget": True, "features.d_periods": [],
                        "constraint.c_range": [0.05, 0.5]})
    Trainer(cfg, Corridor, run, progress=False).train()
    return run / "final.pt"


def test_a_budget_aware_policy_takes_c_from_the_spec_or_the_context(budget_policy: Path
                                                                     ) -> None:
    assert make_planner(str(budget_policy)).c_hat == 0.4  # type: ignore[attr-defined]
    assert make_planner(str(budget_policy), c_hat=0.1).c_hat == 0.1  # type: ignore[attr-defined]
    planner = make_planner(f"rl:{budget_policy}", c_hat=0.25)
    assert isinstance(planner, RLPlanner) and planner.c_hat == 0.25
    env = Corridor()
    obs, info = env.reset(seed=0)
    planner.reset(0)
    assert planner.act(obs, info) in (MOVE, LOCALIZE)
    assert planner._state is not None and planner._state.tracker.c_hat[0] == np.float32(0.25)


def test_once_the_budget_is_spent_the_shield_localizes_before_every_move() -> None:
    """A policy that never localizes, shielded at c = 0.05 in a corridor where every move
    risks 0.1: the first move already overspends, so from then on every MOVE comes right after
    a LOCALIZE and no LOCALIZE follows a LOCALIZE; the policy's memory holds the shielded
    actions and its ledger is the env's."""
    cfg = toy_config(**{"sac.init_localize_prob": 0.01})
    agent = DiscreteSAC(cfg.features.dim, cfg.net, cfg.sac, cfg.constraint)
    planner = RLPlanner(agent.policy(cfg.features), "never", c_hat=0.05, shield="budget")
    env = Corridor(width=0, drift=0.05, length=20)
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        planner.reset(seed)
        actions = []
        while True:
            a = planner.act(obs, info)
            actions.append(a)
            assert planner._state is not None
            assert planner._state.prev_actions[0, a] == 1.0  # what was done is remembered
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        assert planner._state.tracker.spent[0] == pytest.approx(info["risk_spent"])
        a = np.array(actions)
        assert a[0] == LOCALIZE  # 0.1 > 0.05 left
        assert not ((a[1:] == LOCALIZE) & (a[:-1] == LOCALIZE)).any()
        moves = np.flatnonzero(a == MOVE)
        assert len(moves) and (a[moves - 1] == LOCALIZE).all()
    unshielded = RLPlanner(agent.policy(cfg.features), "never")
    obs, info = env.reset(seed=0)
    unshielded.reset(0)
    assert unshielded.act(obs, info) == MOVE


def test_skip_takes_no_fix_before_a_move_that_risks_at_most_it() -> None:
    """``skip=S``: no LOCALIZE before a move whose ``p_hat`` is at most S, whether the policy,
    the spent budget's shield or the split's floor play asks for it; above S each acts as
    without it, alone and batched."""
    from uwloc.planners.budget_split import BudgetSplit

    env = Corridor(width=0, drift=0.05, length=20)
    obs, info = env.reset(seed=0)

    def at(p_hat: float) -> np.ndarray:
        o = obs.copy()
        o[0] = p_hat
        return o

    eager_cfg = toy_config(**{"sac.init_localize_prob": 0.99})
    eager = DiscreteSAC(eager_cfg.features.dim, eager_cfg.net, eager_cfg.sac,
                        eager_cfg.constraint).policy(eager_cfg.features)
    for skip, expected in ((None, [LOCALIZE, LOCALIZE]), (0.002, [MOVE, MOVE])):
        planner = RLPlanner(eager, "eager", skip=skip)
        planner.reset(0)
        assert [planner.act(at(p), info) for p in (0.0, 0.001)] == expected
        assert planner.act(at(0.01), info) == LOCALIZE  # above skip: the policy's own call
        batch = planner.batch(2)
        batch.reset([0, 1], [0, 1])
        assert batch.act([0, 1], np.stack([at(0.0), at(0.01)]), [info, info]).tolist() == [
            expected[0], LOCALIZE]
    cfg = toy_config(**{"sac.init_localize_prob": 0.01, "features.budget": True,
                        "features.d_periods": [], "constraint.c_range": [0.05, 0.5]})
    never = DiscreteSAC(cfg.features.dim, cfg.net, cfg.sac, cfg.constraint).policy(cfg.features)
    spent = {**info, "risk_spent": 0.2}  # c 0.05 long gone: the shield wants a fix every time
    planner = RLPlanner(never, "shielded", c_hat=0.05, shield="budget", skip=0.002)
    planner.reset(0)
    assert [planner.act(at(p), spent) for p in (0.0, 0.01, 0.01, 0.001, 0.01)] == [
        MOVE, LOCALIZE, MOVE, MOVE, LOCALIZE]
    # a route with nothing above its floor: the floor play skips the fixes that buy nothing
    hard = {**info, "floor_ahead": 0.0, "floor_lm": 0.3}
    split = BudgetSplit(0.2, 0.1, np.array([0.0, 0.3]))
    for skip, expected in ((None, [MOVE, LOCALIZE, MOVE, LOCALIZE, MOVE]),
                           (0.002, [MOVE, LOCALIZE, MOVE, MOVE, LOCALIZE])):
        planner = RLPlanner(never, "split", c_hat=0.2, shield="lm", split=split, skip=skip)
        planner.reset(0)
        assert [planner.act(at(p), hard) for p in (0.05, 0.05, 0.0, 0.0, 0.05)] == expected


def test_the_floor_shield_reserves_what_the_route_will_cost() -> None:
    """Reserving the floor: a move that the budget left would allow is refused when the
    route's unavoidable risk ahead takes that budget; with no floor it is the plain shield."""
    from uwloc.planners.shield import shielded

    # c 0.2, nothing spent: p_hat 0.05 fits the budget, not the budget less a 0.18 floor
    assert shielded(MOVE, 0.05, 0.0, 0.2, MOVE) == MOVE
    assert shielded(MOVE, 0.05, 0.0, 0.2, MOVE, floor=0.18) == LOCALIZE
    assert shielded(MOVE, 0.05, 0.0, 0.2, LOCALIZE, floor=0.18) == MOVE  # never twice
    # a floor above the budget: localize before every move from the start, even at p_hat 0
    assert shielded(MOVE, 0.0, 0.0, 0.1, MOVE, floor=0.3) == LOCALIZE
    assert shielded(LOCALIZE, 0.0, 0.0, 0.1, MOVE, floor=0.3) == LOCALIZE
