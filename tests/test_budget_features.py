"""The budget-aware inputs: bounded on any route, and the tracker's ledger is the env's."""

from __future__ import annotations

import numpy as np
import pytest
from toy import Corridor  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.config import BUDGET_INPUTS, FeatureConfig
from uwloc.rl.features import FeatureTracker, observation

BUDGET = FeatureConfig(budget=True, d_periods=())
BOUNDS = {"p_hat": (0, 10), "d_hat": (0, 1), "moves_since_fix": (0, 1),
          "risk_since_fix": (0, 10), "c_hat": (0, 10), "budget_left": (-5, 5),
          "floor_ahead": (0, 10), "slack": (-5, 5)}


def test_budget_inputs_stay_bounded_on_a_300_step_route_and_past_the_budget() -> None:
    rng = np.random.default_rng(0)
    n, steps = 16, 300
    tracker = FeatureTracker(BUDGET, n)
    tracker.set_budget(slice(None), rng.uniform(0.05, 0.5, n))
    seen = []
    for t in range(steps):
        # risky moves, a route up to 300 steps long, a floor far above any budget
        obs = np.stack([rng.uniform(0, 0.3, n), np.full(n, 300.0 - t),
                        rng.uniform(0, 2.0, n)], axis=1)
        seen.append(tracker.features(obs))
        tracker.observe_action(obs, (rng.random(n) < 0.05).astype(int))
    x = np.concatenate(seen)
    assert x.shape[1] == BUDGET.dim == len(BUDGET_INPUTS)
    assert (tracker.spent > 1.0).all()  # spent far beyond every c
    for k, name in enumerate(BUDGET_INPUTS):
        low, high = BOUNDS[name]
        assert low <= x[:, k].min() and x[:, k].max() <= high, name
    # and the clipped columns are hit, not merely never reached
    assert x[:, BUDGET_INPUTS.index("budget_left")].min() == -5.0
    assert x[:, BUDGET_INPUTS.index("d_hat")].max() > 0.8


def test_the_trackers_ledger_is_the_envs_risk_spent_on_a_long_corridor() -> None:
    env = Corridor(length=300, width=2, drift=0.05, max_steps=1000)
    obs, info = env.reset(seed=3)
    tracker = FeatureTracker(BUDGET, 1)
    tracker.set_budget(0, 0.2)
    rng = np.random.default_rng(1)
    steps = 0
    while True:
        x = observation(obs, info, BUDGET)
        assert tracker.features(x).shape == (1, BUDGET.dim)
        a = int(rng.random() < 0.1)
        tracker.observe_action(x, np.array([a]))
        obs, _, terminated, truncated, info = env.step(a)
        steps += 1
        assert tracker.spent[0] == pytest.approx(info["risk_spent"], rel=1e-5, abs=1e-6)
        if terminated or truncated:
            break
    assert steps > 20 and info["risk_spent"] > 0


def test_budget_inputs_need_the_floor_and_the_budget() -> None:
    with pytest.raises(KeyError, match="floor_ahead"):
        observation(np.zeros(2), {}, BUDGET)
    with pytest.raises(ValueError, match="set_budget"):
        FeatureTracker(BUDGET, 1).features(np.zeros((1, 3)))
    with pytest.raises(UwlocError, match=r"features\.d_periods"):
        FeatureConfig(budget=True)  # the default Fourier periods are route-specific
    assert FeatureConfig().dim == 14 and FeatureConfig().obs_dim == 2  # shipped set unchanged


def test_the_trackers_ledger_is_the_envs_risk_spent_on_train() -> None:
    from uwloc.sim.env import LocalizeEnv

    env = LocalizeEnv(map="train", n_particles=50)
    obs, info = env.reset(seed=5)
    tracker = FeatureTracker(BUDGET, 1)
    tracker.set_budget(0, 0.4)
    for t in range(40):
        x = observation(obs, info, BUDGET)
        assert np.isfinite(tracker.features(x)).all()
        a = int(t % 7 == 6)
        tracker.observe_action(x, np.array([a]))
        obs, _, terminated, truncated, info = env.step(a)
        assert tracker.spent[0] == pytest.approx(info["risk_spent"], rel=1e-5, abs=1e-7)
        if terminated or truncated:
            break
