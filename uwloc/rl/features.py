"""Network inputs from the observation stream ``[p_hat, d_hat]`` and the agent's own actions.

The same :class:`FeatureTracker` runs while training and while acting, for a batch of episodes
at once, so the inputs a policy is trained on and the inputs it acts on cannot drift apart.
With ``history`` on it adds two counters the agent can keep itself from what it has seen and
done (moves since its last fix, and the ``p_hat`` summed over those moves). The LSTM could learn
them from the previous-action input; handing them over spares it learning to count, and they
matter here because the filter's ``p_hat`` underestimates the risk more the longer ago the last
fix was (``docs/rl.md``). ``d_periods`` adds a Fourier encoding of ``d_hat``, so that a
network can single out places along the route.
"""

from __future__ import annotations

import numpy as np

from uwloc.rl.config import FeatureConfig

MOVE, LOCALIZE = 0, 1


class FeatureTracker:
    """Features for ``n`` parallel episodes; ``reset(i)`` starts episode ``i`` afresh."""

    def __init__(self, config: FeatureConfig, n: int = 1) -> None:
        self.config = config
        # angular frequencies of the d_hat encoding, one vectorised sin/cos per call
        self._omega = np.array([2 * np.pi / p for p in config.d_periods], dtype=np.float32)
        self.since = np.zeros(n, dtype=np.float32)
        self.risk = np.zeros(n, dtype=np.float32)

    def reset(self, index: int | slice | np.ndarray = slice(None)) -> None:
        self.since[index] = 0.0
        self.risk[index] = 0.0

    def features(self, obs: np.ndarray) -> np.ndarray:
        """Inputs (n, dim) for observations (n, 2) seen before acting."""
        cfg = self.config
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, 2)
        p = obs[:, 0] * cfg.p_scale
        d = obs[:, 1] / cfg.d_scale
        cols = [p, d]
        if cfg.history:
            cols += [self.since / cfg.since_scale, (self.risk + obs[:, 0]) * cfg.p_scale]
        base = np.stack(cols, axis=1).astype(np.float32, copy=False)
        if not len(self._omega):
            return base
        phase = obs[:, 1:2] * self._omega  # (n, periods): sin, cos per period, interleaved
        trig = np.stack([np.sin(phase), np.cos(phase)], axis=2).reshape(len(obs), -1)
        return np.concatenate([base, trig], axis=1)

    def observe_action(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """Account for ``actions`` (n,) taken after seeing ``obs`` (n, 2)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, 2)
        moved = np.asarray(actions).reshape(-1) == MOVE
        self.since = np.where(moved, self.since + 1.0, 0.0).astype(np.float32)
        self.risk = np.where(moved, self.risk + obs[:, 0], 0.0).astype(np.float32)
