"""The goal region and when a move's probes first enter it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Goal:
    """The goal region: a disc of ``radius`` metres around ``position``."""

    position: np.ndarray
    radius: float


def goal_in_reach(goal: Goal | None, starts: np.ndarray, max_move: float) -> bool:
    """Cheap bound: can any move of at most ``max_move`` from ``starts`` touch the goal?"""
    if goal is None:
        return False
    if len(starts) <= 4:  # the common, collapsed case: no numpy round trips
        reach = 1.5 * max_move + goal.radius
        gx, gy = float(goal.position[0]), float(goal.position[1])
        return any(abs(x - gx) <= reach and abs(y - gy) <= reach for x, y in starts.tolist())
    return bool(starts_in_reach(goal, starts, max_move).any())


def starts_in_reach(goal: Goal, starts: np.ndarray, max_move: float) -> np.ndarray:
    """(U,) the starts from which a move of at most ``max_move`` may touch the goal."""
    off = np.abs(starts - goal.position)
    # the larger of the two coordinates, without a reduction along a length-2 axis (slow)
    return np.maximum(off[..., 0], off[..., 1]) <= 1.5 * max_move + goal.radius


def first_goal_probe(probes: np.ndarray, goal: Goal) -> np.ndarray:
    """Index of the first probe (..., K, 2) inside the goal region (K when none)."""
    off = probes - goal.position
    inside = (off * off).sum(-1) <= goal.radius**2
    first = inside.argmax(axis=-1)
    first[~inside.any(axis=-1)] = probes.shape[-2]
    return first
