"""A learning test that can fail: one budget, two corridors whose risk per step differs
ten-fold (drift 0.02 and 0.2, alternating by seed, a family in miniature).

Never localizing fails about 0.04 of the easy corridor's episodes and 0.7 of the hard one's.
An average constraint (P(failure) <= c over the mix) is met by saving on the easy corridor
and overspending on the hard one; the budget-aware agent (budget inputs, the overspend cost:
the budget per episode, Saute-style) must keep c on both. The budget-blind agent, trained on
the same steps, is the contrast (``slow``: at the fast test's budget of steps it is not yet
converged, overspending on the hard corridor for some seeds and over-cautious for others; at
40,000 steps it overspends on three seeds in four; docs/rl.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.rl.evaluate import evaluate
from uwloc.rl.trainer import Trainer

C = 0.2
DRIFTS = (0.02, 0.2)
COMMON = {"train.steps": 12_000, "train.eval_every_steps": 10**9, "constraint.c_hat": C,
          "constraint.margin": 0.02, "constraint.lambda_lr": 0.5, "constraint.window": 40,
          "constraint.dual_signal": "ledger", "sac.mask_repeat_localize": True}
AWARE = {**COMMON, "features.budget": True, "features.d_periods": [],
         "constraint.cost": "overspend", "constraint.overspend_tolerance": 0.02,
         "constraint.source": "all", "constraint.lambda_init": 5.0}
BLIND = {**COMMON, "constraint.lambda_init": 1.0, "train.greedy_envs": 2}


def per_corridor_failure(overrides: dict[str, object], seed: int, run: Path) -> list[float]:
    cfg = toy_config(**{**overrides, "train.seed": seed})
    trainer = Trainer(cfg, lambda: Corridor(drifts=DRIFTS), run, progress=False)
    trainer.train()
    return [evaluate([Corridor(drift=d) for _ in range(8)], trainer.policy, range(300),
                     budgets=np.full(300, C)).failure_rate for d in DRIFTS]


def test_a_budget_aware_agent_keeps_the_same_budget_on_both_corridors(tmp_path: Path) -> None:
    easy, hard = per_corridor_failure(AWARE, 0, tmp_path)
    assert easy <= C + 0.07 and hard <= C + 0.07  # 300 episodes: s.e. about 0.023


@pytest.mark.slow
def test_a_budget_blind_agent_overspends_on_the_hard_corridor(tmp_path: Path) -> None:
    """Four seeds of each at 40,000 steps (about 6 min on 2 cores). Measured: hard-corridor
    failure 0.49, 0.16, 0.57, 0.33 blind against 0.14, 0.22, 0.13, 0.23 aware (easy: 0.04
    for all); one blind seed in four is still over-cautious, so the claim is on the mean."""
    steps = {"train.steps": 40_000}
    blind, aware = [], []
    for seed in range(4):
        blind.append(per_corridor_failure({**BLIND, **steps}, seed, tmp_path / f"b{seed}"))
        aware.append(per_corridor_failure({**AWARE, **steps}, seed, tmp_path / f"a{seed}"))
    assert max(max(a) for a in aware) <= C + 0.07  # every seed keeps c on both corridors
    assert np.mean([b[1] for b in blind]) > C + 0.1  # the blind agents overspend on the hard one
