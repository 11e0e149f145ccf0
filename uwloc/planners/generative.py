"""A fast generative model of :class:`~uwloc.sim.env.LocalizeEnv` steps, for tree search.

CC-POMCP needs hundreds of thousands of simulated steps per decision, so one step here is a
few microseconds of scalar Python instead of numpy calls on tiny arrays or MuJoCo calls. It is
built from the env's own objects and mirrors ``LocalizeEnv.step``:

* a simulated state is one sampled true position plus the robot's own autonomy state (its
  belief mean, the navigator's path and index), because the commands come from the navigator;
* MOVE executes the navigator's next command with the robot's assumed motion noise
  (``env.belief.motion``), checks the collision field at the world's probe points, ends in
  success when a free probe enters the goal region, in failure (cost 1) on a collision or when
  the final approach misses the goal;
* LOCALIZE takes a fix with the assumed fix noise, puts the belief mean on it and replans.

Three pieces make it fast, each checked against the object it stands for (tests):

* :class:`MotionKernel`: the motion model's outcomes for any command from two reference calls
  (the outcomes rotate with the heading and scale with its length, plus a world-fixed
  current), verified on sample commands at construction;
* :class:`FieldProbe`: the collision field's scalar lookup, with sphere tracing (the
  interpolated field is 1.5-Lipschitz) so a move in open water costs one lookup;
* :class:`LazyPaths`: ``RoutePlanner.path`` resampled one waypoint at a time from per-cell
  route chains, so replanning after a simulated fix is a table lookup.

Approximations (documented in ``docs/ccpomcp.md``): the simulated belief mean moves by the
expected displacement (no survival conditioning), a noisy fix puts the mean on the fix (the
filter would use its posterior mean), and Gaussian motion noise is sampled from the same 3x3
Gauss-Hermite outcomes the filter uses for ``p_hat``.
"""

from __future__ import annotations

import math
import random
from bisect import bisect_right
from dataclasses import dataclass
from itertools import accumulate, pairwise

import numpy as np

from uwloc.errors import UwlocError
from uwloc.estimation.field import CollisionField
from uwloc.estimation.kernels import LIPSCHITZ
from uwloc.estimation.noise import FixModel, MotionModel
from uwloc.sim.navigation import Route, RoutePlanner

FIX_POOL = 4096  # pre-drawn fix offsets per episode, for noisy fix models


class MotionKernel:
    """Scalar sampling of a :class:`MotionModel`'s outcomes for any command ``u``.

    Every outcome displacement has the form ``u + |u| * (a_k + R(u) b_k)``: ``a_k`` is fixed in
    the world (a current), ``b_k`` turns with the heading (drift, along/cross-track errors).
    Two reference commands give ``a_k`` and ``b_k``; further commands verify the form.
    """

    def __init__(self, motion: MotionModel) -> None:
        step = motion.step
        d1, p1 = motion.outcomes(np.array([step, 0.0]))
        d2, p2 = motion.outcomes(np.array([0.0, step]))
        if len(p1) != len(p2) or not np.allclose(p1, p2):
            raise UwlocError("the motion model's outcomes depend on the heading; "
                             "CC-POMCP's generative model cannot represent it")
        e1 = (d1 - [step, 0.0]) / step
        e2 = (d2 - [0.0, step]) / step
        diff = e1 - e2  # = b - R90 b
        b = np.stack([(diff[:, 0] - diff[:, 1]) / 2, (diff[:, 0] + diff[:, 1]) / 2], axis=1)
        a = e1 - b
        probs = p1 / p1.sum()
        self.ax, self.ay = a[:, 0].tolist(), a[:, 1].tolist()
        self.bx, self.by = b[:, 0].tolist(), b[:, 1].tolist()
        self.cum = np.cumsum(probs).tolist()
        self.cum[-1] = 1.0
        self.mean_a = (float(probs @ a[:, 0]), float(probs @ a[:, 1]))
        self.mean_b = (float(probs @ b[:, 0]), float(probs @ b[:, 1]))
        self._check(motion)

    def outcome(self, ux: float, uy: float, k: int) -> tuple[float, float]:
        """Displacement of outcome ``k`` of command ``(ux, uy)``."""
        length = math.hypot(ux, uy)
        if length == 0.0:
            return 0.0, 0.0
        c, s = ux / length, uy / length
        bx, by = self.bx[k], self.by[k]
        return (ux + length * (self.ax[k] + c * bx - s * by),
                uy + length * (self.ay[k] + s * bx + c * by))

    def sample(self, ux: float, uy: float, r: float) -> tuple[float, float, float, float]:
        """From one uniform draw ``r``: a displacement for command ``(ux, uy)`` and the
        expected displacement (what the belief mean moves by)."""
        length = math.hypot(ux, uy)
        if length == 0.0:
            return 0.0, 0.0, 0.0, 0.0
        cum = self.cum
        k, last = 0, len(cum) - 1
        while k < last and r >= cum[k]:
            k += 1
        c, s = ux / length, uy / length
        bx, by = self.bx[k], self.by[k]
        mx, my = self.mean_b
        return (ux + length * (self.ax[k] + c * bx - s * by),
                uy + length * (self.ay[k] + s * bx + c * by),
                ux + length * (self.mean_a[0] + c * mx - s * my),
                uy + length * (self.mean_a[1] + s * mx + c * my))

    def _check(self, motion: MotionModel) -> None:
        step = motion.step
        for ux, uy in ((0.3 * step, -0.8 * step), (-step, step), (0.05 * step, 0.0)):
            disp, _ = motion.outcomes(np.array([ux, uy]))
            mine = np.array([self.outcome(ux, uy, k) for k in range(len(disp))])
            if len(disp) != len(self.cum) or not np.allclose(mine, disp, atol=1e-9 * step):
                raise UwlocError("the motion model's outcomes are not of the form "
                                 "u + |u| (a + R(u) b); CC-POMCP cannot represent it")


class FieldProbe:
    """Swept-move checks on the collision field's scalar lookup
    (:meth:`CollisionField.distance_at`)."""

    def __init__(self, field: CollisionField) -> None:
        self.distance = field.distance_at
        self.radius = field.radius

    def sweep(self, x: float, y: float, dx: float, dy: float, spacing: float,
              goal: tuple[float, float, float] | None) -> int:
        """Outcome of the move ``(x, y) -> (x + dx, y + dy)`` at the world's probe points.

        Returns 1 when a collision-free probe enters the goal disc ``(gx, gy, r)`` first, -1
        when a probe collides first, 0 when neither happens. Probes lie every ``spacing``
        metres and at the end, as in ``CollisionField.probes``.
        """
        length = math.hypot(dx, dy)
        k = max(1, math.ceil(length / spacing))
        radius = self.radius
        if goal is not None:
            gx, gy, gr = goal
            reach = length + gr
            if (x - gx) ** 2 + (y - gy) ** 2 > reach * reach:
                goal = None
        safe = (self.distance(x, y) - radius) / LIPSCHITZ  # free arc length from the start
        if goal is None and safe >= length:
            return 0
        inv = 1.0 / length if length > 0.0 else 0.0
        for j in range(1, k + 1):
            at = j * spacing
            if at > length:
                at = length
            px, py = x + dx * at * inv, y + dy * at * inv
            if at > safe:
                d = self.distance(px, py)
                if d < radius:
                    return -1
                safe = at + (d - radius) / LIPSCHITZ
            if goal is not None and (px - gx) ** 2 + (py - gy) ** 2 <= gr * gr:
                return 1
        return 0


class Path:
    """A navigator path: explicit ``points`` or, lazily, the resampled route from ``(x, y)``."""

    __slots__ = ("chain", "d0", "n", "points", "total", "x", "y")

    def __init__(self, n: int, points: list[list[float]] | None = None, x: float = 0.0,
                 y: float = 0.0, d0: float = 0.0, chain: tuple | None = None,
                 total: float = 0.0) -> None:
        self.n = n  # index of the last waypoint
        self.points = points
        self.x, self.y = x, y
        self.d0 = d0  # first leg, start -> centre of its cell (0 when it is dropped)
        self.chain = chain  # xs, ys, cum, dx, dy, length of the route's legs from that cell
        self.total = total


class LazyPaths:
    """``RoutePlanner.path`` for one route, one waypoint at a time, with per-cell chains."""

    def __init__(self, planner: RoutePlanner, route: Route) -> None:
        self.planner = planner
        self.route = route
        self.step = planner.step
        self.centers = planner.centers.tolist()
        self._chains: dict[int, tuple] = {}
        self.rows, self.cols = planner.map.shape
        # RoutePlanner.node of every cell, so a lookup is two floors and a list index
        self._nearest = [planner.node(c) for c in self.centers]

    def from_point(self, x: float, y: float) -> Path:
        """The path the navigator plans from ``(x, y)`` (``Navigator.replan``)."""
        raw_row = self.rows - 1 - math.floor(y / self.step)
        raw_col = math.floor(x / self.step)
        row = min(max(raw_row, 0), self.rows - 1)
        col = min(max(raw_col, 0), self.cols - 1)
        node = self._nearest[row * self.cols + col]
        nxt = self.route.next_hop[node]
        if (raw_row, raw_col) == (row, col) and node == row * self.cols + col and 0 <= nxt != node:
            node = nxt  # inside its first cell: head for the next one (RoutePlanner.path)
        chain = self._chain(node)
        cx, cy = self.centers[node]
        d0 = math.hypot(cx - x, cy - y)
        if d0 <= 1e-9:
            d0 = 0.0
        total = d0 + chain[2][-1]
        n = max(0, math.ceil(total / self.step - 1e-9))
        return Path(n=n, x=x, y=y, d0=d0, chain=chain, total=total)

    def waypoint(self, path: Path, i: int) -> tuple[float, float]:
        """Waypoint ``i`` (0 is the start) of ``path``."""
        if path.points is not None:
            p = path.points[i]
            return p[0], p[1]
        s = i * self.step
        if s >= path.total:
            s = path.total
        xs, ys, cum, dxs, dys, lens = path.chain  # type: ignore[misc]
        if s <= path.d0 or not lens:
            if path.d0 == 0.0:
                return path.x, path.y
            t = s / path.d0
            return path.x + t * (xs[0] - path.x), path.y + t * (ys[0] - path.y)
        s -= path.d0
        j = min(bisect_right(cum, s) - 1, len(lens) - 1)
        t = (s - cum[j]) / lens[j]
        return xs[j] + t * dxs[j], ys[j] + t * dys[j]

    def _chain(self, node: int) -> tuple:
        chain = self._chains.get(node)
        if chain is not None:
            return chain
        hops = self.route.next_hop
        nodes = [node]
        while nodes[-1] != hops[nodes[-1]] and hops[nodes[-1]] >= 0:
            nodes.append(hops[nodes[-1]])
        xs = [self.centers[k][0] for k in nodes]
        ys = [self.centers[k][1] for k in nodes]
        dxs = [b - a for a, b in pairwise(xs)]
        dys = [b - a for a, b in pairwise(ys)]
        lens = [math.hypot(a, b) for a, b in zip(dxs, dys, strict=True)]
        cum = [0.0, *accumulate(lens)]
        chain = (xs, ys, cum, dxs, dys, lens)
        self._chains[node] = chain
        return chain


class SimState:
    """One simulated world: true position, the robot's belief mean and navigator state."""

    __slots__ = ("idx", "mx", "my", "path", "since", "wx", "wy", "x", "y")

    def __init__(self, x: float, y: float, mx: float, my: float, path: Path, idx: int,
                 since: int, wx: float, wy: float) -> None:
        self.x, self.y = x, y  # true position
        self.mx, self.my = mx, my  # belief mean
        self.path, self.idx = path, idx  # navigator: path and the waypoint it believes it is at
        self.wx, self.wy = wx, wy  # that waypoint
        self.since = since  # moves since the last localization (for the rollout policy)


@dataclass(frozen=True)
class StepRewards:
    """Rewards of simulated steps (the cost of a failure is always 1)."""

    move: float = 0.0
    localize: float = -1.0
    goal: float = 0.0


class GenerativeModel:
    """Simulated MOVE and LOCALIZE steps of one env, and (Mk, L) rollouts."""

    def __init__(self, env, obs_bin: float = 1.0) -> None:
        belief = env.belief
        self.kernel = MotionKernel(belief.motion)
        self.field = FieldProbe(belief.field)
        self.spacing = belief.spacing
        self.fix: FixModel = belief.fix
        self.fix_is_exact = belief.fix.exact
        self.planner: RoutePlanner = env.assets.planner
        self.step = self.planner.step
        cfg = env.config
        self.rewards = StepRewards(cfg.reward_move, cfg.reward_localize, cfg.reward_goal)
        self.obs_cell = obs_bin * env.map.cell_size
        self._env = env
        self.paths: LazyPaths | None = None  # bound to the episode's route by :meth:`root`
        self._fix_x: list[float] = []
        self._fix_y: list[float] = []
        self.goal = (0.0, 0.0, 1.0)
        self.steps = 0  # simulated steps so far (for benchmarks)

    # ------------------------------------------------------------------ episode and root
    def reset(self, seed: int | None) -> None:
        """Per-episode set-up: noisy-fix offsets drawn once from the assumed fix model."""
        if self.fix.exact:
            self._fix_x, self._fix_y = [], []
        else:
            off = self.fix.candidates(np.zeros(2), FIX_POOL, np.random.default_rng(seed))
            self._fix_x, self._fix_y = off[:, 0].tolist(), off[:, 1].tolist()

    def root(self, since: int) -> RootSampler:
        """Sampler of root states: the env's particles with the navigator's current path."""
        env = self._env
        nav = env.navigator
        if self.paths is None or self.paths.route is not nav.route:
            self.paths = LazyPaths(self.planner, nav.route)
        goal = env.goal
        self.goal = (float(goal.position[0]), float(goal.position[1]), float(goal.radius))
        mean = env.belief.mean
        points = nav.waypoints.tolist()
        path = Path(n=len(points) - 1, points=points)
        return RootSampler(env.belief.positions, env.belief.weights, float(mean[0]),
                           float(mean[1]), path, nav.index, since)

    # ------------------------------------------------------------------ steps
    def command(self, st: SimState) -> tuple[float, float, bool]:
        """``Navigator.next_command`` once the path is used up: the final approach, or a
        replan from the belief mean (as the navigator does) and its first command."""
        gx, gy, _ = self.goal
        tx, ty = gx - st.mx, gy - st.my
        if math.hypot(tx, ty) <= self.step:
            return tx, ty, True
        st.path = self.paths.from_point(st.mx, st.my)
        st.idx, st.wx, st.wy = 0, st.mx, st.my
        nx, ny = self.paths.waypoint(st.path, 1)
        return nx - st.wx, ny - st.wy, False

    def move(self, st: SimState, rng: random.Random) -> tuple[float, float, bool]:
        """MOVE: ``(reward, cost, done)``; ``st`` advances when the episode goes on."""
        self.steps += 1
        if st.idx < st.path.n:  # the next segment of the path
            nx, ny = self.paths.waypoint(st.path, st.idx + 1)
            ux, uy, final = nx - st.wx, ny - st.wy, False
        else:
            ux, uy, final = self.command(st)
            nx, ny = st.wx + ux, st.wy + uy
        dx, dy, ex, ey = self.kernel.sample(ux, uy, rng.random())
        outcome = self.field.sweep(st.x, st.y, dx, dy, self.spacing, self.goal)
        if outcome > 0:
            return self.rewards.move + self.rewards.goal, 0.0, True
        if outcome < 0 or final:
            return self.rewards.move, 1.0, True
        st.x += dx
        st.y += dy
        st.mx += ex
        st.my += ey
        st.idx += 1
        st.wx, st.wy = nx, ny
        st.since += 1
        return self.rewards.move, 0.0, False

    def localize(self, st: SimState, rng: random.Random) -> tuple[float, int]:
        """LOCALIZE: ``(reward, observation key)``; the key is the fix's cell (bin)."""
        self.steps += 1
        fx, fy = st.x, st.y
        if self._fix_x:
            k = int(rng.random() * len(self._fix_x))
            fx, fy = fx + self._fix_x[k], fy + self._fix_y[k]
        st.mx, st.my = fx, fy
        st.path = self.paths.from_point(fx, fy)
        st.idx, st.wx, st.wy = 0, fx, fy
        st.since = 0
        b = self.obs_cell
        return self.rewards.localize, (int(fx // b) << 20) ^ int(fy // b)

    def rollout(self, st: SimState, rng: random.Random, steps: int, moves_per_fix: int,
                gamma: float) -> tuple[float, float]:
        """Discounted (reward, cost) of the (Mk, L) policy for up to ``steps`` steps."""
        total_r = total_c = 0.0
        discount = 1.0
        for _ in range(steps):
            if st.since >= moves_per_fix:
                r, _ = self.localize(st, rng)
                total_r += discount * r
            else:
                r, c, done = self.move(st, rng)
                total_r += discount * r
                if done:
                    total_c += discount * c
                    break
            discount *= gamma
        return total_r, total_c


class RootSampler:
    """Draws root states: a particle by weight, the navigator's state as it is now."""

    def __init__(self, positions: np.ndarray, weights: np.ndarray, mx: float, my: float,
                 path: Path, idx: int, since: int) -> None:
        w = np.asarray(weights, dtype=float)
        if not w.sum() > 0:
            raise UwlocError("the belief has no particle with positive weight")
        self.xs = positions[:, 0].tolist()
        self.ys = positions[:, 1].tolist()
        self.cum = np.cumsum(w / w.sum()).tolist()
        self.cum[-1] = 1.0
        live = positions[w > 0]
        self.is_point = bool((live == live[0]).all())  # every particle at one position
        self.mx, self.my = mx, my
        self.path, self.idx, self.since = path, idx, since
        p = path.points[idx] if path.points is not None else (mx, my)
        self.wx, self.wy = float(p[0]), float(p[1])

    def sample(self, rng: random.Random) -> SimState:
        i = min(bisect_right(self.cum, rng.random()), len(self.xs) - 1)
        return SimState(self.xs[i], self.ys[i], self.mx, self.my, self.path, self.idx,
                        self.since, self.wx, self.wy)
