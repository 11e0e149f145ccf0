"""Network inputs from the observation stream and the agent's own actions.

The same :class:`FeatureTracker` runs while training and while acting, for a batch of episodes
at once, so the inputs a policy is trained on and the inputs it acts on cannot drift apart.
The observation is ``[p_hat, d_hat]`` (the env's ``obs``), plus ``floor_ahead`` for the budget
inputs (a key of the env's ``info``, see :func:`observation`).

With ``history`` on the tracker adds two counters the agent can keep itself from what it has
seen and done (moves since its last fix, and the ``p_hat`` summed over those moves). The LSTM
could learn them from the previous-action input; handing them over spares it learning to count,
and they matter here because the filter's ``p_hat`` underestimates the risk more the longer ago
the last fix was (``docs/rl.md``). ``d_periods`` adds a Fourier encoding of ``d_hat``, so that
a network can single out places along the route.

With ``budget`` on the inputs are :data:`~uwloc.rl.config.BUDGET_INPUTS`, each bounded on any
map however long its route: the episode's c_hat, what is left of it (c_hat minus the tracker's
own ledger, ``p_hat`` summed over every move so far, which is the env's ``risk_spent``), the
least risk still unavoidable ahead and the slack between the two (Saute RL's remaining budget,
CCPO's threshold input; ``docs/rl.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from uwloc.rl.config import BUDGET_INPUTS, FeatureConfig

MOVE, LOCALIZE = 0, 1
FLOOR_KEY = "floor_ahead"  # the info key of the route's floor from here


def budget_input(features: torch.Tensor, config: FeatureConfig, name: str) -> torch.Tensor:
    """Column ``name`` of the budget inputs ``features`` (..., F) read back in its own units:
    ``p_hat`` and the budget left as probabilities, ``d_hat`` in steps (the inverse of
    :meth:`FeatureTracker._budget_features`' transforms, exact where they do not clip)."""
    column = features[..., BUDGET_INPUTS.index(name)]
    if name == "d_hat":  # d / (d + d_half)
        return config.d_half * column / (1.0 - column).clamp_min(1e-6)
    if name in ("p_hat", "budget_left"):
        return column / config.p_scale
    raise ValueError(f"budget_input: no read-back for {name!r}")


def overspend(features: torch.Tensor, actions: torch.Tensor, config: FeatureConfig
              ) -> torch.Tensor:
    """Per decision (B, T): the part of each MOVE's ``p_hat`` beyond what was left of the
    budget, read back from the budget inputs ``features`` (B, T, F) (exact: ``p_hat`` <= 1
    and the budget left is clipped only below -0.5 or above 0.5 >= c_hat). Summed over an
    episode it is ``max(0, ledger - c_hat)``."""
    p = budget_input(features, config, "p_hat")
    left = budget_input(features, config, "budget_left").clamp_min(0.0)
    return (p - left).clamp_min(0.0) * (actions == MOVE).float()


def observation(obs: np.ndarray, info: Mapping[str, Any], config: FeatureConfig) -> np.ndarray:
    """What the inputs read for one step: ``obs`` (2,), plus ``info["floor_ahead"]`` when the
    config needs it (an env that does not give it is an error, not a silent zero)."""
    obs = np.asarray(obs, dtype=np.float32).reshape(2)
    if config.obs_dim == 2:
        return obs
    if FLOOR_KEY not in info:
        raise KeyError(f"features.budget needs info[{FLOOR_KEY!r}] from the env")
    return np.append(obs, np.float32(info[FLOOR_KEY]))


class FeatureTracker:
    """Features for ``n`` parallel episodes; ``reset(i)`` starts episode ``i`` afresh and
    ``set_budget(i, c)`` gives it its c_hat (budget inputs only)."""

    def __init__(self, config: FeatureConfig, n: int = 1) -> None:
        self.config = config
        # angular frequencies of the d_hat encoding, one vectorised sin/cos per call
        self._omega = np.array([2 * np.pi / p for p in config.d_periods], dtype=np.float32)
        self.since = np.zeros(n, dtype=np.float32)
        self.risk = np.zeros(n, dtype=np.float32)
        self.spent = np.zeros(n, dtype=np.float32)  # the ledger: p_hat summed over all moves
        self.c_hat = np.full(n, np.nan, dtype=np.float32)  # per episode, set at its start

    def reset(self, index: int | slice | np.ndarray = slice(None)) -> None:
        self.since[index] = 0.0
        self.risk[index] = 0.0
        self.spent[index] = 0.0

    def set_budget(self, index: int | slice | np.ndarray, c_hat: float | np.ndarray) -> None:
        self.c_hat[index] = c_hat

    def features(self, obs: np.ndarray) -> np.ndarray:
        """Inputs (n, dim) for observations (n, obs_dim) seen before acting."""
        cfg = self.config
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, cfg.obs_dim)
        if cfg.budget:
            return self._budget_features(obs)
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

    def _budget_features(self, obs: np.ndarray) -> np.ndarray:
        """The columns of ``BUDGET_INPUTS``: probabilities scaled by ``p_scale`` and clipped
        to [0, 10] (budgets left to [-5, 5]); counts squashed as x / (x + half)."""
        cfg, k = self.config, self.config.p_scale
        if np.isnan(self.c_hat).any():
            raise ValueError("budget inputs need every episode's c_hat (set_budget)")
        p, d, floor = obs[:, 0], np.maximum(obs[:, 1], 0.0), obs[:, 2]
        left = self.c_hat - self.spent
        cols = [np.clip(p * k, 0.0, 10.0),
                d / (d + cfg.d_half),
                self.since / (self.since + cfg.since_scale),
                np.clip((self.risk + p) * k, 0.0, 10.0),
                self.c_hat * k,
                np.clip(left * k, -5.0, 5.0),
                np.clip(floor * k, 0.0, 10.0),
                np.clip((left - floor) * k, -5.0, 5.0)]
        return np.stack(cols, axis=1).astype(np.float32, copy=False)

    def observe_action(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """Account for ``actions`` (n,) taken after seeing ``obs`` (n, obs_dim)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.config.obs_dim)
        moved = np.asarray(actions).reshape(-1) == MOVE
        self.since = np.where(moved, self.since + 1.0, 0.0).astype(np.float32)
        self.risk = np.where(moved, self.risk + obs[:, 0], 0.0).astype(np.float32)
        self.spent = (self.spent + np.where(moved, obs[:, 0], 0.0)).astype(np.float32)
