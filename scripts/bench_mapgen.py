"""What generated maps cost: generating grids, building a family's assets, holding them.

    python scripts/bench_mapgen.py [--family gen:0-63] [--particles 100] [--cache DIR]

Prints the time to generate the family's grids, the time to build every member's assets (scene,
collision field, route planner) with an empty disk cache and again from the disk cache, the
memory one env holds once it has visited every member, and reset and step speed as the env
switches maps. Without ``--cache`` the disk cache starts empty (a temporary folder); with a
filled one, both envs load from disk. Timings on a shared machine are noisy; memory is
resident set size (RSS) growth.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import tempfile
import time

import numpy as np


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", default="gen:0-63")
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--cache", default=None, help="disk cache folder (default: a new one)")
    args = parser.parse_args()
    os.environ["UWLOC_CACHE_DIR"] = args.cache or tempfile.mkdtemp(prefix="uwloc-bench-mapgen-")
    print(f"disk cache {os.environ['UWLOC_CACHE_DIR']}")

    from uwloc.sim import assembly
    from uwloc.sim.env import LocalizeEnv
    from uwloc.sim.mapgen import generate
    from uwloc.sim.maps import family_members

    members = family_members(args.family)
    n = len(members)
    seeds = [int(m.split(":")[1]) for m in members]
    tic = time.perf_counter()
    kinds = [generate(s).kind for s in seeds]
    grid_s = time.perf_counter() - tic
    mix = ", ".join(f"{k} {kinds.count(k)}" for k in sorted(set(kinds)))
    print(f"{args.family}: {n} maps ({mix})")
    print(f"  generate grids          {grid_s:7.2f} s  ({1e3 * grid_s / n:.1f} ms per map)")

    base = rss_mib()
    env = LocalizeEnv(map=args.family, n_particles=args.particles)
    tic = time.perf_counter()
    for seed in range(n):  # seed s plays member s mod n: one episode start per member
        env.reset(seed=seed)
    cold_s = time.perf_counter() - tic
    held = rss_mib() - base
    first = "disk hit" if args.cache else "cold"
    print(f"  build assets, {first:<9} {cold_s:7.2f} s  ({cold_s / n:.2f} s per map, "
          "scene + field + planner, first env)")
    print(f"  memory held by one env  {held:7.0f} MiB ({held / n:.1f} MiB per map, RSS growth)")

    assembly._MEMORY.clear()
    base = rss_mib()
    warm = LocalizeEnv(map=args.family, n_particles=args.particles)
    tic = time.perf_counter()
    for seed in range(n):
        warm.reset(seed=seed)
    warm_s = time.perf_counter() - tic
    held = rss_mib() - base
    print(f"  build assets, disk hit  {warm_s:7.2f} s  ({warm_s / n:.2f} s per map, a second "
          "env or worker)")
    print(f"  memory, second env      {held:7.0f} MiB ({held / n:.1f} MiB per map)")

    tic = time.perf_counter()
    steps = episodes = 0
    routes = []
    for seed in range(n, 5 * n):
        warm.reset(seed=seed)
        routes.append(warm.navigator.path_steps)
        episodes += 1
        done = False
        while not done and steps < 20_000:
            _, _, term, trunc, _ = warm.step(0 if steps % 4 else 1)  # (M3x,L)'s mix
            done = term or trunc
            steps += 1
    loop_s = time.perf_counter() - tic
    print(f"  episodes across members {episodes / loop_s:7.1f} episodes/s, {steps / loop_s:.0f} "
          "steps/s (m3xl action mix, every reset switches map)")
    q = np.percentile(routes, [0, 10, 50, 90, 100])
    print(f"  drawn routes (steps)    min {q[0]:.0f}, p10 {q[1]:.0f}, median {q[2]:.0f}, "
          f"p90 {q[3]:.0f}, max {q[4]:.0f} over {len(routes)} episodes")


if __name__ == "__main__":
    main()
