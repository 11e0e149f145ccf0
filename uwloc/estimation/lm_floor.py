"""What localizing before every move really costs: the failure probability of L-M play.

``floor_ahead`` (:mod:`uwloc.estimation.lookahead`) sums the fresh-fix risk of each move along
the planned waypoints, as if every move started on its waypoint. It does not: a drift (20 % of
the paper's moves) leaves the vehicle a cell beside the route, the next fix replans from there,
and the replanned route keeps off the middle for several moves, where moves cost more. So L-M
play (``static:1``, what a spent budget shield falls back on) spends 1.0-2.1 times that floor on
the validation maps (``BENCHMARKS.md``, issue 16).

Here the floor is the failure probability of L-M play itself, under the filter's model, with
the navigator's replanning after every fix: a value iteration over the route tree towards one
goal. On a lattice of ``s`` x ``s`` points per cell (sub-cell centres), each point ``x`` gets
the navigator's command from a fresh exact fix at ``x`` (:func:`navigator_command`, the first
waypoint of ``RoutePlanner.path``), that move's outcomes from the filter's motion model, and
for each outcome: failure (1) where a probe touches rock first, success (0) where one enters the
goal disc first, else the value at the lattice point nearest the outcome's end (the next fix
replans from there). ``V(x) = sum_o p_o [fail_o + survive_o V(end_o)]`` is solved by
Gauss-Seidel sweeps from the goal outwards; a value is a probability (in [0, 1]) by
construction: each update is a convex combination of 1, 0 and other values.

It is solved once per goal and only where it is read: the lattice points L-M play can reach
from the points read (:class:`LMFloor`; the env keeps it per map and goal cell), and read at
every step as the expectation over the particles (:meth:`LMFloor.at`): what localizing now
and before every move from then on would cost. From the belief side only: the filter's
collision field and motion model and the navigator's route tree, handed in as arrays
(:class:`RouteTree`); this room knows nothing of the simulator. The lattice snapping is the
one approximation; the episode's step limit is ignored (L-M play rarely reaches it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from uwloc.errors import UwlocError
from uwloc.estimation.field import CollisionField
from uwloc.estimation.goal import Goal
from uwloc.estimation.lookahead import move_outcome, route_outcomes
from uwloc.estimation.noise import MotionModel

# Lattice points per cell side (odd: cell centres are on it). 3 agrees with L-M play's ledger
# to 0.009 on average on the validation maps at about 1.5 ms per goal; 7 to 0.005 (the
# ledger's noise: a diagonal drift of 0.707 cells snaps to 0.714 there, to 0.667 on 3) at
# about 5 ms per goal, which every reset with a new goal pays (BENCHMARKS.md).
DEFAULT_SUBDIVISIONS = 3
_FAIL, _REACHED = -1, -2  # transition targets that end the mission
_UNKNOWN, _QUEUED, _SOLVED = 0, 1, 2  # a lattice point's state in LMFloor


@dataclass(frozen=True)
class RouteTree:
    """The navigator's shortest-path tree towards one goal, as arrays over the map's cells
    (flat row-major index; row 0 is the northern edge, as in the map grid)."""

    next_hop: np.ndarray  # (rows * cols,) next cell towards the goal; -1: unreachable
    nearest: np.ndarray  # (rows * cols,) the nearest traversable cell (where a plan starts)
    steps: np.ndarray  # (rows * cols,) path length to the goal in cells (inf: none)
    shape: tuple[int, int]  # (rows, cols)
    cell_size: float

    def __post_init__(self) -> None:
        n = self.shape[0] * self.shape[1]
        if not (len(self.next_hop) == len(self.nearest) == len(self.steps) == n):
            raise UwlocError(f"RouteTree: next_hop, nearest and steps need {n} cells each "
                             f"(shape {self.shape})")


@dataclass(frozen=True)
class Lattice:
    """The points a floor is solved on: ``s`` x ``s`` sub-cell centres per cell, those deeper
    in rock than a lattice step left out (a surviving move ends free of rock, and its nearest
    lattice point lies at most h / sqrt 2 away). Goal-independent: built once per map."""

    spacing: float  # h = cell size / s (metres)
    shape: tuple[int, int]  # (ny, nx) lattice points; point (iy, ix) at ((ix + .5) h, (iy + .5) h)
    live: np.ndarray  # (L,) int32 flat index iy * nx + ix of each live point
    index: np.ndarray  # (ny * nx,) int32 each point's row in ``live``, -1 where left out
    clearance: np.ndarray  # (L,) the field's distance at each live point

    @classmethod
    def of(cls, field: CollisionField, shape: tuple[int, int], cell_size: float,
           subdivisions: int = DEFAULT_SUBDIVISIONS) -> Lattice:
        if not (isinstance(subdivisions, int) and subdivisions >= 1):
            raise UwlocError(f"Lattice: subdivisions must be an integer >= 1, got "
                             f"{subdivisions!r}")
        h = cell_size / subdivisions
        ny, nx = shape[0] * subdivisions, shape[1] * subdivisions
        xs, ys = (np.arange(nx) + 0.5) * h, (np.arange(ny) + 0.5) * h
        every = np.stack(np.broadcast_arrays(xs[None, :], ys[:, None]), axis=-1).reshape(-1, 2)
        distance = field.distance(every)
        live = np.flatnonzero(distance >= field.radius - h - 2 * field.resolution)
        index = np.full(len(every), -1, dtype=np.int32)
        index[live] = np.arange(len(live), dtype=np.int32)
        return cls(h, (ny, nx), live.astype(np.int32), index,
                   np.ascontiguousarray(distance[live]))


class LMFloor:
    """P(L-M play fails) from a fresh exact fix at each lattice point, towards one goal.

    Solved on demand: a read at points whose values are not known yet solves the set of
    lattice points reachable from them (every outcome end, transitively), and nothing else.
    That set is closed under the moves, so its values are those of a solve over the whole
    lattice (tested), and the values already known stay fixed. From a start, the reachable
    set is a tube around the routes L-M play can take: a fraction of the map."""

    def __init__(self, field: CollisionField, motion: MotionModel, tree: RouteTree,
                 goal: Goal, spacing: float, lattice: Lattice | None = None,
                 tol: float = 1e-9, max_sweeps: int = 1000) -> None:
        self.field, self.motion, self.tree, self.goal = field, motion, tree, goal
        self.probe_spacing = float(spacing)  # the filter's (``ParticleBelief.spacing``)
        self.lattice = lattice or Lattice.of(field, tree.shape, tree.cell_size)
        self.tol, self.max_sweeps = float(tol), int(max_sweeps)
        self._next_hop = np.ascontiguousarray(tree.next_hop, dtype=np.int64)
        self._nearest = np.ascontiguousarray(tree.nearest, dtype=np.int64)
        self._steps = np.asarray(tree.steps, dtype=float)
        n = len(self.lattice.live)
        self.values = np.zeros(n)  # per live lattice point, valid where ``solved``
        self._state = np.zeros(n, dtype=np.int8)  # _UNKNOWN, _QUEUED (in a solve), _SOLVED
        self._frame = outcome_frame(motion)
        self.sweeps = 0  # Gauss-Seidel sweeps of the last solve

    def at(self, points: np.ndarray, weights: np.ndarray | None = None) -> float:
        """The value at ``points`` (N, 2) (each snapped to its nearest lattice point; a point
        deep in rock reads 1), weighted by ``weights`` (None: equal): the floor of a belief's
        particles."""
        points = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        w = (np.full(len(points), 1.0 / max(len(points), 1)) if weights is None
             else np.ascontiguousarray(weights, dtype=float))
        lat = self.lattice
        value = _weighted_value(self.values, self._state, lat.index, lat.spacing, lat.shape[1],
                                lat.shape[0], points, w)
        if value < 0:  # some point not solved yet
            live = _snap(points, lat.spacing, lat.shape[1], lat.shape[0], lat.index)
            self.solve(live[live >= 0])
            value = _weighted_value(self.values, self._state, lat.index, lat.spacing,
                                    lat.shape[1], lat.shape[0], points, w)
        return float(value)

    def solve_all(self) -> np.ndarray:
        """Solve every live lattice point; the values (ny, nx) over the whole lattice (points
        deep in rock read 1)."""
        self.solve(np.arange(len(self.lattice.live)))
        index = self.lattice.index
        return np.where(index >= 0, self.values[index], 1.0).reshape(self.lattice.shape)

    def solve(self, live: np.ndarray) -> None:
        """Solve the unsolved lattice points reachable from the live points ``live``: gather
        them breadth first (each one's command, outcomes and probes), then Gauss-Seidel
        sweeps over them from the goal outwards; one compiled call."""
        lat, tree, field = self.lattice, self.tree, self.field
        along, lateral, probs = self._frame
        self.sweeps = _solve_reachable(
            np.ascontiguousarray(live, dtype=np.int64), self.values, self._state, lat.live,
            lat.clearance, lat.index, lat.spacing, lat.shape[1], lat.shape[0], self._next_hop,
            self._nearest, self._steps, tree.shape[0], tree.shape[1], float(tree.cell_size),
            self.motion.step, along, lateral, probs, *self.motion.noise.current,
            *field.kernel_grid, field.radius, self.probe_spacing, float(self.goal.position[0]),
            float(self.goal.position[1]), float(self.goal.radius) ** 2, self.tol,
            self.max_sweeps)

    @property
    def solved(self) -> np.ndarray:
        """(L,) which live lattice points have their value."""
        return self._state == _SOLVED


def outcome_frame(motion: MotionModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motion model's outcomes in a move's own frame: displacements (M,) along and
    (M,) to the left of the command per step travelled, beyond the command and the current,
    and their probabilities (M,). Every model here is of that form (``paper``: a drift
    across; ``gaussian``: quadrature nodes along and across; ``none``: nothing), so one
    move of a step due east gives it."""
    step = motion.step
    disp, probs = motion.outcomes_many(np.array([[step, 0.0]]))
    cx, cy = motion.noise.current
    along = np.ascontiguousarray(disp[0, :, 0] - step - cx, dtype=float)
    lateral = np.ascontiguousarray(disp[0, :, 1] - cy, dtype=float)
    return along, lateral, np.ascontiguousarray(probs, dtype=float)


def navigator_command(tree: RouteTree, step: float, xy: np.ndarray) -> tuple[np.ndarray, int]:
    """The navigator's command after a fresh exact fix at ``xy`` and its status (0: a move,
    1: no path from there, 2: at the goal, no move): the kernel's, for one point (tests)."""
    u, status = _commands(np.ascontiguousarray(tree.next_hop, dtype=np.int64),
                          np.ascontiguousarray(tree.nearest, dtype=np.int64), tree.shape[0],
                          tree.shape[1], float(tree.cell_size), float(step),
                          np.asarray(xy, dtype=float).reshape(1, 2))
    return u[0], int(status[0])


def play_lm(field: CollisionField, motion: MotionModel, tree: RouteTree, goal: Goal,
            spacing: float, start: np.ndarray, episodes: int, rng: np.random.Generator,
            max_moves: int = 1000) -> np.ndarray:
    """Monte-Carlo L-M play under the filter's model, from ``start``, with no lattice: each
    move from the exact position (a fresh fix) along the navigator's command, one outcome
    drawn from the motion model. The reference the value iteration is tested against.

    Returns (episodes,) booleans: which failed (a move touched rock first, or no path); the
    episodes still going after ``max_moves`` moves count as not failed. The episodes move
    together, one batched step per move."""
    next_hop = np.ascontiguousarray(tree.next_hop, dtype=np.int64)
    nearest = np.ascontiguousarray(tree.nearest, dtype=np.int64)
    pos = np.repeat(np.asarray(start, dtype=float).reshape(1, 2), episodes, axis=0)
    failed = np.zeros(episodes, dtype=bool)
    going = np.arange(episodes)
    gx, gy, r2 = float(goal.position[0]), float(goal.position[1]), float(goal.radius) ** 2
    for _ in range(max_moves):
        if not len(going):
            break
        commands, status = _commands(next_hop, nearest, tree.shape[0], tree.shape[1],
                                     float(tree.cell_size), motion.step, pos[going])
        disp, probs = route_outcomes(motion, commands)
        drawn = motion.sample_outcomes(probs, len(going), rng)
        chosen = np.ascontiguousarray(disp[np.arange(len(going)), drawn], dtype=float)
        result = _moves(*field.kernel_grid, field.radius, pos[going], chosen, float(spacing),
                        gx, gy, r2)
        result[status == 1] = 1
        result[status == 2] = 2
        failed[going[result == 1]] = True
        pos[going] += chosen
        going = going[result == 0]
    return failed


@njit(cache=True)
def _commands(next_hop: np.ndarray, nearest: np.ndarray, rows: int, cols: int, cs: float,
              step: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_command_at` of each point: commands (n, 2) and statuses (n,)."""
    n = points.shape[0]
    out = np.zeros((n, 2))
    status = np.zeros(n, dtype=np.int8)
    for p in range(n):
        out[p, 0], out[p, 1], status[p] = _command_at(next_hop, nearest, rows, cols, cs, step,
                                                      points[p, 0], points[p, 1])
    return out, status


@njit(cache=True)
def _command_at(next_hop: np.ndarray, nearest: np.ndarray, rows: int, cols: int, cs: float,
                step: float, x: float, y: float) -> tuple[float, float, int]:
    """The first waypoint of ``RoutePlanner.path(route, (x, y))`` minus ``(x, y)``, and a
    status: 0 a move, 1 no path (``path`` raises), 2 on the goal's centre (no move).

    The path runs from ``(x, y)`` through the centres of the cells from its plan cell (the
    nearest traversable one) to the goal, skipping the plan cell's own centre when the point
    lies in that cell, resampled every ``step``: its first waypoint lies ``step`` along that
    polyline (or at its end, when shorter). Every centre-to-centre hop is at least a cell
    long, so the waypoint lies on the first or the second segment."""
    col_f, row_f = math.floor(x / cs), rows - 1 - math.floor(y / cs)
    own = row_f * cols + col_f if 0 <= row_f < rows and 0 <= col_f < cols else -1
    node = nearest[min(max(row_f, 0), rows - 1) * cols + min(max(col_f, 0), cols - 1)]
    if next_hop[node] < 0:
        return 0.0, 0.0, 1
    a = node
    if own == node and next_hop[node] != node:
        a = next_hop[node]  # the shortcut: straight for the next cell's centre
    ax, ay = (a % cols + 0.5) * cs, (rows - a // cols - 0.5) * cs
    d0 = math.hypot(ax - x, ay - y)
    b = next_hop[a]
    if d0 >= step:
        return (ax - x) * (step / d0), (ay - y) * (step / d0), 0
    if b != a:
        bx, by = (b % cols + 0.5) * cs, (rows - b // cols - 0.5) * cs
        frac = (step - d0) / math.hypot(bx - ax, by - ay)
        return ax + (bx - ax) * frac - x, ay + (by - ay) * frac - y, 0
    if d0 > 1e-9:
        return ax - x, ay - y, 0  # the goal cell's centre, less than a step away
    return 0.0, 0.0, 2


@njit(cache=True)
def outcome_displacement(ux: float, uy: float, step: float, along: float, lateral: float,
                         cx: float, cy: float) -> tuple[float, float]:
    """One outcome of the command ``(ux, uy)`` (non-zero) from its :func:`outcome_frame`
    entry: the command, the current and the frame's offsets, all per step travelled."""
    length = math.hypot(ux, uy)
    scale = length / step
    ex, ey = ux / length, uy / length
    return (ux + (cx + along * ex - lateral * ey) * scale,
            uy + (cy + along * ey + lateral * ex) * scale)


@njit(cache=True)
def _solve_reachable(queries: np.ndarray, values: np.ndarray, state: np.ndarray,
                     live: np.ndarray, clearance: np.ndarray, index: np.ndarray, h: float,
                     nx: int, ny: int, next_hop: np.ndarray, nearest: np.ndarray,
                     steps: np.ndarray, rows: int, cols: int, cs: float, step: float,
                     along: np.ndarray, lateral: np.ndarray, probs: np.ndarray, cx: float,
                     cy: float, flat: np.ndarray, nx_field: int, ox: float, oy: float, inv: float,
                     gmax_x: float, gmax_y: float, radius: float, spacing: float, gx: float,
                     gy: float, r2: float, tol: float, max_sweeps: int) -> int:
    """:meth:`LMFloor.solve`: ``values`` and ``state`` updated in place; the sweeps taken.

    Each gathered point's row: the failure probability of its move (no path: 1) and, per
    outcome, the live point its end snaps to (``_FAIL``, ``_REACHED``: none); the probes are
    sphere-traced from the point's clearance. A landing whose nearest point was left out
    (which the lattice's margin rules out) counts as a failure."""
    n_out = probs.shape[0]
    # rows of the gathered points; np.empty: only the rows used are touched (a read from a
    # spread belief gathers a handful of points, not the lattice)
    size = live.shape[0]
    members = np.empty(size, dtype=np.int64)
    tail = 0
    for q in queries:
        if state[q] == _UNKNOWN:
            state[q] = _QUEUED
            members[tail] = q
            tail += 1
    targets = np.empty((size, n_out), dtype=np.int64)
    fail = np.empty(size)
    key = np.empty(size)
    head = 0
    while head < tail:
        m = members[head]
        sx, sy = (live[m] % nx + 0.5) * h, (live[m] // nx + 0.5) * h
        ux, uy, status = _command_at(next_hop, nearest, rows, cols, cs, step, sx, sy)
        node = nearest[min(max(rows - 1 - math.floor(sy / cs), 0), rows - 1) * cols
                       + min(max(math.floor(sx / cs), 0), cols - 1)]
        key[head] = steps[node]
        fail[head] = 0.0
        for o in range(n_out):
            targets[head, o] = _REACHED
        if status == 1:
            fail[head] = 1.0
        elif status == 0:
            for o in range(n_out):
                dx, dy = outcome_displacement(ux, uy, step, along[o], lateral[o], cx, cy)
                result = move_outcome(flat, nx_field, ox, oy, inv, gmax_x, gmax_y, radius,
                                      sx, sy, dx, dy, spacing, gx, gy, r2, True, clearance[m])
                if result == 0:
                    ix = min(max(math.floor((sx + dx) / h), 0), nx - 1)
                    iy = min(max(math.floor((sy + dy) / h), 0), ny - 1)
                    t = index[iy * nx + ix]
                    if t < 0:
                        result = 1
                    else:
                        targets[head, o] = t
                        if state[t] == _UNKNOWN:
                            state[t] = _QUEUED
                            members[tail] = t
                            tail += 1
                if result == 1:
                    targets[head, o] = _FAIL
                    fail[head] += probs[o]
        head += 1
    order = np.argsort(key[:tail], kind="mergesort")  # a move's outcomes mostly lie nearer
    for k in range(tail):
        values[members[k]] = 0.0
    sweeps = 0
    while tail and sweeps < max_sweeps:
        sweeps += 1
        delta = 0.0
        for j in range(tail):
            k = order[j]
            v = fail[k]
            for o in range(n_out):
                t = targets[k, o]
                if t >= 0:
                    v += probs[o] * values[t]
            m = members[k]
            delta = max(delta, abs(v - values[m]))
            values[m] = v
        if delta < tol:
            break
    for k in range(tail):
        state[members[k]] = _SOLVED
    return sweeps


@njit(cache=True)
def _moves(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float, gmax_x: float,
           gmax_y: float, radius: float, starts: np.ndarray, disp: np.ndarray, spacing: float,
           gx: float, gy: float, r2: float) -> np.ndarray:
    """:func:`~uwloc.estimation.lookahead.move_outcome` of each move (n,)."""
    out = np.empty(starts.shape[0], dtype=np.int64)
    for i in range(starts.shape[0]):
        out[i] = move_outcome(flat, nx, ox, oy, inv, gmax_x, gmax_y, radius, starts[i, 0],
                              starts[i, 1], disp[i, 0], disp[i, 1], spacing, gx, gy, r2, False,
                              0.0)
    return out


@njit(cache=True)
def _snap(points: np.ndarray, h: float, nx: int, ny: int, index: np.ndarray) -> np.ndarray:
    """The live lattice point nearest each point (-1: left out, deep in rock)."""
    out = np.empty(points.shape[0], dtype=np.int64)
    for p in range(points.shape[0]):
        ix = min(max(math.floor(points[p, 0] / h), 0), nx - 1)
        iy = min(max(math.floor(points[p, 1] / h), 0), ny - 1)
        out[p] = index[iy * nx + ix]
    return out


@njit(cache=True)
def _weighted_value(values: np.ndarray, state: np.ndarray, index: np.ndarray, h: float,
                    nx: int, ny: int, points: np.ndarray, weights: np.ndarray) -> float:
    """sum_i weights[i] V(nearest live point of points[i]), a point left out reading 1; -1
    where a point's value is not solved yet (the hot path: one call per step)."""
    total = 0.0
    for p in range(points.shape[0]):
        ix = min(max(math.floor(points[p, 0] / h), 0), nx - 1)
        iy = min(max(math.floor(points[p, 1] / h), 0), ny - 1)
        live = index[iy * nx + ix]
        if live < 0:
            total += weights[p]
        elif state[live] != _SOLVED:
            return -1.0
        else:
            total += weights[p] * values[live]
    return total
