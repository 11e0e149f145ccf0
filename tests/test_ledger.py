"""The risk ledger: ``risk_spent`` sums the p_hat seen before each move, its mean predicts the
failure rate (optional stopping), and evaluation reports it beside each map's floor."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uwloc.cli import main
from uwloc.eval.metrics import ledger, with_floor
from uwloc.eval.rollout import run_episodes
from uwloc.eval.table import constraint_text, ledger_text
from uwloc.planners.base import make_planner, parse_args
from uwloc.planners.heuristics import BudgetPacing
from uwloc.sim.env import LOCALIZE, MOVE, LocalizeEnv
from uwloc.stats import wilson_interval


def test_risk_spent_adds_the_seen_p_hat_on_moves_only(train_env):
    obs, info = train_env.reset(seed=3)
    assert info["risk_spent"] == 0.0
    rng = np.random.default_rng(0)
    spent = 0.0
    done = False
    while not done:
        action = LOCALIZE if rng.random() < 0.3 else MOVE
        if action == MOVE:
            spent += float(obs[0])
        before = info["risk_spent"]
        obs, _, term, trunc, info = train_env.step(action)
        done = term or trunc
        assert info["risk_spent"] >= before
        if action == LOCALIZE:
            assert info["risk_spent"] == before
        assert info["risk_spent"] == pytest.approx(spent, abs=1e-9)


@pytest.mark.parametrize("spec", ["tp:0.02", "m3xl"])
def test_mean_risk_spent_lies_in_the_failure_rate_interval(spec):
    env = LocalizeEnv(map="train", n_particles=100)
    results = run_episodes(env, make_planner(spec, env=env), range(300), progress=False)
    failures = sum(bool(r.failure) for r in results)
    lo, hi = wilson_interval(failures, len(results))
    predicted = float(np.mean([r.risk_spent for r in results]))
    assert lo <= predicted <= hi, (spec, predicted, failures / len(results))
    assert ledger([r.risk_spent for r in results],
                  [bool(r.failure) for r in results])["ledger_flag"] == "ok"


def test_ledger_flags_a_prediction_far_from_the_outcomes():
    failed = [True] * 30 + [False] * 70
    assert ledger([0.3] * 100, failed)["ledger_flag"] == "ok"
    off = ledger([0.05] * 100, failed)
    assert off["ledger_flag"] == "disagree" and off["ledger_gap"] == pytest.approx(0.25)
    assert ledger_text({"predicted_failure_rate": 0.05, "ledger_flag": "disagree"}) == "0.05 !"


def test_budget_below_the_floor_is_marked_infeasible():
    def agg(spec: str, rate: float, c_hat: float) -> dict:
        return {"setting": "m", "spec": spec, "failure_rate": rate, "c_hat": c_hat,
                "failure_ci95": [rate - 0.05, rate + 0.05], "constraint_verdict": "violated",
                "constraint_confidence": 0.0}

    marked = with_floor([agg("tp:0.02", 0.3, 0.1), agg("static:1", 0.24, 0.1)])
    assert [a["budget_feasible"] for a in marked] == [False, False]
    assert marked[0]["floor_failure_rate"] == 0.24
    assert "infeasible (floor 0.24)" in constraint_text(marked[0])
    fine = with_floor([agg("tp:0.02", 0.3, 0.4), agg("static:1", 0.24, 0.4)])
    assert fine[0]["budget_feasible"] is True
    assert "infeasible" not in constraint_text(fine[0])
    alone = with_floor([agg("tp:0.02", 0.3, 0.1)])
    assert alone[0]["budget_feasible"] is None


def test_eval_reports_floor_and_ledger_and_can_skip_the_floor(tmp_path, capsys):
    base = ["eval", "--maps", "train", "--planners", "tp:0.05", "--episodes", "4",
            "--particles", "30", "--workers", "1", "--quiet", "--record-episodes", "none",
            "--no-plots", "--c-hat", "0.01"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    printed = capsys.readouterr().out
    assert "ledger" in printed and "static:1" in printed
    doc = json.loads((tmp_path / "a" / "results.json").read_text())
    tp, floor = doc["aggregates"]
    assert floor["spec"] == "static:1" and tp["floor_failure_rate"] == floor["failure_rate"]
    assert 0.0 <= tp["predicted_failure_rate"] <= 1.0 and tp["ledger_flag"] in ("ok", "disagree")
    assert all("risk_spent" in e for e in doc["episodes"])
    assert main([*base, "--no-floor", "--out", str(tmp_path / "b")]) == 0
    doc = json.loads((tmp_path / "b" / "results.json").read_text())
    assert [a["spec"] for a in doc["aggregates"]] == ["tp:0.05"]
    assert doc["aggregates"][0]["budget_feasible"] is None


def test_budget_pacing_spec_threshold_and_ledger(train_env):
    assert parse_args("2,c=0.2", "bp") == (["2"], {"c": "0.2"})
    bp = make_planner("bp:2,c=0.2")
    assert isinstance(bp, BudgetPacing) and (bp.share, bp.c_hat) == (2.0, 0.2)
    assert make_planner("bp").name == "bp:2,c=0.4"
    for bad in ("bp:0", "bp:2,c=3", "bp:2,x=1", "bp:c=0.1,2", "bp:lots"):
        with pytest.raises(ValueError):
            make_planner(bad)
    # threshold: share times the budget left per step to go
    bp.reset()
    assert bp.threshold(40.0) == pytest.approx(2 * 0.2 / 40)
    # its own sum of seen p_hat is the env's ledger, and it never localizes twice in a row
    obs, info = train_env.reset(seed=1)
    bp.reset(1)
    last = MOVE
    done = False
    while not done:
        action = bp.act(obs, info)
        assert not (action == LOCALIZE and last == LOCALIZE)
        last = action
        obs, _, term, trunc, info = train_env.step(action)
        done = term or trunc
        assert bp.spent == pytest.approx(info["risk_spent"], abs=1e-6)
