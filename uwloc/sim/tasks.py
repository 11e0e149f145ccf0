"""Episode tasks: the start and goal cells of one episode.

Maps with ``S`` and ``G`` cells (``train``) use them. Other maps (the harbours) draw a start and a
goal per episode from open water of the largest water body, at least ``min_steps`` steps apart
along the navigator's route, as in the paper; the draw depends only on the generator passed in.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from uwloc.errors import UwlocError
from uwloc.sim.maps import Cell, GridMap
from uwloc.sim.navigation import RoutePlanner

MAX_TRIES = 64


def draw_task(gmap: GridMap, planner: RoutePlanner, rng: np.random.Generator,
              min_steps: float = 50.0, open_clearance: float = 1.0) -> tuple[Cell, Cell]:
    """Start and goal for one episode (fixed ones from the map win)."""
    if gmap.start is not None and gmap.goal is not None:
        return gmap.start, gmap.goal
    cells = _candidate_cells(planner, open_clearance)
    for _ in range(MAX_TRIES):
        goal = gmap.goal or tuple(int(v) for v in cells[rng.integers(len(cells))])
        if gmap.start is not None:
            return gmap.start, goal  # type: ignore[return-value]
        steps = planner.route_to(goal).steps  # type: ignore[arg-type]
        far = cells[steps[cells[:, 0], cells[:, 1]] >= min_steps]
        if len(far):
            start = tuple(int(v) for v in far[rng.integers(len(far))])
            return start, goal  # type: ignore[return-value]
    raise UwlocError(
        f"{gmap.source}: found no start and goal at least {min_steps:g} steps apart "
        f"in {MAX_TRIES} draws; lower min_path_steps or use a larger map"
    )


@lru_cache(maxsize=32)
def _candidate_cells(planner: RoutePlanner, open_clearance: float) -> np.ndarray:
    """(k, 2) cells tasks are drawn from: traversable water of the planner's map's largest
    water body, away from rock where there is room (once per map, not per episode)."""
    pool = planner.traversable & planner.map.main_component()
    spacious = pool & (planner.clearance >= open_clearance)
    if spacious.sum() >= 2:
        pool = spacious
    cells = np.argwhere(pool)
    cells.flags.writeable = False  # shared by every episode
    return cells
