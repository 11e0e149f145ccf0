"""Rerun recordings of chosen evaluation episodes (the same seeds, so the same episodes).

``uwloc.record`` (and Rerun with it) is imported only when a recording is asked for.
"""

from __future__ import annotations

import re
from pathlib import Path

from uwloc.errors import UwlocError
from uwloc.eval.plan import Cell, EvalPlan

RECORDINGS = "recordings"


def parse_indices(text: str, episodes: int, where: str = "--record-episodes") -> list[int]:
    """``0,5`` into episode indices, each checked against the run's episode count."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            index = int(part)
        except ValueError:
            raise UwlocError(f"{where}: {part!r} is not an episode index") from None
        if not 0 <= index < episodes:
            raise UwlocError(f"{where}: episode {index} is outside 0..{episodes - 1}")
        out.append(index)
    return sorted(set(out))


def slug(text: str) -> str:
    """A file-name-safe planner spec or setting: ``runs/x/best.pt`` -> ``runs-x-best.pt``."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "-", text).strip("-") or "planner"


def record_cells(plan: EvalPlan, cells: list[Cell], indices: list[int], out: str | Path
                 ) -> list[Path]:
    """One ``.rrd`` per (cell, episode index) under ``out/recordings``."""
    if not cells or not indices:
        return []
    from uwloc.planners.base import make_planner
    from uwloc.record.episode import record_episode
    from uwloc.sim.env import LocalizeEnv

    folder = Path(out) / RECORDINGS
    files = []
    envs: dict[str, LocalizeEnv] = {}
    for cell in cells:
        setting = cell.setting
        env = envs.get(setting.name) or envs.setdefault(setting.name, LocalizeEnv(**setting.env))
        planner = make_planner(cell.planner, env_config=env.config, env=env, c_hat=cell.c_hat)
        for index in indices:
            path = folder / f"{slug(setting.name)}_{slug(cell.planner)}_ep{index}.rrd"
            record_episode(env, planner, plan.seed + index, path)
            files.append(path)
    return files
