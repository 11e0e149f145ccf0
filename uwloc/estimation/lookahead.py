"""What the planned route will cost: the risk no planner can avoid from here on.

A budget says what is left to spend, not what the route will take. ``route_fix_risk`` gives,
for every remaining move of the navigator's route, the probability that the move fails when
the vehicle starts it from exactly its waypoint (what a fresh, exact fix would leave). Its sum
over the moves still ahead (``floor_ahead``) is the least risk any planner must still spend on
this route, up to the filter's model. Computed from the planned route and the filter's own
motion model and collision field only, never from the truth, once per replan; afterwards each
step reads a suffix sum.

It falls short of what localizing before every move (``static:1``, L-M play) spends: it
assumes each move starts on its waypoint, but a drifted move leaves the vehicle a cell beside
the route, and the route replanned from there keeps off the middle for several moves, where
moves cost more. On the validation maps L-M play spends 1.0-2.1 times the floor at the start,
and 0.01-0.12 where it reads 0 (``scripts/diagnose_floor.py``, ``BENCHMARKS.md``); where
single moves are very risky the plain sum overstates it instead (it is no probability: 0.96
against 0.58 spent on ``gen:1005``). :mod:`uwloc.estimation.lm_floor` gives that
expectation (``info["floor_lm"]``), from the navigator's route tree the env hands it; this
floor stays as it is, an input of the shipped RL policy.

The env replans after every LOCALIZE, so this runs about once every ten steps; the probing is
one compiled kernel (:func:`_fix_risk`), which walks each move's probes and stops at the first
rock or goal probe, with the same arithmetic as the numpy path it replaced (tested to 1e-12).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uwloc.estimation.field import CollisionField
from uwloc.estimation.goal import Goal, first_goal_probe
from uwloc.estimation.kernels import LIPSCHITZ, bilinear
from uwloc.estimation.noise import MotionModel


def route_fix_risk(field: CollisionField, motion: MotionModel, waypoints: np.ndarray,
                   spacing: float, goal: Goal | None = None) -> np.ndarray:
    """P(move i fails | it starts exactly at ``waypoints[i]``), for each of the (m - 1) moves.

    A move fails when one of its probes (``CollisionField.probes``) touches rock before any
    probe enters the goal region."""
    waypoints = np.ascontiguousarray(waypoints, dtype=float)
    if len(waypoints) < 2:
        return np.zeros(0)
    gx, gy, r2 = ((float(goal.position[0]), float(goal.position[1]), float(goal.radius) ** 2)
                  if goal is not None else (0.0, 0.0, -1.0))  # r2 < 0: no goal region
    noise = motion.noise
    if noise.kind == "paper" and motion.step > 0:  # the commands' outcomes in the same call
        side = (1.0 - noise.forward_prob) / 2.0
        return _paper_fix_risk(*field.kernel_grid, field.radius, 2 * field.resolution,
                               waypoints, np.array([noise.forward_prob, side, side]),
                               float(spacing), gx, gy, r2, motion.step,
                               float(noise.current[0]), float(noise.current[1]),
                               noise.drift * motion.cell)
    disp, probs = route_outcomes(motion, np.diff(waypoints, axis=0))  # (m-1, M, 2), (M,)
    return _fix_risk(*field.kernel_grid, field.radius, 2 * field.resolution, waypoints,
                     np.ascontiguousarray(disp, dtype=float),
                     np.ascontiguousarray(probs, dtype=float), float(spacing), gx, gy, r2)


def probed_fix_risk(field: CollisionField, motion: MotionModel, waypoints: np.ndarray,
                    spacing: float, goal: Goal | None = None) -> np.ndarray:
    """:func:`route_fix_risk` from the field's numpy calls, every probe of every move: the
    reference the kernel is tested against, and the old path ``scripts/bench_floor.py``
    times it against."""
    waypoints = np.asarray(waypoints, dtype=float)
    if len(waypoints) < 2:
        return np.zeros(0)
    disp, probs = motion.outcomes_many(np.diff(waypoints, axis=0))
    probes = field.probes(waypoints[:-1, None, :], disp, spacing)  # (m-1, M, K, 2)
    first_hit = field.first_hit(probes)
    fail = first_hit < probes.shape[-2]
    if goal is not None:
        fail &= ~(first_goal_probe(probes, goal) < first_hit)  # reached the goal first
    return fail.astype(float) @ probs


def route_outcomes(motion: MotionModel, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``motion.outcomes_many(commands)``; the paper's model (three outcomes) compiled, with
    the same operations in the same order (the same bits, tested): numpy's dozen calls on
    (n, 2) arrays cost more than the probing."""
    noise = motion.noise
    if noise.kind != "paper" or not motion.step > 0:
        return motion.outcomes_many(commands)
    side = (1.0 - noise.forward_prob) / 2.0
    disp = _paper_outcomes(np.ascontiguousarray(commands, dtype=float), motion.step,
                           float(noise.current[0]), float(noise.current[1]),
                           noise.drift * motion.cell)
    return disp, np.array([noise.forward_prob, side, side])


@njit(cache=True)
def _paper_outcomes(u: np.ndarray, step: float, cx: float, cy: float,
                    lateral_per_step: float) -> np.ndarray:
    """(n, 3, 2): as commanded, drifted left, drifted right (``MotionModel.outcomes_many``)."""
    out = np.empty((u.shape[0], 3, 2))
    for i in range(u.shape[0]):
        ux, uy = u[i, 0], u[i, 1]
        length = math.hypot(ux, uy)
        safe = length if length > 0 else 1.0
        scale = length / step
        lateral = lateral_per_step * scale
        lx, ly = lateral * (-(uy / safe)), lateral * (ux / safe)
        bx, by = ux + cx * scale, uy + cy * scale
        out[i, 0, 0], out[i, 0, 1] = bx, by
        out[i, 1, 0], out[i, 1, 1] = bx + lx, by + ly
        out[i, 2, 0], out[i, 2, 1] = bx - lx, by - ly
    return out


@njit(cache=True)
def _paper_fix_risk(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float,
                    gmax_x: float, gmax_y: float, radius: float, two_res: float,
                    waypoints: np.ndarray, probs: np.ndarray, spacing: float, gx: float,
                    gy: float, r2: float, step: float, cx: float, cy: float,
                    lateral_per_step: float) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`_fix_risk` of the paper model's outcomes of the route's commands (the
    waypoints' differences, :func:`_paper_outcomes`), in one call: a replan's floor paid a
    dozen small numpy calls around the kernel."""
    n = waypoints.shape[0] - 1
    commands = np.empty((n, 2))
    for i in range(n):
        commands[i, 0] = waypoints[i + 1, 0] - waypoints[i, 0]
        commands[i, 1] = waypoints[i + 1, 1] - waypoints[i, 1]
    disp = _paper_outcomes(commands, step, cx, cy, lateral_per_step)
    return _fix_risk(flat, nx, ox, oy, inv, gmax_x, gmax_y, radius, two_res, waypoints, disp,
                     probs, spacing, gx, gy, r2)


@njit(cache=True)
def _suffix_sums(risk: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """(n + 1,): the sums of ``risk[i:]``, added from the end as ``np.cumsum`` of the reversed
    array adds them, and 0 at the end."""
    n = risk.shape[0]
    out = np.zeros(n + 1)
    if n:
        acc = risk[n - 1]
        out[n - 1] = acc
        for i in range(n - 2, -1, -1):
            acc += risk[i]
            out[i] = acc
    return out


@njit(cache=True)
def _fix_risk(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float, gmax_x: float,
              gmax_y: float, radius: float, two_res: float, waypoints: np.ndarray,
              disp: np.ndarray, probs: np.ndarray, spacing: float, gx: float, gy: float,
              r2: float) -> np.ndarray:
    """Fix risk (n,) of the moves ``waypoints[i] -> + disp[i, o]`` (n = len(waypoints) - 1).

    A move that starts farther from rock than its longest outcome (plus the radius and twice
    the grid resolution, the bound of a 1-Lipschitz field's interpolation error) cannot hit:
    in open water that skips nearly every move. The others are probed by
    :func:`move_outcome` until the first probe in rock (a failure) or in the goal disc."""
    n, n_out = disp.shape[0], disp.shape[1]
    near = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        reach = 0.0
        for o in range(n_out):
            dx, dy = disp[i, o, 0], disp[i, o, 1]
            reach = max(reach, math.sqrt(dx * dx + dy * dy))
        start = bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, waypoints[i, 0], waypoints[i, 1])
        near[i] = start < reach + radius + two_res
    risk = np.zeros(n)
    for i in range(n):
        if not near[i]:
            continue
        total = 0.0
        for o in range(n_out):
            if move_outcome(flat, nx, ox, oy, inv, gmax_x, gmax_y, radius, waypoints[i, 0],
                            waypoints[i, 1], disp[i, o, 0], disp[i, o, 1], spacing, gx, gy,
                            r2, False, 0.0) == 1:
                total += probs[o]
        risk[i] = total
    return risk


@njit(cache=True)
def move_outcome(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float, gmax_x: float,
                 gmax_y: float, radius: float, sx: float, sy: float, dx: float, dy: float,
                 spacing: float, gx: float, gy: float, r2: float, trace: bool,
                 start_distance: float) -> int:
    """How the move ``(sx, sy) -> + (dx, dy)`` ends: 1 a probe touched rock first (failed),
    2 one entered the goal disc of squared radius ``r2`` first (reached; ``r2 < 0``: no goal),
    0 neither (survived). Probes every ``spacing`` metres and at the end, as
    ``CollisionField.probes`` lays them out, stopping at the first that decides.

    ``trace``: skip the field lookups of probes that cannot be in rock, from the field's
    distance at the start and at each probe looked up (sphere tracing with the bound
    ``kernels.LIPSCHITZ``, as the filter's sweeps do)."""
    length = math.sqrt(dx * dx + dy * dy)
    denom = max(length, 1e-12)
    safe = (start_distance - radius) / LIPSCHITZ if trace else -1.0
    j = 1
    while True:
        at = min(spacing * j, length)
        frac = at / denom
        px = sx + frac * dx
        py = sy + frac * dy
        if at > safe:
            d = bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, px, py)
            if d < radius:
                return 1
            if trace:
                safe = at + (d - radius) / LIPSCHITZ
        if (px - gx) * (px - gx) + (py - gy) * (py - gy) <= r2:
            return 2
        if at >= length:
            return 0
        j += 1


class RouteRisk:
    """Suffix sums of :func:`route_fix_risk` over a route, read at the navigator's index."""

    def __init__(self, risk: np.ndarray) -> None:
        # ahead[i] = sum of risk[i:], with ahead[m - 1] = 0 at the end of the route
        self.ahead = _suffix_sums(np.ascontiguousarray(risk, dtype=float))
        self._ahead = self.ahead.tolist()  # read every step, built once per route

    def floor_ahead(self, index: int) -> float:
        """The least risk still to spend from waypoint ``index`` on (0 past the end)."""
        last = len(self._ahead) - 1
        return self._ahead[0 if index < 0 else last if index > last else index]

    def of_move(self, index: int) -> float:
        """The fresh-fix risk of the move from waypoint ``index`` (its share of the floor)."""
        i = max(index, 0)
        return self.floor_ahead(i) - self.floor_ahead(i + 1)
