"""One policy for any budget: c_hat per episode, a multiplier per budget bin, floor-aware
targets and the ledger as the dual's signal."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.config import ConstraintConfig
from uwloc.rl.lagrange import DualVariable
from uwloc.rl.sac import Multiplier
from uwloc.rl.trainer import Trainer

RANGE = ConstraintConfig(c_range=(0.1, 0.5), bins=5, lambda_init=10.0, lambda_lr=0.5,
                         window=200, margin=0.0)


def test_interpolation_weights_and_lambda_between_bins() -> None:
    dual = DualVariable(RANGE, 0.9)
    assert dual.centres.tolist() == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])
    w = dual.weights(np.array([0.1, 0.25, 0.45, 0.05, 0.9]))
    assert w.sum(1) == pytest.approx(np.ones(5))
    assert w[1].tolist() == pytest.approx([0, 0.5, 0.5, 0, 0])
    assert w[3, 0] == 1.0 and w[4, -1] == 1.0  # beyond the range: the end bins
    dual.lams = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    assert dual.at(np.array([0.25, 0.5]))[0] == pytest.approx(15.0)


def test_each_bin_follows_its_own_episodes() -> None:
    """Low budgets violated, high budgets slack: lambda rises at the low end, falls at the
    high end, and the middle bin, touched by no episode, stays where it was."""
    dual = DualVariable(RANGE, 0.9)
    rng = np.random.default_rng(0)
    for _ in range(300):
        c = float(rng.choice([0.1, 0.5]))
        dual.observe(failed=bool(rng.random() < 0.3), length=20, c=c)
    assert dual.lams[0] > 20.0  # 0.3 failing against 0.1
    assert dual.lams[-1] == 0.0  # 0.3 failing against 0.5
    assert dual.lams[2] == 10.0


def test_a_floor_above_the_budget_does_not_drive_lambda_up() -> None:
    """Routes whose floor is 0.3 failing at 0.31 against c = 0.1: with the floor-aware target
    the episodes are on target, without it lambda runs to its maximum."""
    results = {}
    for floor_margin in (None, 0.03):
        cc = ConstraintConfig(c_range=(0.1, 0.5), floor_margin=floor_margin, margin=0.0,
                              lambda_lr=1.0, lambda_max=50.0, dual_signal="ledger")
        dual = DualVariable(cc, 0.9)
        for _ in range(200):
            dual.observe(failed=False, length=20, c=0.1, floor0=0.3, ledger=0.31)
        results[floor_margin] = dual.lams[0]
    assert results[None] == 50.0
    assert results[0.03] < 10.0


def test_ledger_and_failure_signals_and_the_state_round_trip() -> None:
    cc = ConstraintConfig(c_range=(0.1, 0.5), dual_signal="ledger", margin=0.0)
    dual = DualVariable(cc, 0.9)
    dual.observe(failed=True, length=10, c=0.3, ledger=0.3)  # ledger on target: no step
    assert dual.lams == pytest.approx(np.full(5, cc.lambda_init))
    dual.observe(failed=False, length=10, c=0.3, ledger=0.5)
    assert dual.lams[2] > cc.lambda_init
    again = DualVariable(cc, 0.9)
    again.load_state_dict(dual.state_dict())
    assert again.lams.tolist() == dual.lams.tolist() and again.window == dual.window


def test_config_checks() -> None:
    for bad in ({"c_range": (0.5, 0.1)}, {"c_range": (0.0, 0.5)},
                {"c_range": (0.1, 0.5), "margin": 0.2},
                {"c_range": (0.1, 0.5), "mode": "shaped"}, {"dual_signal": "truth"},
                {"bins": 0}, {"floor_margin": -0.1}):
        with pytest.raises(UwlocError, match="constraint"):
            ConstraintConfig(**bad)  # type: ignore[arg-type]


def test_multiplier_per_episode_shapes() -> None:
    assert Multiplier(2.0).per_episode(4).shape == (4, 1)
    lam = Multiplier(torch.tensor([1.0, 2.0, 3.0])).per_episode(3)
    assert lam.shape == (3, 1) and lam[2, 0] == 3.0


def test_training_draws_a_budget_per_episode_reproducibly(tmp_path: Path) -> None:
    over = {"train.steps": 400, "constraint.c_range": [0.1, 0.5], "features.budget": True,
            "features.d_periods": [], "constraint.floor_margin": 0.03,
            "constraint.dual_signal": "ledger"}
    runs = []
    for name in ("a", "b"):
        trainer = Trainer(toy_config(**over), lambda: Corridor(width=2, drift=0.15),
                          tmp_path / name, progress=False)
        trainer.train()
        rows = list(csv.DictReader(open(tmp_path / name / "episodes.csv")))
        runs.append([float(r["c_hat"]) for r in rows])
        assert trainer.counters.updates > 0
        assert len(trainer.dual.lams) == 5
    c = np.array(runs[0])
    assert ((c >= 0.1) & (c <= 0.5)).all() and c.std() > 0.05
    assert runs[0] == runs[1]
