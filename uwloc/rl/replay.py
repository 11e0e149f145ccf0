"""Replay of whole episodes, sampled as padded batches with masks.

Each row holds one episode: the features of ``o_0 .. o_L`` (the last is the observation after
the final step), actions, raw rewards and the failure indicator (so a shaped reward can always
use the current lambda), its length and whether it ended in an absorbing state (success or
failure) rather than a timeout. Rows are preallocated numpy arrays; a ring position overwrites
the oldest episode. The whole state round-trips through :meth:`state_dict` for exact resume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from uwloc.errors import UwlocError

# the per-episode arrays of the ring, saved and restored as they are
ROWS = ("features", "actions", "rewards", "costs", "lengths", "terminated", "budgets")


@dataclass
class Episode:
    """One finished episode as collected."""

    features: np.ndarray  # (L + 1, F)
    actions: np.ndarray  # (L,) int
    rewards: np.ndarray  # (L,) float, raw env reward
    costs: np.ndarray  # (L,) float, 1.0 on the failure step
    terminated: bool  # absorbing end (success or failure), not a timeout
    success: bool
    greedy: bool
    budget: float = float("nan")  # the episode's c_hat (NaN: a fixed budget, not recorded)
    floor0: float = 0.0  # the route's floor at the start (info["floor_ahead"])
    ledger: float = 0.0  # p_hat summed over its moves: E[ledger] = P(failure)

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def failed(self) -> bool:
        return bool(self.costs.sum() > 0)

    @property
    def localizations(self) -> int:
        return int((self.actions == 1).sum())


@dataclass
class Batch:
    """Padded tensors; index t runs over decisions, ``features`` has one more step."""

    features: torch.Tensor  # (B, T + 1, F)
    prev_actions: torch.Tensor  # (B, T + 1, 2) one-hot of a_{t-1}, zeros at t = 0 and padding
    actions: torch.Tensor  # (B, T) long
    rewards: torch.Tensor  # (B, T)
    costs: torch.Tensor  # (B, T)
    terminal: torch.Tensor  # (B, T) 1.0 where the step enters an absorbing state
    mask: torch.Tensor  # (B, T) 1.0 on real steps, 0.0 on padding
    budgets: torch.Tensor | None = None  # (B,) each episode's c_hat (NaN: not recorded)


class EpisodeReplay:
    """A ring of ``capacity`` episodes of at most ``max_len`` steps each."""

    def __init__(self, capacity: int, max_len: int, feature_dim: int) -> None:
        self.capacity, self.max_len, self.feature_dim = capacity, max_len, feature_dim
        self.features = np.zeros((capacity, max_len + 1, feature_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, max_len), dtype=np.int8)
        self.rewards = np.zeros((capacity, max_len), dtype=np.float32)
        self.costs = np.zeros((capacity, max_len), dtype=np.float32)
        self.lengths = np.zeros(capacity, dtype=np.int32)
        self.terminated = np.zeros(capacity, dtype=bool)
        self.budgets = np.full(capacity, np.nan, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, ep: Episode) -> None:
        n = ep.length
        if n < 1:
            raise ValueError("an episode has at least one step")
        if n > self.max_len:
            raise UwlocError(f"episode of {n} steps exceeds train.max_episode_steps = "
                             f"{self.max_len}; raise it")
        i = self.pos
        self.features[i] = 0.0
        self.features[i, : n + 1] = ep.features
        for name in ("actions", "rewards", "costs"):
            row = getattr(self, name)[i]
            row[:] = 0
            row[:n] = getattr(ep, name)
        self.lengths[i] = n
        self.terminated[i] = ep.terminated
        self.budgets[i] = ep.budget
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> Batch:
        if self.size == 0:
            raise ValueError("empty replay")
        return self.gather(rng.integers(0, self.size, size=batch))

    def gather(self, idx: np.ndarray) -> Batch:
        """The batch of rows ``idx``, cut to the longest of them."""
        lengths = self.lengths[idx]
        t_max = int(lengths.max())
        steps = np.arange(t_max)
        mask = (steps[None, :] < lengths[:, None]).astype(np.float32)
        actions = self.actions[idx, :t_max].astype(np.int64)
        onehot = np.eye(2, dtype=np.float32)[actions] * mask[..., None]
        prev = np.concatenate([np.zeros((len(idx), 1, 2), np.float32), onehot], axis=1)
        terminal = ((steps[None, :] == lengths[:, None] - 1)
                    & self.terminated[idx, None]).astype(np.float32)
        return Batch(
            features=torch.from_numpy(self.features[idx, : t_max + 1]),
            prev_actions=torch.from_numpy(prev),
            actions=torch.from_numpy(actions),
            rewards=torch.from_numpy(self.rewards[idx, :t_max]),
            costs=torch.from_numpy(self.costs[idx, :t_max]),
            terminal=torch.from_numpy(terminal),
            mask=torch.from_numpy(mask),
            budgets=torch.from_numpy(self.budgets[idx]),
        )

    def state_dict(self) -> dict[str, object]:
        n = self.size
        return {"capacity": self.capacity, "max_len": self.max_len,
                "feature_dim": self.feature_dim, "pos": self.pos, "size": n,
                **{name: torch.from_numpy(getattr(self, name)[:n].copy()) for name in ROWS}}

    def load_state_dict(self, state: dict[str, object]) -> None:
        shape = (state["capacity"], state["max_len"], state["feature_dim"])
        if shape != (self.capacity, self.max_len, self.feature_dim):
            raise UwlocError(f"replay in checkpoint has (capacity, max_len, features) {shape}, "
                             f"the config asks for "
                             f"{(self.capacity, self.max_len, self.feature_dim)}")
        n = int(state["size"])  # type: ignore[arg-type]
        for name in ROWS:
            getattr(self, name)[:n] = state[name].numpy()  # type: ignore[attr-defined]
        self.size, self.pos = n, int(state["pos"])  # type: ignore[arg-type]
