"""Recorded vs unrecorded episode cost (issue 4: recording must stay within 2x).

    python scripts/bench_record.py                       # the default matrix below
    python scripts/bench_record.py --case train:tp:0.02:100 --episodes 30

A case is MAP:PLANNER:PARTICLES (the planner spec may itself contain a colon). Prints one row
per case: per-episode medians, the ratios of total recorded over total unrecorded time (wall and
CPU), the mean file size and the first recording of the process. Exits 1 if any total wall-time
ratio exceeds the limit.

Recorded and unrecorded runs of each seed alternate, so a busy machine slows both; wall time
and process CPU time (which includes Rerun's writer threads) are both reported, since a writer
thread could hide wall time on an idle core but not CPU time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from uwloc.planners.base import Planner, make_planner
from uwloc.planners.episode import run_episode
from uwloc.record.episode import record_episode
from uwloc.sim.env import LocalizeEnv

DEFAULT_CASES = (
    "train:tp:0.02:100",
    "train:m3xl:100",
    "chesapeake:tp:0.02:100",
    "st_thomas:tp:0.02:100",
    "train:tp:0.02:1000",
)
LIMIT = 2.0

WARMUP_EPISODES = 3  # the first recording in a process pays for Rerun's start-up


@dataclass(frozen=True)
class Overhead:
    """Per-episode medians (ms) and total ratios, recorded over unrecorded."""

    episodes: int
    mean_steps: float
    plain_wall_ms: float
    recorded_wall_ms: float
    plain_cpu_ms: float
    recorded_cpu_ms: float
    wall_ratio: float  # sum of recorded wall times / sum of unrecorded ones
    cpu_ratio: float
    mean_file_kb: float
    first_recording_ms: float  # the first file in the process, Rerun start-up included


def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3, out


def recording_overhead(env: LocalizeEnv, planner: Planner, seeds: Iterable[int],
                       repeats: int = 1, out_dir: str | Path | None = None,
                       progress: bool = True) -> Overhead:
    """Time every seed ``repeats`` times unrecorded and recorded (alternating)."""
    seeds = list(seeds)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        path = Path(tmp) / "episode.rrd"
        first, _, _ = _timed(lambda: record_episode(env, planner, seeds[0], path))
        for seed in seeds[:WARMUP_EPISODES]:
            run_episode(env, planner, seed)
            record_episode(env, planner, seed, path)
        rows = []
        jobs = [s for _ in range(repeats) for s in seeds]
        for seed in tqdm(jobs, desc="episodes", disable=not progress, leave=False, unit="ep"):
            pw, pc, result = _timed(lambda s=seed: run_episode(env, planner, s))
            rw, rc, _ = _timed(lambda s=seed: record_episode(env, planner, s, path))
            rows.append((pw, pc, rw, rc, result.steps, path.stat().st_size / 1024))
    a = np.array(rows)
    return Overhead(
        episodes=len(rows),
        mean_steps=float(a[:, 4].mean()),
        plain_wall_ms=float(np.median(a[:, 0])),
        recorded_wall_ms=float(np.median(a[:, 2])),
        plain_cpu_ms=float(np.median(a[:, 1])),
        recorded_cpu_ms=float(np.median(a[:, 3])),
        wall_ratio=float(a[:, 2].sum() / a[:, 0].sum()),
        cpu_ratio=float(a[:, 3].sum() / a[:, 1].sum()),
        mean_file_kb=float(a[:, 5].mean()),
        first_recording_ms=first,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--case", action="append", help="MAP:PLANNER:PARTICLES (repeatable)")
    ap.add_argument("--episodes", type=int, default=20, help="seeds per case")
    ap.add_argument("--repeats", type=int, default=3, help="runs of every seed")
    args = ap.parse_args()
    header = (f"{'case':28s} {'steps':>6s} {'plain ms':>9s} {'rec ms':>8s} {'wall x':>7s} "
              f"{'cpu x':>6s} {'file KB':>8s} {'1st rec ms':>10s}")
    print(header)
    worst = 0.0
    for case in args.case or DEFAULT_CASES:
        map_name, rest = case.split(":", 1)
        planner_spec, particles = rest.rsplit(":", 1)
        env = LocalizeEnv(map=map_name, n_particles=int(particles))
        planner = make_planner(planner_spec, env_config=env.config, env=env)
        o = recording_overhead(env, planner, range(args.episodes), repeats=args.repeats)
        worst = max(worst, o.wall_ratio)
        print(f"{case:28s} {o.mean_steps:6.0f} {o.plain_wall_ms:9.1f} {o.recorded_wall_ms:8.1f} "
              f"{o.wall_ratio:7.2f} {o.cpu_ratio:6.2f} {o.mean_file_kb:8.0f} "
              f"{o.first_recording_ms:10.0f}", flush=True)
    verdict = "within" if worst <= LIMIT else "OVER"
    print(f"worst wall-time ratio {worst:.2f}: {verdict} the {LIMIT:g}x limit")
    return 0 if worst <= LIMIT else 1


if __name__ == "__main__":
    sys.exit(main())
