"""What the route's floor costs per replan: ``route_fix_risk`` on drawn routes of a map.

    python scripts/bench_floor.py [--maps chesapeake,train] [--routes 20] [--calls 3000]

The env computes the floor (``uwloc.estimation.lookahead``) after every replan, i.e. after
every LOCALIZE. Per call, in microseconds of this process's CPU time (the machine is shared),
interleaved so both see the same load: the compiled kernel the env uses and the numpy probes
it replaced (``probed_fix_risk``); plus the kernels' first call in this process: numba
compiles them, or loads them from its disk cache (``NUMBA_CACHE_DIR=$(mktemp -d)`` for a
cold compile).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time
from collections.abc import Callable

import numpy as np

from uwloc.estimation.lookahead import RouteRisk, probed_fix_risk, route_fix_risk
from uwloc.sim.env import LocalizeEnv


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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="chesapeake,train")
    p.add_argument("--routes", type=int, default=20)
    p.add_argument("--calls", type=int, default=3000)
    args = p.parse_args()
    first = True
    for name in args.maps.split(","):
        env = LocalizeEnv(map=name, n_particles=100)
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


if __name__ == "__main__":
    main()
