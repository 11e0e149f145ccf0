"""Acting with a recurrent actor: ``predict(obs, state, episode_start, deterministic)``.

In the style of Stable-Baselines3's recurrent policies: the caller keeps the returned state and
passes it back with ``episode_start`` flags, which reset the LSTM state, the previous action
and the feature counters of the episodes that start now. Works for one env or a batch of them
(training steps several envs together so the forward pass is batched).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from uwloc.rl.config import FeatureConfig, NetConfig
from uwloc.rl.features import FeatureTracker
from uwloc.rl.networks import N_ACTIONS, RecurrentNet, ThresholdActor


@dataclass
class PolicyState:
    """What a recurrent policy remembers between steps, for ``n`` episodes."""

    hidden: tuple[torch.Tensor, torch.Tensor]  # (1, n, H) each
    prev_actions: torch.Tensor  # (n, 2) one-hot, zeros before the first action
    tracker: FeatureTracker


def init_actor_bias(actor: RecurrentNet, localize_prob: float) -> None:
    """Start near a constant policy that localizes with ``localize_prob`` (docs/rl.md); a
    :class:`ThresholdActor` near a fixed threshold on ``p_hat`` instead."""
    if isinstance(actor, ThresholdActor):
        actor.init_threshold()
        return
    last = actor.heads[0][-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.mul_(0.01)
        last.bias.copy_(torch.tensor([np.log1p(-localize_prob), np.log(localize_prob)]))


class RecurrentPolicy:
    """An actor network plus the feature bookkeeping it was trained with.

    ``threshold`` is the deterministic policy's decision rule: LOCALIZE when P(localize)
    exceeds it. 0.5 is the most likely action; the final selection may move it to place a
    policy on its own trade-off curve (``docs/rl.md``). ``mask_repeat_localize``: a LOCALIZE
    right after a LOCALIZE has probability 0 (exact fixes: it would change nothing).
    """

    def __init__(self, actor: RecurrentNet, features: FeatureConfig, net: NetConfig,
                 threshold: float = 0.5, mask_repeat_localize: bool = False) -> None:
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"decision threshold {threshold!r} must be in (0, 1)")
        self.actor = actor
        self.features = features
        self.net = net
        self.threshold = float(threshold)
        self.mask_repeat_localize = mask_repeat_localize

    def initial_state(self, n: int = 1, c_hat: float | None = None) -> PolicyState:
        """A fresh state for ``n`` episodes; ``c_hat``: their budget (budget inputs)."""
        h = torch.zeros(1, n, self.net.lstm_hidden)
        tracker = FeatureTracker(self.features, n)
        if c_hat is not None:
            tracker.set_budget(slice(None), c_hat)
        return PolicyState((h, h.clone()), torch.zeros(n, N_ACTIONS), tracker)

    def probabilities(self, obs: np.ndarray, state: PolicyState) -> tuple[np.ndarray, PolicyState]:
        """P(LOCALIZE) per episode for ``obs`` (n, obs_dim), and the state after the forward
        pass (previous action and counters are updated by :meth:`commit`)."""
        feats = torch.from_numpy(state.tracker.features(obs))
        with torch.inference_mode():
            logits, hidden = self.actor(feats[:, None, :], state.prev_actions[:, None, :],
                                        state.hidden)
            p = torch.softmax(logits[0, :, 0], dim=-1)[:, 1].numpy()
        if self.mask_repeat_localize:
            p = np.where(state.prev_actions[:, 1].numpy() > 0, 0.0, p)
        return p, PolicyState(hidden, state.prev_actions, state.tracker)

    def predict(self, obs: np.ndarray, state: PolicyState | None = None,
                episode_start: np.ndarray | bool | None = None,
                deterministic: np.ndarray | bool = True,
                rng: np.random.Generator | None = None) -> tuple[np.ndarray, PolicyState]:
        """Actions (n,) for observations (n, obs_dim); ``deterministic`` may differ per
        episode."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.features.obs_dim)
        n = len(obs)
        if state is None:
            state = self.initial_state(n)
        elif episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (n,))
            if starts.any():
                state = self.reset_state(state, starts)
        p, state = self.probabilities(obs, state)
        greedy = np.broadcast_to(np.asarray(deterministic, dtype=bool), (n,))
        actions = choose(p, greedy, rng, self.threshold)
        return actions, self.commit(obs, actions, state)

    @staticmethod
    def commit(obs: np.ndarray, actions: np.ndarray, state: PolicyState) -> PolicyState:
        state.tracker.observe_action(obs, actions)
        prev = torch.from_numpy(np.eye(N_ACTIONS, dtype=np.float32)[actions])
        return PolicyState(state.hidden, prev, state.tracker)

    @staticmethod
    def reset_state(state: PolicyState, starts: np.ndarray) -> PolicyState:
        keep = torch.from_numpy(~starts).float()
        h, c = state.hidden
        hidden = (h * keep[None, :, None], c * keep[None, :, None])
        prev = state.prev_actions * keep[:, None]
        state.tracker.reset(starts)
        return PolicyState(hidden, prev, state.tracker)


def choose(p_localize: np.ndarray, greedy: np.ndarray, rng: np.random.Generator | None,
           threshold: float = 0.5) -> np.ndarray:
    """LOCALIZE where greedy and ``p_localize`` > ``threshold``, or with probability
    ``p_localize`` where not greedy (one uniform draw per episode, and none when all are
    greedy)."""
    actions = (p_localize > threshold).astype(np.int64)
    if not greedy.all():
        if rng is None:
            raise ValueError("stochastic actions need an rng")
        draw = (rng.random(len(p_localize)) < p_localize).astype(np.int64)
        actions = np.where(greedy, actions, draw)
    return actions
