"""The best localization schedule there is on a map with exact fixes, against the threshold planner.

With exact fixes and no other measurement, the robot's belief between two fixes is a function of
the last fix position and the number of moves since it, so a policy needs nothing but those two:
after a fix at ``x``, move ``k(x)`` times, then localize. This script finds the best ``k(x)`` by
dynamic programming over fix positions (binned), for the Lagrangian ``localizations + lambda *
P(failure)``, with transitions sampled from CC-POMCP's generative model of the env; then it plays
the schedule in the real env (MuJoCo and the particle filter) on held-out seeds and prints its
distance to the threshold frontier there (``tp_frontier.py``'s cached sweep).

That bounds what any policy of ``(p_hat, d_hat, previous action)`` can gain over the threshold
planner: RiskRL sees less than the fix position. Results and their reading are in ``docs/rl.md``.

    python research/exp_schedule_bound.py                 # lambda 10..30 on seeds 100,100..100,499
    python research/exp_schedule_bound.py --lambdas 14,18 --rollouts 512
"""

from __future__ import annotations

import argparse
import math
import random
import time
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
from tp_frontier import add_sweep_args, frontier
from tqdm import tqdm

from uwloc.eval.rollout import run_episodes, summarize
from uwloc.planners.base import LOCALIZE, MOVE
from uwloc.planners.generative import GenerativeModel, SimState
from uwloc.sim.env import LocalizeEnv

DONE = -1  # bin index of a rollout that has ended (goal or failure) by a step


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_sweep_args(p)
    p.add_argument("--lambdas", default="10,14,18,22,26,30",
                   help="prices of a failure, in localizations")
    p.add_argument("--by", choices=("position", "d_hat"), default="position",
                   help="what a schedule knows of a fix: its position, or only d_hat there")
    p.add_argument("--bin", type=float, default=0.5,
                   help="bin of a fix position (cells) or of d_hat (steps)")
    p.add_argument("--rollouts", type=int, default=256, help="simulated rollouts per bin")
    p.add_argument("--horizon", type=int, default=90, help="most moves between two fixes")
    return p.parse_args()


class FixTable:
    """Sampled outcomes of moving from each binned fix position without localizing.

    Bins aggregate fix positions: a bin's rollouts start from fix positions that rollouts
    actually reached in it (collected by a first, discovering pass), so its outcomes average over
    where in the bin fixes fall. ``ends[b]`` is an ``(rollouts, horizon)`` array: the bin the
    robot is in after ``k + 1`` moves from a fix in bin ``b``, or :data:`DONE` once the rollout
    has ended; ``fails[b, k]`` is the share of rollouts that failed within ``k + 1`` moves. Bin 0
    is the start (with the navigator's first path), never a destination.
    """

    def __init__(self, gm: GenerativeModel, start: SimState,
                 key: Callable[[float, float], Hashable], rollouts: int, horizon: int,
                 seed: int = 0, pool: int = 64, discover: int = 32) -> None:
        self.gm, self._key, self.horizon, self.pool_size = gm, key, horizon, pool
        self.rng = random.Random(seed)
        self.start_state = start
        self.index: dict[Hashable, int] = {}
        self.pools: list[list[tuple[float, float]]] = [[(start.x, start.y)]]
        self.start = 0
        queue = [0]
        bar = tqdm(desc="discovering fix positions", unit="bin")
        while queue:  # every bin reached is explored once, from its first point
            b = queue.pop()
            before = len(self.pools)
            self._rollouts(b, discover, register=True)
            queue.extend(range(before, len(self.pools)))
            bar.update()
        bar.close()
        self.points = np.array([p[0] for p in self.pools])
        ends, fails = zip(*(self._rollouts(b, rollouts, register=False)
                            for b in tqdm(range(len(self.pools)), desc="sampling fix outcomes",
                                          unit="bin")), strict=True)
        self.ends = np.stack(ends)
        self.fails = np.stack(fails)

    def __len__(self) -> int:
        return len(self.pools)

    def _land(self, x: float, y: float) -> int:
        key = self._key(x, y)
        b = self.index.get(key)
        if b is None:
            b = self.index[key] = len(self.pools)
            self.pools.append([])
        if len(self.pools[b]) < self.pool_size:
            self.pools[b].append((x, y))
        return b

    def lookup(self, xy: np.ndarray) -> int:
        """The bin of a fix position, or the nearest explored one."""
        b = self.index.get(self._key(float(xy[0]), float(xy[1])))
        if b is not None:
            return b
        d = np.hypot(*(self.points[1:] - xy).T)
        return int(np.argmin(d)) + 1

    def state(self, b: int, i: int) -> SimState:
        """The i-th rollout's state right after a fix in bin b (the start for bin 0)."""
        if b == self.start:
            s = self.start_state
            return SimState(s.x, s.y, s.mx, s.my, s.path, s.idx, 0, s.wx, s.wy)
        x, y = self.pools[b][i % len(self.pools[b])]
        return SimState(x, y, x, y, self.gm.paths.from_point(x, y), 0, 0, x, y)

    def _rollouts(self, b: int, n: int, register: bool) -> tuple[np.ndarray, np.ndarray]:
        ends = np.full((n, self.horizon), DONE, dtype=np.int32)
        failed_at = np.full(n, self.horizon, dtype=np.int64)
        for i in range(n):
            st = self.state(b, i)
            for k in range(self.horizon):
                _, cost, done = self.gm.move(st, self.rng)
                if done:
                    if cost > 0:
                        failed_at[i] = k
                    break
                ends[i, k] = (self._land(st.x, st.y) if register
                              else self.lookup(np.array([st.x, st.y])))
        fails = (failed_at[:, None] <= np.arange(self.horizon)).mean(0)
        return ends, fails


def solve(table: FixTable, lam: float, tol: float = 1e-7) -> np.ndarray:
    """Moves before the next fix, per bin, minimising ``localizations + lam * P(failure)``."""
    value = np.zeros(len(table) + 1)  # last entry: an ended rollout costs nothing more
    alive = table.ends != DONE
    for _ in range(10_000):
        q = lam * table.fails + (alive * (1.0 + value[table.ends])).mean(1)
        new = np.append(q.min(1), 0.0)
        if np.abs(new - value).max() < tol:
            break
        value = new
    return q.argmin(1) + 1


def predict(table: FixTable, moves: np.ndarray, tol: float = 1e-9) -> tuple[float, float]:
    """The model's P(failure) and expected localizations of a schedule, from the start."""
    rows = np.arange(len(moves))
    k = moves - 1
    ends = table.ends[rows, :, k]  # (bins, rollouts)
    fail = table.fails[rows, k]
    alive = ends != DONE
    f = np.zeros(len(moves) + 1)
    loc = np.zeros(len(moves) + 1)
    for _ in range(10_000):
        nf = np.append(fail + (alive * f[ends]).mean(1), 0.0)
        nl = np.append((alive * (1.0 + loc[ends])).mean(1), 0.0)
        if max(np.abs(nf - f).max(), np.abs(nl - loc).max()) < tol:
            break
        f, loc = nf, nl
    return float(f[table.start]), float(loc[table.start])


def simulate(table: FixTable, moves: np.ndarray, episodes: int, seed: int = 1
             ) -> tuple[float, float]:
    """P(failure) and localizations of a schedule in the generative model itself, with the fix
    positions as they fall (not binned): how much of the model's figure is binning."""
    gm, rng = table.gm, random.Random(seed)
    failures = fixes = 0
    for _ in range(episodes):
        st = table.state(table.start, 0)
        limit, since = int(moves[table.start]), 0
        while True:
            if since >= limit:
                gm.localize(st, rng)
                fixes += 1
                limit, since = int(moves[table.lookup(np.array([st.x, st.y]))]), 0
                continue
            _, cost, done = gm.move(st, rng)
            since += 1
            if done:
                failures += cost > 0
                break
    return failures / episodes, fixes / episodes


class Schedule:
    """Localize after ``moves[bin of the last fix]`` moves; the fix is the belief mean after a
    LOCALIZE (exact fixes) and the start before the first."""

    def __init__(self, table: FixTable, moves: np.ndarray, name: str) -> None:
        self.table, self.moves, self.name = table, moves, name
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.since, self.limit, self.last = 0, int(self.moves[self.table.start]), MOVE

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        if self.last == LOCALIZE:
            self.limit = int(self.moves[self.table.lookup(info["belief_mean"])])
            self.since = 0
        self.last = LOCALIZE if self.since >= self.limit else MOVE
        self.since += 1
        return self.last


def main() -> None:
    args = parse_args()
    fit, _, _ = frontier(args)
    first, n = (int(x) for x in args.seeds.split(":"))
    env = LocalizeEnv(map=args.map)
    if not env.belief.fix.exact:
        raise SystemExit("the schedule bound needs exact fixes (filter_fix.kind=exact)")
    env.reset(seed=first)
    gm = GenerativeModel(env)
    gm.reset(first)
    start = gm.root(0).sample(random.Random(0))
    t0 = time.perf_counter()
    if args.by == "position":
        size = args.bin * env.map.cell_size

        def key(x: float, y: float) -> Hashable:
            return math.floor(x / size), math.floor(y / size)
    else:
        nav = env.navigator

        def key(x: float, y: float) -> Hashable:
            return math.floor(nav.steps_to_goal(np.array([x, y])) / args.bin)
    table = FixTable(gm, start, key, args.rollouts, args.horizon)
    print(f"{len(table)} bins of {args.by} ({args.bin:g}), {args.rollouts} rollouts each, "
          f"{time.perf_counter() - t0:.0f} s")
    for lam in (float(x) for x in args.lambdas.split(",")):
        moves = solve(table, lam)
        f_model, l_model = predict(table, moves)
        f_sim, l_sim = simulate(table, moves, 4000)
        planner = Schedule(table, moves, f"schedule, lambda {lam:g}")
        s = summarize(run_episodes(env, planner, range(first, first + n), progress=False))
        f, loc = s["failure_rate"], s["mean_localizations"]
        print(f"lambda {lam:g}: model {f_model:.3f} / {l_model:.2f}, simulated {f_sim:.3f} / "
              f"{l_sim:.2f}; env failure {f:.3f}, "
              f"localizations {loc:.2f}, distance to TP {loc - fit(f):+.2f}", flush=True)


if __name__ == "__main__":
    main()
