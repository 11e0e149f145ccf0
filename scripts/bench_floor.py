"""What the route's floors cost: ``route_fix_risk`` per replan, the L-M floor per goal.

    python scripts/bench_floor.py [--maps chesapeake,train] [--routes 20] [--calls 3000]
                                  [--subdivisions 3,7]

The env computes the floor (``uwloc.estimation.lookahead``) after every replan, i.e. after
every LOCALIZE. Per call, in microseconds of this process's CPU time (the machine is shared),
interleaved so both see the same load: the compiled kernel the env uses and the numpy probes
it replaced (``probed_fix_risk``); plus the kernels' first call in this process: numba
compiles them, or loads them from its disk cache (``NUMBA_CACHE_DIR=$(mktemp -d)`` for a
cold compile).

The L-M floor (``uwloc.estimation.lm_floor``, ``info["floor_lm"]``) is solved once per map and
goal, where it is read: per drawn task, CPU time of a fresh floor read at the start (the
solve of every lattice point L-M play can reach from there), the points solved, and a read
of 100 particles once solved; per reset, ``env.reset`` on the drawn tasks with the env's
floor cache emptied before each (every reset a new goal, as on ``chesapeake``) and kept
(``train``'s one goal), for each lattice subdivision (``--subdivisions``; the env uses
``lm_floor.DEFAULT_SUBDIVISIONS``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time
from collections.abc import Callable

import numpy as np

from uwloc.estimation import lm_floor
from uwloc.estimation.lm_floor import Lattice, LMFloor, RouteTree
from uwloc.estimation.lookahead import RouteRisk, probed_fix_risk, route_fix_risk
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.navigation import route_tree_arrays


def floor_of(risk: Callable[..., np.ndarray],
             env: LocalizeEnv) -> Callable[[np.ndarray], RouteRisk]:
    """What the env does after a replan, with ``risk`` as the per-move fix risk."""
    b = env.belief
    return lambda w: RouteRisk(risk(b.field, b.motion, w, b.spacing, env.goal))


def per_call_us(f: Callable[[np.ndarray], object], routes: list[np.ndarray], calls: int) -> float:
    tic = time.process_time()
    for i in range(calls):
        f(routes[i % len(routes)])
    return (time.process_time() - tic) / calls * 1e6


def lm_floor_costs(env: LocalizeEnv, seeds: range, subdivisions: int) -> str:
    """One line: the L-M floor's cost per goal and per reset on ``env``'s drawn tasks."""
    b, gmap = env.belief, env.map
    tic = time.process_time()
    lattice = Lattice.of(b.field, gmap.shape, gmap.cell_size, subdivisions)
    lattice_ms = (time.process_time() - tic) * 1e3
    solve, solved, values = [], [], []
    read_us = 0.0
    for seed in seeds:
        env.reset(seed=seed)
        nav = env.navigator
        assert nav.route is not None
        tree = RouteTree(*route_tree_arrays(nav.planner, nav.route), gmap.shape, gmap.cell_size)
        start = gmap.cell_center(env.start_cell)[None]
        LMFloor(b.field, b.motion, tree, env.goal, b.spacing, lattice).at(start)  # warm
        tic = time.process_time()
        floor = LMFloor(b.field, b.motion, tree, env.goal, b.spacing, lattice)
        values.append(floor.at(start))
        solve.append((time.process_time() - tic) * 1e3)
        solved.append(int(floor.solved.sum()))
        particles = start + np.random.default_rng(seed).normal(0.0, 3.0, size=(100, 2))
        floor.at(particles)
        tic = time.process_time()
        for _ in range(200):
            floor.at(particles, b.weights)
        read_us += (time.process_time() - tic) / 200 * 1e6 / len(seeds)
    return (f"s={subdivisions}: lattice {len(lattice.live)} points ({lattice_ms:.1f} ms once "
            f"per map); per goal: solve {np.median(solve):.2f} ms median (max "
            f"{np.max(solve):.2f}), {np.mean(solved):.0f} points solved, floor at start "
            f"{np.mean(values):.3f}; read of 100 particles {read_us:.1f} us")


def reset_costs(env: LocalizeEnv, seeds: range) -> str:
    """``env.reset`` per call (ms) on the drawn tasks: with the floor cache emptied before
    (a new goal, as on ``chesapeake``), and the same task again (the goal's floor cached)."""
    env.reset(seed=seeds[0])  # the map's lattice is built here, once
    new, cached = 0.0, 0.0
    for seed in seeds:
        env._lm_floors.clear()
        tic = time.process_time()
        env.reset(seed=seed)  # a new goal: its floor solved
        mid = time.process_time()
        env.reset(seed=seed)  # the same goal again: its floor from the cache
        new, cached = new + mid - tic, cached + time.process_time() - mid
    out = {"new goal": new / len(seeds) * 1e3, "cached": cached / len(seeds) * 1e3}
    return (f"env.reset (s={lm_floor.DEFAULT_SUBDIVISIONS}) {out['new goal']:.2f} ms with a "
            f"new goal, {out['cached']:.2f} ms with the goal's floor cached")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="chesapeake,train")
    p.add_argument("--routes", type=int, default=20)
    p.add_argument("--calls", type=int, default=3000)
    p.add_argument("--subdivisions", default="3,7",
                   help="lattice subdivisions of the L-M floor to time (comma-separated)")
    args = p.parse_args()
    first = True
    for name in args.maps.split(","):
        env = LocalizeEnv(map=name, n_particles=100, floor_lm=True)
        b = env.belief
        if first:  # before any reset, which computes a floor
            start = env.map.cell_center(env.map.start or (0, 0))
            tic = time.perf_counter()
            route_fix_risk(b.field, b.motion, np.stack([start, start + 1.0]), b.spacing)
            print(f"first call (compile or cache load): {time.perf_counter() - tic:.2f} s")
            first = False
        routes = []
        for seed in range(args.routes):
            env.reset(seed=seed)
            routes.append(env.navigator.waypoints.copy())

        kernel, numpy = floor_of(route_fix_risk, env), floor_of(probed_fix_risk, env)
        kernel(routes[0]), numpy(routes[0])
        times = {"kernel": [], "numpy": []}
        for _ in range(3):  # interleaved rounds
            times["kernel"].append(per_call_us(kernel, routes, args.calls))
            times["numpy"].append(per_call_us(numpy, routes, args.calls // 3))
        moves = np.mean([len(r) - 1 for r in routes])
        print(f"{name}: {moves:.0f} moves per route; per replan (median of 3 rounds) "
              f"kernel {np.median(times['kernel']):.1f} us, numpy {np.median(times['numpy']):.1f}"
              " us")
        for sub in args.subdivisions.split(","):
            print(f"{name}: L-M floor {lm_floor_costs(env, range(args.routes), int(sub))}",
                  flush=True)
        print(f"{name}: {reset_costs(env, range(args.routes))}", flush=True)


if __name__ == "__main__":
    main()
