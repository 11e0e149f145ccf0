"""Episode tasks: the start and goal cells of one episode.

Maps with ``S`` and ``G`` cells (``train``) use them. Other maps (the harbours, generated maps)
draw what is missing per episode from open water of the largest water body, at least
``min_steps`` steps apart along the navigator's route, as in the paper; a map with only ``S``
(or only ``G``) draws the other end under the same minimum. The draw depends only on the
generator passed in; a map that cannot offer the minimum is refused, never given a short task.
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
    fixed = gmap.start if gmap.start is not None else gmap.goal
    for _ in range(MAX_TRIES):
        # the fixed end, or a random one; the other end among cells far enough from it
        anchor = fixed or _cell(cells[rng.integers(len(cells))])
        # the candidates' lengths by flat index (one take, not a two-axis fancy index)
        lengths = planner.route_to(anchor).steps.ravel().take(_flat_cells(planner, open_clearance))
        far = cells[(lengths >= min_steps) & np.isfinite(lengths)]  # inf: no route at all
        if len(far):
            other = _cell(far[rng.integers(len(far))])
            if gmap.start is not None:  # route lengths are measured towards the goal
                back = planner.route_to(other).steps[gmap.start]
                if not (np.isfinite(back) and back >= min_steps):
                    continue
                return gmap.start, other
            return other, anchor
    if gmap.start is not None:
        where = f"from the map's S cell {gmap.start}"
    elif gmap.goal is not None:
        where = f"from the map's G cell {gmap.goal}"
    else:
        where = f"in {MAX_TRIES} draws"
    raise UwlocError(
        f"{gmap.source}: found no start and goal at least {min_steps:g} steps apart {where}; "
        "lower min_path_steps or use a larger map"
    )


def _cell(rc: np.ndarray) -> Cell:
    return int(rc[0]), int(rc[1])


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


@lru_cache(maxsize=32)
def _flat_cells(planner: RoutePlanner, open_clearance: float) -> np.ndarray:
    """:func:`_candidate_cells` as flat indices into the map's grid."""
    cells = _candidate_cells(planner, open_clearance)
    flat = cells[:, 0] * planner.map.shape[1] + cells[:, 1]
    flat.flags.writeable = False
    return flat
