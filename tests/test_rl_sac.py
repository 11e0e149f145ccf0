"""The learner's moving parts: temperature tuning, the non-finite guard, lambda's dual ascent."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.rl.config import ConstraintConfig, FeatureConfig, NetConfig, SACConfig
from uwloc.rl.lagrange import DualVariable
from uwloc.rl.replay import EpisodeReplay
from uwloc.rl.sac import DiscreteSAC, Multiplier, NonFiniteError
from uwloc.rl.trainer import Trainer

NET = NetConfig(obs_embed=8, action_embed=4, lstm_hidden=8, actor_layers=(16,),
                critic_layers=(16,))


def corridor_replay(episodes: int = 40) -> EpisodeReplay:
    """Episodes of a random policy in the corridor, through the real collector."""
    from uwloc.rl.collect import collect

    torch.manual_seed(0)
    cfg = toy_config()
    agent = DiscreteSAC(cfg.features.dim, NET, replace(cfg.sac, init_localize_prob=0.3),
                        cfg.constraint)
    envs = [Corridor() for _ in range(4)]
    eps = collect(envs, list(range(episodes)), agent.policy(cfg.features),
                  np.zeros(episodes, bool), np.random.default_rng(0))
    replay = EpisodeReplay(episodes, 60, cfg.features.dim)
    for ep in eps:
        replay.add(ep)
    return replay


def agent_with(ratio: float, localize_prob: float = 0.5, lr: float = 3e-3) -> DiscreteSAC:
    torch.manual_seed(1)
    return DiscreteSAC(FeatureConfig().dim, NET,
                       SACConfig(lr=lr, target_entropy_ratio=ratio,
                                 init_localize_prob=localize_prob), ConstraintConfig())


def test_temperature_moves_towards_the_target_entropy() -> None:
    replay = corridor_replay()
    batch = replay.sample(16, np.random.default_rng(0))
    # a near-uniform policy (entropy ~ log 2 > target): alpha must fall
    uniform = agent_with(0.5, 0.5)
    a0 = uniform.alpha
    uniform.update(batch, Multiplier(1.0))
    assert uniform.alpha < a0
    # a near-deterministic policy (entropy ~ 0 < target): alpha must rise
    sure = agent_with(0.5, 0.01)
    a0 = sure.alpha
    sure.update(batch, Multiplier(1.0))
    assert sure.alpha > a0


def test_temperature_settles_at_the_target_entropy_with_table_i_ratios() -> None:
    """The tuned temperature neither blows up nor leaves the policy deterministic.

    Early on the critic's advantage makes the actor nearly deterministic faster than Adam can
    raise log alpha (a fixed-size step per update); the controller must then bring the entropy
    back to ratio * log 2 and hold it there, with alpha finite and bounded.
    """
    replay = corridor_replay()
    rng = np.random.default_rng(0)
    for ratio in (0.25, 0.5):
        agent = agent_with(ratio, 0.3)
        entropies, alphas = [], []
        for _ in range(1000):
            m = agent.update(replay.sample(8, rng), Multiplier(2.0))
            entropies.append(m["entropy"])
            alphas.append(m["alpha"])
        target = ratio * math.log(2)
        assert 0.6 * target < np.mean(entropies[-200:]) < 1.4 * target
        assert 1e-2 < min(alphas) and max(alphas) < 10 * alphas[0]


def test_nan_loss_is_reported_and_changes_nothing() -> None:
    replay = corridor_replay(8)
    batch = replay.sample(4, np.random.default_rng(0))
    batch.rewards[0, 0] = float("nan")
    agent = agent_with(0.5)
    before = [p.clone() for m in agent.modules().values() for p in m.parameters()]
    alpha = agent.alpha
    with pytest.raises(NonFiniteError, match="non-finite loss"):
        agent.update(batch, Multiplier(1.0))
    after = [p for m in agent.modules().values() for p in m.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert agent.alpha == alpha


def test_lambda_rises_when_violated_falls_when_slack_and_stays_non_negative() -> None:
    cfg = ConstraintConfig(c_hat=0.4, margin=0.05, lambda_init=5.0, lambda_lr=0.5, window=20)
    dual = DualVariable(cfg, gamma=0.9)
    rng = np.random.default_rng(0)
    for _ in range(100):
        dual.observe(bool(rng.random() < 0.8), 30)
    high = dual.lam
    assert high > 5.0 + 10
    for _ in range(400):
        dual.observe(bool(rng.random() < 0.05), 30)
    assert dual.lam < high and dual.lam == 0.0


def test_shaped_threshold_is_the_failure_budget_when_failures_happen_at_t() -> None:
    """U >= c  <=>  P(fail) <= c_hat when every failure happens at step T (the approximation)."""
    cfg = ConstraintConfig(mode="shaped", c_hat=0.4, margin=0.0, window=100)
    gamma = 0.9
    for rate in (0.3, 0.5):
        dual = DualVariable(cfg, gamma)
        fails = int(rate * 100)
        for i in range(100):
            dual.observe(i < fails, 26)  # failures on step 25
        survival = (1 - rate * gamma**25) / (1 - gamma)  # E[sum_t gamma^t I(alive_t)]
        assert dual.horizon == 25
        assert (survival >= dual.threshold) == (rate <= 0.4)
        assert dual.violations() == pytest.approx([rate - 0.4])  # one bin: c_hat


def test_trainer_feeds_lambda_from_greedy_episodes_only(tmp_path) -> None:  # type: ignore[no-untyped-def]
    trainer = Trainer(toy_config(**{"train.steps": 300}), Corridor, tmp_path, progress=False)
    trainer.train()
    greedy_episodes = trainer.counters.episodes // trainer.config.train.n_envs
    assert len(trainer.dual.window) == min(greedy_episodes, trainer.config.constraint.window)


def test_configs_saved_before_the_current_schema_are_refused_naming_the_commit() -> None:
    """Removed options, selection fields under ``train`` or a missing field: one error that
    names the fields and the last commit that reads such a config."""
    from uwloc.config import to_dict
    from uwloc.rl.config import OLD_SCHEMA_COMMIT, riskrl_config, run_config_from_dict

    current = to_dict(riskrl_config())
    assert run_config_from_dict(current) == riskrl_config()
    removed = to_dict(riskrl_config())
    removed["sac"]["policy_tau"] = None
    moved = to_dict(riskrl_config())
    moved["train"]["final_margin"] = moved.pop("selection")["margin"]
    missing = to_dict(riskrl_config())
    del missing["features"]["d_periods"]
    for old, field in ((removed, "sac.policy_tau"), (moved, "train.final_margin"),
                       (missing, "features.d_periods")):
        with pytest.raises(UwlocError, match=f"{field}.*commit {OLD_SCHEMA_COMMIT}"):
            run_config_from_dict(old)
    with pytest.raises(TypeError, match="reward_target"):
        SACConfig(reward_target="mixed")  # type: ignore[call-arg]
