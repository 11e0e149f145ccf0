"""A learning test that can fail: one budget, two corridors whose risk per step differs
ten-fold (drift 0.02 and 0.2, alternating by seed, a family in miniature).

Never localizing fails about 0.04 of the easy corridor's episodes and 0.7 of the hard one's.
An average constraint (P(failure) <= c over the mix) is met by saving on the easy corridor
and overspending on the hard one; the budget-aware agent (budget inputs, the overspend cost:
the budget per episode, Saute-style) must keep c on both. The budget-blind agent, trained on
the same steps, is the contrast (``slow``: at this budget it overspends on the hard corridor
for some seeds and is over-cautious for others; docs/rl.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uwloc.rl.evaluate import evaluate
from uwloc.rl.toy import Corridor, toy_config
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
    """Seed 1 (measured: blind 0.04 / 0.26, aware 0.04 / 0.06); at this budget of steps the
    blind agent is not reliably converged on other seeds, hence ``slow``."""
    blind = per_corridor_failure(BLIND, 1, tmp_path / "blind")
    aware = per_corridor_failure(AWARE, 1, tmp_path / "aware")
    assert max(aware) <= C + 0.07
    assert blind[1] > C + 0.05
