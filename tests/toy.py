"""A corridor in a few lines of numpy: the move-or-localize problem without the simulator.

The vehicle makes ``length`` moves to the goal; each move drifts its lateral offset by -1, 0 or
+1 cell (probabilities ``drift``, ``1 - 2 drift``, ``drift``) and it fails when the offset
leaves ``[-width, width]``. LOCALIZE resets the offset to 0 for -1. The agent sees what the
real env gives it: ``p_hat`` (the exact filter's probability that the next move fails) and
``d_hat`` (moves to go), and in ``info`` the ledger ``risk_spent`` and the route's floor
``floor_ahead`` (the risk of the remaining moves were each made after a fresh fix) as the real
env does. ``drifts`` alternates between corridors of different risk per step by seed (episode
``seed`` plays ``drifts[seed % len(drifts)]``), a family in miniature. The fast learning tests
run on it (``docs/rl.md``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwloc.config import apply_overrides
from uwloc.rl.config import RunConfig, preset


class Corridor:
    """Duck-typed like ``LocalizeEnv``: ``reset(seed=...)``, ``step(a)``, ``info["cost"]``."""

    def __init__(self, length: int = 12, width: int = 1, drift: float = 0.2,
                 reward_fail: float = 0.0, max_steps: int | None = None,
                 drifts: tuple[float, ...] | None = None) -> None:
        self.length, self.width, self.drift = length, width, drift
        self.drifts = drifts
        self.reward_fail = reward_fail
        self.max_steps = max_steps or 3 * length
        self._rng = np.random.default_rng()
        self._belief = np.zeros(2 * width + 1)
        self._offset = self._togo = self._steps = self._locs = 0
        self._spent = 0.0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._rng = np.random.default_rng(seed)
        if self.drifts:
            self.drift = self.drifts[(seed or 0) % len(self.drifts)]
        self._offset, self._togo, self._steps, self._locs = 0, self.length, 0, 0
        self._spent = 0.0
        self._fix()
        return self._obs(), self._info()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._steps += 1
        reward, failed, success = 0.0, False, False
        if int(action) == 1:
            self._locs += 1
            reward = -1.0
            self._offset = 0
            self._fix()
        else:
            self._spent += float(self._obs()[0])
            u = self._rng.random()
            self._offset += -1 if u < self.drift else (1 if u < 2 * self.drift else 0)
            self._togo -= 1
            failed = abs(self._offset) > self.width
            success = not failed and self._togo == 0
            self._predict()
        if failed:
            reward += self.reward_fail
        terminated = failed or success
        truncated = not terminated and self._steps >= self.max_steps
        return self._obs(), reward, terminated, truncated, self._info(failed, success)

    # the exact filter over the offset, conditioned on survival
    def _fix(self) -> None:
        self._belief[:] = 0.0
        self._belief[self.width] = 1.0

    def _spread(self) -> np.ndarray:
        """Probability of each in-corridor offset after one more move (sums to P(survive))."""
        d = self.drift
        b = np.pad(self._belief, 1)
        return d * b[:-2] + (1 - 2 * d) * b[1:-1] + d * b[2:]

    def _predict(self) -> None:
        inside = self._spread()
        self._belief = inside / max(inside.sum(), 1e-12)

    def _obs(self) -> np.ndarray:
        p_fail = 0.0 if self._togo == 0 else 1.0 - float(self._spread().sum())
        return np.array([p_fail, self._togo], dtype=np.float32)

    @property
    def floor_ahead(self) -> float:
        """The remaining moves' failure probability, each made right after a fix."""
        fresh = 0.0 if self.width >= 1 else 2 * self.drift  # one move from offset 0
        return fresh * self._togo

    def _info(self, failed: bool = False, success: bool = False) -> dict[str, Any]:
        return {"cost": 1.0 if failed else 0.0, "success": success,
                "timeout": False, "localizations": self._locs,
                "risk_spent": self._spent, "floor_ahead": self.floor_ahead}


def toy_config(algo: str = "riskrl", **overrides: Any) -> RunConfig:
    """A small, fast run config for the corridor (tests, quick experiments); ``overrides``
    are dotted keys, e.g. ``toy_config(**{"train.steps": 2000})``."""
    base = preset(algo)
    small: dict[str, Any] = {
        "env": {}, "net.obs_embed": 16, "net.action_embed": 8, "net.lstm_hidden": 16,
        "net.actor_layers": [32, 32], "net.critic_layers": [32, 32],
        "features.d_scale": 10.0, "sac.lr": 1e-3, "sac.batch_episodes": 8,
        "train.minutes": None, "train.steps": 1000, "train.n_envs": 4, "train.greedy_envs": 1,
        "train.updates_per_round": 2, "train.warmup_episodes": 8, "train.buffer_episodes": 200,
        "train.max_episode_steps": 60, "train.eval_every_steps": 500, "train.eval_episodes": 20,
        "train.eval_seed": 10**5, "selection.final_episodes": 40,
        "selection.confirm_episodes": 40,
    }
    return apply_overrides(base, {**small, **overrides})
