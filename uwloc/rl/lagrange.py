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

The ledger is calibrated for a planner that moves whatever ``p_hat`` reads, not for one that
moves where it reads low: 100 particles' noise then flatters the risk of the moves chosen, and
the learner's late policies, which go long between fixes, fail 0.05-0.14 above their ledger
(BENCHMARKS.md, issue 16). With ``calibration_window`` the ledger signal is scaled by
``kappa``, the measured failures over the ledger summed over that many recent episodes
(clipped to [1/2, 2]), before the overspend or the gap to the target is taken: the multipliers
then answer measured failure, with the ledger's low variance per episode.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from uwloc.rl.config import ConstraintConfig

KAPPA_MAX = 2.0  # the calibration's bound either way: a short window's ratio is noisy


class DualVariable:
    """The multipliers (one per budget bin) and the window of recent episodes."""

    def __init__(self, config: ConstraintConfig, gamma: float) -> None:
        self.config = config
        self.gamma = gamma
        self.centres = np.asarray(config.bin_centres, dtype=float)  # (K,)
        self.lams = np.full(len(self.centres), config.lambda_init if config.enabled else 0.0)
        # per episode: its c_hat, signal and target, and the step at which it failed or -1
        # (the shaped mode's horizon)
        self.window: deque[tuple[float, float, float, float]] = deque(maxlen=config.window)
        # per episode: failed (0/1) and its ledger, for kappa (calibration_window > 0 only);
        # the window then holds raw ledgers, turned into signals at each step's current kappa
        self.calibration: deque[tuple[float, float]] | None = (
            deque(maxlen=config.calibration_window) if config.calibration_window else None)

    @property
    def lam(self) -> float:
        """lambda at the config's c_hat (the one multiplier without a c_range)."""
        return float(self.at(np.array([self.config.c_hat]))[0])

    def at(self, c: np.ndarray) -> np.ndarray:
        """lambda(c) for budgets ``c`` (n,): linear between the bins, flat beyond them."""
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
        raw = float(failed) if not cfg.reads_ledger else float(ledger or 0.0)
        if self.calibration is not None:
            self.calibration.append((float(failed), raw))
            signal = raw  # made a signal in violations(), at the kappa of that step
        else:
            signal = float(self._signals(np.array([c]), np.array([raw]), 1.0)[0])
        self.window.append((c, signal, cfg.episode_target(c, floor0),
                            float(length - 1) if failed else -1.0))
        self.lams = np.clip(self.lams + cfg.lambda_lr * self.violations(), 0.0,
                            cfg.lambda_max)

    def _signals(self, c: np.ndarray, raw: np.ndarray, kappa: float) -> np.ndarray:
        """Dual signals of episodes of budgets ``c`` from their raw values (the failure
        indicator, or the ledger scaled by ``kappa``): for the overspend cost the risk spent
        beyond the budget, ``max(0, kappa ledger - c)``."""
        if not self.config.reads_ledger:
            return raw
        if self.config.cost == "overspend":
            return np.maximum(0.0, kappa * raw - c)
        return kappa * raw

    @property
    def kappa(self) -> float:
        """Measured failures over the ledger in the calibration window (1 without one, or
        before any risk was spent), clipped to [1 / KAPPA_MAX, KAPPA_MAX]."""
        if not self.calibration:
            return 1.0
        failures, ledgers = np.asarray(self.calibration, dtype=float).sum(0)
        if ledgers <= 0.0:
            return 1.0
        return float(np.clip(failures / ledgers, 1.0 / KAPPA_MAX, KAPPA_MAX))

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
        if self.calibration is not None:  # the window holds raw ledgers
            signal = self._signals(c, signal, self.kappa)
        w = self.weights(c)  # (n, K)
        mass = w.sum(0)  # (K,)
        gap = (w * (signal - target)[:, None]).sum(0)  # (K,)
        return np.where(mass > 0, gap / np.maximum(mass, 1e-12), 0.0)

    def state_dict(self) -> dict[str, object]:
        state: dict[str, object] = {"lam": self.lams.tolist(),
                                    "window": [list(r) for r in self.window]}
        if self.calibration is not None:
            state["calibration"] = [list(r) for r in self.calibration]
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.lams = np.asarray(state["lam"], dtype=float).reshape(self.centres.shape)
        self.window = deque((tuple(r) for r in state["window"]),  # type: ignore[attr-defined]
                            maxlen=self.config.window)
        if self.calibration is not None:
            rows = state.get("calibration", [])
            self.calibration = deque((tuple(r) for r in rows),  # type: ignore[attr-defined]
                                     maxlen=self.config.calibration_window)
