"""What ``sched`` costs per decision: a gap's planning after each fix, a goal's table, episodes/s.

    python scripts/bench_schedule.py [--map gen:1006] [--price 60] [--episodes 5]
                                     [--settings 1:independent,4:stratified]

For each prediction setting (``SPREAD`` particles per belief particle, independent or
stratified draws: ``uwloc.planners.schedule``) the single planner plays seeds 0..episodes-1
twice on one env: first with empty tables (each goal's table filled as the episode asks:
the cold cost a deployed robot pays once per goal), then again with the tables kept (what
calibration and evaluation mostly pay, many tasks sharing a map's goals). Prints wall seconds
per episode of both passes, and the planning of each gap (``ScheduleCore.gaps``, a fork of
the live belief predicted along the path) in the second pass: median and p99 in ms. One core
(``OMP_NUM_THREADS=1``); the machine is shared, so run it alone.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time

import numpy as np

from uwloc.planners import schedule
from uwloc.planners.episode import run_episode
from uwloc.sim.env import LocalizeEnv


def measure(map_name: str, price: float, episodes: int) -> dict[str, float]:
    env = LocalizeEnv(map=map_name)
    planner = schedule.Schedule(env, price)
    gaps = planner.core.gaps
    times: list[float] = []

    def timed(envs):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        out = gaps(envs)
        times.append(time.perf_counter() - t)
        return out

    planner.core.gaps = timed  # type: ignore[method-assign]
    out: dict[str, float] = {}
    for label in ("cold", "warm"):
        times.clear()
        t = time.perf_counter()
        fixes = sum(run_episode(env, planner, s).localizations for s in range(episodes))
        out[f"{label} s/episode"] = (time.perf_counter() - t) / episodes
        out[f"{label} fixes/episode"] = fixes / episodes
    ms = np.array(times) * 1e3
    out["gap median ms"], out["gap p99 ms"] = float(np.median(ms)), float(np.quantile(ms, 0.99))
    out["gaps"] = len(ms)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--map", default="gen:1006")
    p.add_argument("--price", type=float, default=60.0)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--settings", default="1:independent,4:stratified",
                   help="SPREAD:independent|stratified, comma-separated")
    args = p.parse_args()
    print(f"sched:price={args.price:g} on {args.map}, seeds 0..{args.episodes - 1}")
    for setting in args.settings.split(","):
        spread, draws = setting.split(":")
        if draws not in ("independent", "stratified"):
            p.error(f"--settings: draws must be independent or stratified, got {draws!r}")
        schedule.SPREAD, schedule.STRATIFIED = int(spread), draws == "stratified"
        r = measure(args.map, args.price, args.episodes)
        print(f"x{spread} {draws:11s}  cold {r['cold s/episode']:6.2f} s/episode, "
              f"warm {r['warm s/episode']:6.2f} s/episode ({r['warm fixes/episode']:.1f} "
              f"fixes), gap planning median {r['gap median ms']:.1f} ms, "
              f"p99 {r['gap p99 ms']:.1f} ms over {r['gaps']} gaps")


if __name__ == "__main__":
    main()
