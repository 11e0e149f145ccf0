"""What an evaluation runs: cells (a setting and a planner) times a shared list of seeds.

A *setting* is a named env configuration (a map, a noise level); a *cell* pairs it with a
planner spec. Every cell runs the same episode seeds, so planners are compared on paired
episodes. Tasks are plain data (spec, env kwargs, seed) because the planner is built inside
the worker that runs it; results depend only on the task, never on which worker ran it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from uwloc.errors import UwlocError

DEFAULT_C_HAT = 0.4  # the paper's risk budget in most experiments


@dataclass(frozen=True)
class Setting:
    """A named env configuration: ``env`` holds ``LocalizeEnv`` keyword arguments."""

    name: str
    env: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise UwlocError(f"setting name must be non-empty without '/', got {self.name!r}")
        if "map" not in self.env:
            raise UwlocError(f"setting {self.name!r}: env kwargs need a 'map'")

    @property
    def env_key(self) -> str:
        """A canonical text of the env kwargs (cache key, resume check)."""
        return json.dumps(self.env, sort_keys=True, default=str)


@dataclass(frozen=True)
class Cell:
    """One planner on one setting; ``c_hat`` is the failure budget it is judged against."""

    setting: Setting
    planner: str
    c_hat: float = DEFAULT_C_HAT
    collect_cells: bool = False  # also count decisions per belief-mean grid cell (heatmaps)

    def __post_init__(self) -> None:
        if not self.planner.strip():
            raise UwlocError("empty planner spec")
        if not 0.0 <= self.c_hat <= 1.0:
            raise UwlocError(f"c_hat must lie in [0, 1], got {self.c_hat}")

    @property
    def key(self) -> tuple[str, str]:
        return (self.setting.name, self.planner)


@dataclass(frozen=True)
class Task:
    """One episode of a cell: everything a worker needs, nothing it must share."""

    cell: Cell
    episode: int
    seed: int

    @property
    def key(self) -> tuple[str, str, int]:
        return (*self.cell.key, self.episode)


@dataclass(frozen=True)
class EvalPlan:
    """Cells times episodes ``0 .. episodes-1`` with seeds ``seed + episode``."""

    cells: tuple[Cell, ...]
    episodes: int
    seed: int = 0
    meta: dict[str, Any] = field(default_factory=dict)  # free-form, saved with the results

    def __post_init__(self) -> None:
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise UwlocError(f"episodes must be a positive integer, got {self.episodes!r}")
        if not self.cells:
            raise UwlocError("nothing to evaluate: no planners or no settings")
        keys = [c.key for c in self.cells]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise UwlocError(f"planner listed twice on the same setting: {dup}")
        envs: dict[str, str] = {}
        for cell in self.cells:
            known = envs.setdefault(cell.setting.name, cell.setting.env_key)
            if known != cell.setting.env_key:
                raise UwlocError(f"setting {cell.setting.name!r} has two env configurations")

    @property
    def settings(self) -> list[Setting]:
        seen: dict[str, Setting] = {}
        for cell in self.cells:
            seen.setdefault(cell.setting.name, cell.setting)
        return list(seen.values())

    @property
    def planners(self) -> list[str]:
        return list(dict.fromkeys(c.planner for c in self.cells))

    def tasks(self) -> list[Task]:
        return [Task(c, i, self.seed + i) for c in self.cells for i in range(self.episodes)]

    def describe(self) -> dict[str, Any]:
        """JSON-ready description; two plans that describe alike produce the same episodes."""
        return {
            "seed": self.seed,
            "episodes": self.episodes,
            "cells": [{"setting": c.setting.name, "env": c.setting.env, "planner": c.planner,
                       "c_hat": c.c_hat, "collect_cells": c.collect_cells} for c in self.cells],
            "meta": self.meta,
        }


def grid_plan(planners: list[str], settings: list[Setting], episodes: int, seed: int = 0,
              c_hat: float = DEFAULT_C_HAT, collect_cells: bool = False,
              meta: dict[str, Any] | None = None) -> EvalPlan:
    """Every planner on every setting (the usual comparison)."""
    cells = tuple(Cell(s, p, c_hat, collect_cells) for s in settings for p in planners)
    return EvalPlan(cells, episodes, seed, dict(meta or {}))


def chunked(tasks: list[Task], workers: int, max_chunk: int = 16) -> list[list[Task]]:
    """Consecutive tasks of one cell in chunks, so a worker reuses its env and planner, yet
    small enough (about 8 chunks per worker) that the pool stays busy to the end."""
    if not tasks:
        return []
    size = max(1, min(max_chunk, math.ceil(len(tasks) / (8 * max(1, workers)))))
    chunks: list[list[Task]] = []
    for task in tasks:
        last = chunks[-1] if chunks else None
        if last is not None and len(last) < size and last[0].cell.key == task.cell.key:
            last.append(task)
        else:
            chunks.append([task])
    return chunks
