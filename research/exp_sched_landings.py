"""Does ``sched``'s nominal landing bias the gaps it picks?

    python research/exp_sched_landings.py --map gen:1004 --price 60 --tasks 30

``sched`` prices the fixes after a gap from the cell its path nominally reaches after ``k``
moves (``uwloc.planners.schedule``: a dynamic programme over the route's cells). The fix
really lands where the vehicle drifted to. If the cost to go from the real landing cells
exceeded the nominal one more for long gaps than for short ones, the schedule would pick gaps
too long, and pricing the expected landing (the fork's particles over cells, off-route rows
included) would pay. This plays the single planner at one price on the calibration's private
tasks (the robot's own model, seeds ``2**41 + k``; no judged episode), and at every planned
fix compares the nominal cell's cost to go with that of the cell the fix really landed in
(both from the planner's own table, solved on demand), by gap length.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from uwloc.planners.calibration import CALIBRATION_SEED, robot_model
from uwloc.planners.schedule import Schedule
from uwloc.sim.env import LOCALIZE, LocalizeEnv, make_config

GAP_BINS = ((1, 3), (4, 8), (9, 20), (21, 80))


def landings(name: str, price: float, tasks: int) -> np.ndarray:
    """(fixes, 4): gap, landed in the nominal cell, cost to go from it, from the real one."""
    env = LocalizeEnv(robot_model(make_config(map=name)))
    planner = Schedule(env, price)
    core, batch = planner.core, planner._batch
    rows = []
    for t in range(tasks):
        obs, info = env.reset(seed=CALIBRATION_SEED + t)
        planner.reset(CALIBRATION_SEED + t)
        nominal: tuple[int, int] | None = None
        done = False
        while not done:
            planning = bool(batch._plan[0])
            action = planner.act(obs, info)
            if planning:  # the gap just planned: where its last move nominally lands
                nav, gap = env.navigator, int(batch._left[0]) + 1
                path = nav.waypoints[nav.index:]
                nominal = (gap, nav.planner.node(path[gap])) if gap < len(path) - 1 else None
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if action == LOCALIZE and nominal is not None:
                gap, cell = nominal
                real = env.navigator.planner.node(info["fix"])
                rows.append((gap, cell == real, core.value(env, cell), core.value(env, real)))
                nominal = None
    return np.array(rows, dtype=float).reshape(-1, 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--map", default="gen:1004")
    parser.add_argument("--price", type=float, default=60.0)
    parser.add_argument("--tasks", type=int, default=30)
    args = parser.parse_args()
    a = landings(args.map, args.price, args.tasks)
    if not len(a):
        print(f"{args.map} at price {args.price:g}: no planned fix")
        return
    print(f"{args.map} at price {args.price:g}, {args.tasks} private tasks: {len(a)} fixes, "
          f"mean gap {a[:, 0].mean():.1f}, {a[:, 1].mean():.0%} in the nominal cell; cost to "
          f"go nominal {a[:, 2].mean():.2f}, real {a[:, 3].mean():.2f} "
          f"({np.mean(a[:, 3] - a[:, 2]):+.3f})")
    for lo, hi in GAP_BINS:
        m = (a[:, 0] >= lo) & (a[:, 0] <= hi)
        if m.any():
            print(f"  gaps {lo:2d}-{hi:2d}: {m.sum():4d} fixes, {a[m, 1].mean():4.0%} in the "
                  f"nominal cell, real minus nominal {np.mean(a[m, 3] - a[m, 2]):+.3f} "
                  f"(nominal {a[m, 2].mean():.2f})")


if __name__ == "__main__":
    main()
