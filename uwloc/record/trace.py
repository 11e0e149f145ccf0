"""Per-step copies of what an episode publishes in ``info``, fed by ``run_episode``'s hooks.

Both the Rerun recording and the PNG figure are drawn from one :class:`EpisodeTrace`, so they
cannot disagree about what happened. The hooks only read ``info`` and the planner's public
attributes, which is why recording never changes an episode. Step 0 is the state after reset;
step ``t`` is the state after the ``t``-th action.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class EpisodeTrace:
    """Everything the recording and the figure need from one episode, step by step.

    ``particles=False`` skips copying the particle cloud (the figure does not draw it).
    """

    def __init__(self, planner: object | None = None, particles: bool = True) -> None:
        self.planner = planner
        self.keep_particles = particles
        self._clear()

    # ------------------------------------------------------------------ hooks
    def hooks(self) -> dict[str, Any]:
        """Keyword arguments for ``run_episode(env, planner, seed, **trace.hooks())``."""
        return {"on_reset": self.on_reset, "on_step": self.on_step}

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._clear()
        self.start = np.array(info["start"], dtype=float)
        self.goal = np.array(info["goal"], dtype=float)
        self.initial_path = np.array(info["path"], dtype=float)
        self._append(0, info, float("nan"), -1)

    def on_step(self, t: int, obs: np.ndarray, action: int, reward: float,
                info: dict[str, Any]) -> None:
        self._append(t, info, reward, action)
        if "sweep" in info:
            self.sweeps[t] = np.array(info["sweep"], dtype=float)
        if "surfacing" in info:
            self.surfacings[t] = np.array(info["surfacing"], dtype=float)
            self.fixes[t] = np.array(info["fix"], dtype=float)
        self.success = bool(info["success"])
        self.failure = str(info["failure"])
        self.timeout = bool(info["timeout"])

    # ------------------------------------------------------------------ arrays
    @property
    def n(self) -> int:
        """Number of recorded states (steps taken plus one)."""
        return len(self.steps)

    @property
    def poses(self) -> np.ndarray:
        """True poses (n, 4): x, y, z, yaw."""
        return np.asarray(self._poses, dtype=float).reshape(-1, 4)

    @property
    def means(self) -> np.ndarray:
        """Belief means (n, 2)."""
        return np.asarray(self._means, dtype=float).reshape(-1, 2)

    @property
    def position_error(self) -> np.ndarray:
        """Distance (n,) in metres between the true position and the belief mean."""
        return np.linalg.norm(self.poses[:, :2] - self.means, axis=1)

    @property
    def fix_steps(self) -> np.ndarray:
        return np.asarray(sorted(self.fixes), dtype=np.int64)

    @property
    def fix_positions(self) -> np.ndarray:
        """Position fixes (k, 2) in step order."""
        return np.asarray([self.fixes[t] for t in sorted(self.fixes)], dtype=float).reshape(-1, 2)

    @property
    def outcome(self) -> str:
        """``success``, the failure reason, ``timeout``, or ``running`` (not finished)."""
        if self.success:
            return "success"
        if self.failure:
            return self.failure
        return "timeout" if self.timeout else "running"

    def series(self, name: str) -> np.ndarray:
        """A per-step scalar as float (n,): p_hat, d_hat, reward, localizations, action, lambda."""
        return np.asarray(self._scalars[name], dtype=float)

    # ------------------------------------------------------------------ internals
    def _clear(self) -> None:
        self.steps: list[int] = []
        self.sim_time: list[float] = []
        self._poses: list[np.ndarray] = []
        self._means: list[np.ndarray] = []
        self._scalars: dict[str, list[float]] = {
            k: [] for k in ("p_hat", "d_hat", "reward", "localizations", "action", "lambda")
        }
        self.particles: list[np.ndarray] = []
        self.weights: list[np.ndarray] = []
        self.collided: list[np.ndarray] = []
        self.paths: list[np.ndarray] = []
        self.sweeps: dict[int, np.ndarray] = {}
        self.surfacings: dict[int, np.ndarray] = {}
        self.fixes: dict[int, np.ndarray] = {}
        self.start = np.zeros(2)
        self.goal = np.zeros(2)
        self.initial_path = np.zeros((0, 2))
        self.success = False
        self.failure = ""
        self.timeout = False

    def _append(self, t: int, info: dict[str, Any], reward: float, action: int) -> None:
        self.steps.append(int(t))
        self.sim_time.append(float(info["sim_time"]))
        self._poses.append(np.array(info["true_pose"], dtype=float))
        self._means.append(np.array(info["belief_mean"], dtype=float))
        lam = getattr(self.planner, "lagrange_multiplier", None)  # RiskRL's lambda, if any
        for key, value in (("p_hat", info["p_hat"]), ("d_hat", info["d_hat"]),
                           ("reward", reward), ("localizations", info["localizations"]),
                           ("action", action), ("lambda", float("nan") if lam is None else lam)):
            self._scalars[key].append(float(value))
        self.paths.append(np.array(info["path"], dtype=float).reshape(-1, 2))
        if self.keep_particles:
            self.particles.append(np.array(info["particles"], dtype=float))
            self.weights.append(np.array(info["weights"], dtype=float))
            self.collided.append(np.array(info["particles_collided"], dtype=bool))
