"""BaseRL stalls: where fixes are exact a second LOCALIZE in a row is masked, in acting and in
the losses."""

from __future__ import annotations

import numpy as np
import torch
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.rl.collect import collect
from uwloc.rl.config import ConstraintConfig, NetConfig, SACConfig
from uwloc.rl.sac import DiscreteSAC, policy_terms


def test_a_masked_policy_never_localizes_twice_in_a_row() -> None:
    net = NetConfig(obs_embed=8, action_embed=4, lstm_hidden=8, actor_layers=(8,),
                    critic_layers=(8,))
    cfg = toy_config("baserl", **{"sac.mask_repeat_localize": True})
    # an actor that localizes 95 % of the time: unmasked it would repeat fixes constantly
    agent = DiscreteSAC(cfg.features.dim, net,
                        SACConfig(init_localize_prob=0.95, mask_repeat_localize=True),
                        ConstraintConfig(mode="none"))
    policy = agent.policy(cfg.features)
    rng = np.random.default_rng(0)
    for greedy in (True, False):
        eps = collect([Corridor() for _ in range(4)], range(8), policy,
                      np.full(8, greedy), rng, max_steps=40)
        for ep in eps:
            a = ep.actions
            assert a.sum() > 3  # it does localize
            assert not ((a[1:] == 1) & (a[:-1] == 1)).any()


def test_the_losses_ignore_the_masked_action() -> None:
    logits = torch.tensor([[[0.0, 5.0], [0.0, 5.0], [1.0, -1.0]]])  # (1, 3, 2)
    prev = torch.tensor([[[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])  # LOCALIZE before step 1
    pi, logp, allowed = policy_terms(logits, prev, mask_repeat=True)
    assert allowed[0, 1].tolist() == [True, False]
    assert pi[0, 1].tolist() == [1.0, 0.0] and logp[0, 1].tolist() == [0.0, 0.0]
    # the soft value at a masked step is Q(MOVE), whatever Q(LOCALIZE) says
    q = torch.tensor([[[1.0, 2.0], [3.0, 1e6], [0.0, 0.0]]])
    v = (pi * (q - 0.1 * logp)).sum(-1)
    assert v[0, 1] == 3.0 and torch.isfinite(v).all()
    # and the unmasked steps are untouched
    pi0, _, _ = policy_terms(logits, prev, mask_repeat=False)
    assert torch.allclose(pi[0, [0, 2]], pi0[0, [0, 2]])
    # gradients through the masked action are zero
    logits.requires_grad_(True)
    pi, logp, _ = policy_terms(logits, prev, mask_repeat=True)
    (pi * (0.1 * logp - q)).sum().backward()
    assert logits.grad is not None and logits.grad[0, 1].abs().max() == 0.0


def test_a_masked_run_trains(tmp_path) -> None:
    from uwloc.rl.trainer import Trainer

    cfg = toy_config("baserl", **{"train.steps": 400, "sac.mask_repeat_localize": True})
    trainer = Trainer(cfg, Corridor, tmp_path, progress=False)
    trainer.train()
    assert trainer.counters.updates > 0 and trainer.agent.all_finite()
    assert trainer.policy.mask_repeat_localize
