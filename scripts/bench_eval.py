"""Benchmark: the issue's evaluation budget (100 episodes x 5 planners x 3 maps) and how its
wall time scales with local workers. Target: at most 5 minutes on 2 cores.

    python scripts/bench_eval.py                      # workers 1 and 2, 100 episodes
    python scripts/bench_eval.py --workers 1,2,4 --episodes 50

Prints one line per worker count (wall time, episodes/s, env steps/s, speed-up) and checks
that every worker count produced the same episodes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from uwloc.eval.evaluate import evaluate
from uwloc.eval.experiments import MAPS, map_setting
from uwloc.eval.plan import grid_plan

WANTED = ("riskrl", "baserl", "m2xl", "m3xl", "tp:0.02")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", default="1,2", help="worker counts to time")
    p.add_argument("--planners", default=",".join(WANTED), help="comma-separated planner specs")
    p.add_argument("--particles", type=int, default=100)
    args = p.parse_args()
    planners = args.planners.split(",")
    settings = [map_setting(m, n_particles=args.particles) for m in MAPS]
    plan = grid_plan(planners, settings, args.episodes)
    n = len(plan.tasks())
    print(f"{n} episodes: {args.episodes} x {len(planners)} planners ({', '.join(planners)}) "
          f"x {len(MAPS)} maps, {args.particles} particles")
    print(f"{'workers':>7} {'wall s':>8} {'episodes/s':>11} {'steps/s':>9} {'speed-up':>9}")
    reference = None
    base_wall = None
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (int(w) for w in args.workers.split(",")):
            tic = time.perf_counter()
            report = evaluate(plan, Path(tmp) / f"w{workers}", workers=workers, plots=False,
                              progress=False)
            wall = time.perf_counter() - tic
            steps = sum(r["steps"] for r in report.rows)
            base_wall = base_wall or wall
            print(f"{workers:>7} {wall:>8.1f} {n / wall:>11.1f} {steps / wall:>9.0f} "
                  f"{base_wall / wall:>9.2f}")
            outcome = [(r["spec"], r["setting"], r["seed"], r["success"], r["failure"],
                        r["localizations"], r["steps"]) for r in report.rows]
            if reference is None:
                reference = outcome
            elif outcome != reference:
                raise SystemExit(f"results with {workers} workers differ from the first run")
    print("identical episodes for every worker count; budget: 300 s on 2 cores")


if __name__ == "__main__":
    main()
