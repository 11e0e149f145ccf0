"""The Lagrange multipliers lambda >= 0 of P(failure) <= c_hat, by dual ascent on episodes.

Plain gradient steps on a smoothed estimate (the mean over a window of recent episodes), one
small step per finished episode: no Adam, whose normalised steps would move lambda by a fixed
amount whatever the size of the violation. The estimate the step follows depends on the mode:

- ``cost_critic``: per episode a signal (the failure indicator, or the ledger: ``p_hat``
  summed over its moves, the same expectation with far less variance) against its target
  ``c - margin`` (or the route's floor plus ``floor_margin`` where that is higher).
- ``shaped`` (the paper): the discounted survival ``U = sum_t gamma^t I(alive_t)`` against the
  threshold ``c = (1 - c_hat gamma^T) / (1 - gamma)``, which is what ``U >= c`` means when every
  failure happens at step T (T: the window's mean failure step). The gap ``(c - U)`` is rescaled
  by ``(1 - gamma) / gamma^T`` into failure-probability units, so one step size serves both.

One policy for a range of budgets (``constraint.c_range``) gets one multiplier per budget bin:
lambda(c) interpolates linearly between the bins' centres, and each bin's step follows the
window's episodes weighted by the same interpolation weights (an episode at c counts for the
two bins around c, in proportion to how near it is to each).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from uwloc.rl.config import ConstraintConfig


class DualVariable:
    """The multipliers (one per budget bin) and the window of recent episodes."""

    def __init__(self, config: ConstraintConfig, gamma: float) -> None:
        self.config = config
        self.gamma = gamma
        self.centres = np.asarray(config.bin_centres, dtype=float)  # (K,)
        self.lams = np.full(len(self.centres), config.lambda_init if config.enabled else 0.0)
        if config.prices is not None:
            self.lams = config.price(self.centres)
        # per episode: its c_hat, signal and target, and the step at which it failed or -1
        # (the shaped mode's horizon)
        self.window: deque[tuple[float, float, float, float]] = deque(maxlen=config.window)

    @property
    def lam(self) -> float:
        """lambda at the config's c_hat (the one multiplier without a c_range)."""
        return float(self.at(np.array([self.config.c_hat]))[0])

    def at(self, c: np.ndarray) -> np.ndarray:
        """lambda(c) for budgets ``c`` (n,): linear between the bins, flat beyond them (with
        ``prices``: each budget's fixed price)."""
        if self.config.prices is not None:
            return self.config.price(c)
        return np.interp(np.asarray(c, dtype=float), self.centres, self.lams)

    def weights(self, c: np.ndarray) -> np.ndarray:
        """(n, K) interpolation weights of budgets ``c`` (n,) on the bins; rows sum to 1."""
        c = np.asarray(c, dtype=float)
        return np.stack([np.interp(c, self.centres, np.eye(len(self.centres))[k])
                         for k in range(len(self.centres))], axis=1)

    def observe(self, failed: bool, length: int, c: float | None = None, floor0: float = 0.0,
                ledger: float | None = None) -> None:
        """One finished episode (``length`` steps; a failure happens on the last one) of
        budget ``c`` (None or NaN: c_hat), route floor ``floor0`` and ledger ``ledger``."""
        cfg = self.config
        if not cfg.enabled:
            return
        c = cfg.c_hat if c is None or np.isnan(c) else float(c)
        signal = float(failed) if cfg.dual_signal == "failure" else float(ledger or 0.0)
        if cfg.cost == "overspend":  # the risk spent beyond the episode's budget
            signal = max(0.0, float(ledger or 0.0) - c)
        self.window.append((c, signal, cfg.episode_target(c, floor0),
                            float(length - 1) if failed else -1.0))
        if cfg.prices is not None:  # fixed prices: nothing to learn
            return
        self.lams = np.clip(self.lams + cfg.lambda_lr * self.violations(), 0.0,
                            cfg.lambda_max)

    def _fail_steps(self) -> np.ndarray:
        steps = np.asarray([r[3] for r in self.window], dtype=float)
        return steps[steps >= 0]

    @property
    def horizon(self) -> float:
        """T of the survival threshold: the mean step at which recent failures happened."""
        steps = self._fail_steps()
        return float(steps.mean()) if len(steps) else 0.0

    @property
    def threshold(self) -> float:
        """The survival threshold ``c`` of the shaped reward, from ``c_hat - margin``."""
        g = self.gamma
        return (1.0 - self.config.target * g**self.horizon) / (1.0 - g)

    def violations(self) -> np.ndarray:
        """Per bin (K,): the smoothed constraint estimate minus its target (positive:
        violated); 0 for a bin no episode in the window touches."""
        if not self.window:
            return np.zeros(len(self.centres))
        if self.config.mode == "shaped":
            # E[1_fail gamma^(tau - T)] - target  ==  (c - U)(1 - gamma) / gamma^T
            weighted = self.gamma ** (self._fail_steps() - self.horizon)
            return np.array([float(weighted.sum()) / len(self.window) - self.config.target])
        c, signal, target, _ = np.asarray(self.window, dtype=float).T  # (n,) each
        w = self.weights(c)  # (n, K)
        mass = w.sum(0)  # (K,)
        gap = (w * (signal - target)[:, None]).sum(0)  # (K,)
        return np.where(mass > 0, gap / np.maximum(mass, 1e-12), 0.0)

    def state_dict(self) -> dict[str, object]:
        return {"lam": self.lams.tolist(), "window": [list(r) for r in self.window]}

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.lams = np.asarray(state["lam"], dtype=float).reshape(self.centres.shape)
        self.window = deque((tuple(r) for r in state["window"]),  # type: ignore[attr-defined]
                            maxlen=self.config.window)
