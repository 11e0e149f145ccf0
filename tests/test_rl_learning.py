"""Learning on a tiny budget in the numpy corridor: the constraint must change what is learned.

Never localizing fails ~70 % of corridor episodes; localizing whenever ``p_hat`` > 0.08 fails
~40 % with ~3.9 localizations. With no failure penalty and no constraint the agent learns to
never localize (localizing only costs). The constrained agent starts with lambda = 0, so its
failure rate violates the budget: lambda must rise and the learned greedy policy must fail far
less. Started with a huge lambda it localizes at every step, the budget is slack, and lambda
must fall.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.rl.evaluate import evaluate
from uwloc.rl.trainer import Trainer

BUDGET = {"train.steps": 3000, "train.eval_every_steps": 10**9, "constraint.lambda_lr": 0.5,
          "constraint.window": 20}


def train(algo: str, run_dir: Path, **overrides: object) -> tuple[Trainer, float, float]:
    cfg = toy_config(algo, **{**BUDGET, **overrides}) if algo == "riskrl" else toy_config(
        algo, **{"train.steps": BUDGET["train.steps"], **overrides})
    trainer = Trainer(cfg, lambda: Corridor(reward_fail=0.0), run_dir, progress=False)
    trainer.train()
    result = evaluate([Corridor() for _ in range(8)], trainer.policy, range(400))
    return trainer, result.failure_rate, result.localizations


def lambdas(run_dir: Path) -> np.ndarray:
    return np.array([float(r["lambda"]) for r in csv.DictReader(open(run_dir / "episodes.csv"))])


def test_constraint_violated_lambda_rises_and_the_policy_fails_far_less(tmp_path: Path) -> None:
    _, fail_free, locs_free = train("baserl", tmp_path / "free")
    trainer, fail_c, _ = train("riskrl", tmp_path / "constrained", **{
        "constraint.c_hat": 0.4, "constraint.lambda_init": 0.0})
    assert fail_free > 0.6 and locs_free < 0.5  # it learned that localizing only costs
    assert trainer.dual.lam > 5.0  # violated: lambda rose from 0
    assert fail_c < fail_free - 0.2


def test_constraint_slack_lambda_falls(tmp_path: Path) -> None:
    _, fail, locs = train("riskrl", tmp_path, **{
        "constraint.c_hat": 0.4, "constraint.lambda_init": 100.0,
        "constraint.lambda_max": 200.0, "constraint.source": "all"})
    lam = lambdas(tmp_path)
    assert fail < 0.1 and locs > 5  # with lambda ~100 every risk is worth a fix
    assert lam[-1] < lam.max() - 3.0  # the budget is slack: lambda is on its way down
