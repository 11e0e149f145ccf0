"""Compiled kernels of the collision field: the one bilinear lookup and the swept-move checks.

The filter asks, every step, where each of a few hundred moves first touches rock. In numpy
that is a dozen calls on (U, M, K, 2) temporaries, most of whose probes are never needed once
a move has hit; here each move walks its probes and stops at the first hit, with no
temporaries. All arithmetic is float64, in the order of ``CollisionField.distance_at`` (the
plain-Python scalar lookup tree search uses), so the two agree to the bit (tested). Compiled on
first use and cached on disk (``cache=True``); the first-call compile time is in
``BENCHMARKS.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Bound on the gradient of the bilinear interpolant of 1-Lipschitz distance samples (sqrt 2),
# with room for rounding: a point within (d - radius) / LIPSCHITZ of a point at distance d
# cannot be in collision, so a move skips the probes that close (sphere tracing).
LIPSCHITZ = 1.5


@njit(cache=True, inline="always")
def bilinear(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float, gmax_x: float,
             gmax_y: float, x: float, y: float) -> float:
    """Bilinear interpolation of the samples ``flat`` (row-major, ``nx`` per row) at (x, y),
    clamped onto the grid."""
    gx = min(max((x - ox) * inv, 0.0), gmax_x)
    gy = min(max((y - oy) * inv, 0.0), gmax_y)
    ix = int(gx)
    iy = int(gy)
    fx = gx - ix
    fy = gy - iy
    i = iy * nx + ix
    s00 = flat[i]
    bottom = s00 + fx * (flat[i + 1] - s00)
    s01 = flat[i + nx]
    top = s01 + fx * (flat[i + nx + 1] - s01)
    return bottom + fy * (top - bottom)


@njit(cache=True)
def distances(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float, gmax_x: float,
              gmax_y: float, points: np.ndarray) -> np.ndarray:
    """:func:`bilinear` at every point (P, 2)."""
    out = np.empty(points.shape[0])
    for p in range(points.shape[0]):
        out[p] = bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, points[p, 0], points[p, 1])
    return out


@njit(cache=True)
def probe_first_hits(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float,
                     gmax_x: float, gmax_y: float, radius: float,
                     probes: np.ndarray) -> np.ndarray:
    """First probe (P,) of each row of probes (P, K, 2) closer than ``radius`` to rock (K if
    none)."""
    n, k = probes.shape[0], probes.shape[1]
    first = np.full(n, k, dtype=np.intp)
    for p in range(n):
        for j in range(k):
            if bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, probes[p, j, 0],
                        probes[p, j, 1]) < radius:
                first[p] = j
                break
    return first


@njit(cache=True)
def move_first_hits(flat: np.ndarray, nx: int, ox: float, oy: float, inv: float,
                    gmax_x: float, gmax_y: float, radius: float, margin: float,
                    starts: np.ndarray, disp: np.ndarray,
                    spacing: float) -> tuple[np.ndarray, int, bool]:
    """First colliding probe (U, M) of every move ``starts[u] -> + disp[m]``, the number of
    probes K (the index when none collides) and whether no move hit.

    Probes as ``CollisionField.probes``: ``spacing * j`` metres along the move (j = 1..K),
    clamped to its end. A start at least the longest move plus ``margin`` from rock cannot
    hit and is not probed; along a move, probes within the Lipschitz bound of the last lookup
    are skipped (they cannot hit), so the result is that of probing every point.
    """
    n_start, n_move = starts.shape[0], disp.shape[0]
    lengths = np.empty(n_move)
    longest = 0.0
    for m in range(n_move):
        lengths[m] = np.sqrt(disp[m, 0] * disp[m, 0] + disp[m, 1] * disp[m, 1])
        longest = max(longest, lengths[m])
    k = max(1, int(np.ceil(longest / spacing)))
    near = longest + margin
    first = np.full((n_start, n_move), k, dtype=np.intp)
    clear = True
    for u in range(n_start):
        sx, sy = starts[u, 0], starts[u, 1]
        d_start = bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, sx, sy)
        if d_start >= near:
            continue
        for m in range(n_move):
            length = lengths[m]
            denom = max(length, 1e-12)
            dx, dy = disp[m, 0], disp[m, 1]
            safe = (d_start - radius) / LIPSCHITZ  # probes this close to the start are free
            for j in range(k):
                at = min(spacing * (j + 1), length)
                if at <= safe:
                    continue
                frac = at / denom
                d = bilinear(flat, nx, ox, oy, inv, gmax_x, gmax_y, sx + frac * dx,
                             sy + frac * dy)
                if d < radius:
                    first[u, m] = j
                    clear = False
                    break
                safe = at + (d - radius) / LIPSCHITZ
    return first, k, clear


# ---------------------------------------------------------------------- motion draws
@njit(cache=True)
def inverse_cdf(cdf: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Index (n,) of each value in the non-decreasing ``cdf`` (M,): the number of entries
    <= the value, capped at M - 1. That is ``minimum(searchsorted(cdf, values, "right"),
    M - 1)`` for a handful of outcomes, in one pass without a binary search per value."""
    m = cdf.shape[0]
    out = np.empty(values.shape[0], dtype=np.int64)
    for i in range(values.shape[0]):
        v = values[i]
        j = 0
        while j < m - 1 and cdf[j] <= v:
            j += 1
        out[i] = j
    return out


# ---------------------------------------------------------------------- particle lineages
@njit(cache=True)
def lineages(ids: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct lineage ids, numbered in increasing id order: a particle of each (U,), the
    lineage of each particle (N,) and the total weight of each lineage (U,), summed in
    particle order (as ``np.bincount`` sums)."""
    n = ids.shape[0]
    size = 0
    for i in range(n):
        size = max(size, ids[i] + 1)
    remap = np.zeros(size, dtype=np.intp)
    for i in range(n):
        remap[ids[i]] = 1
    count = 0
    for v in range(size):
        if remap[v]:
            remap[v] = count
            count += 1
    first = np.empty(count, dtype=np.intp)
    inverse = np.empty(n, dtype=np.intp)
    totals = np.zeros(count)
    for i in range(n):
        j = remap[ids[i]]
        inverse[i] = j
        first[j] = i
        totals[j] += weights[i]
    return first, inverse, totals


@njit(cache=True)
def draw_moves(positions: np.ndarray, inverse: np.ndarray, outcome: np.ndarray,
               disp: np.ndarray, first_hit: np.ndarray, first_goal: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each particle's drawn outcome (N,) of the outcome sweeps (U, M): its displacement
    (N, 2), end position (N, 2), first hit and first goal probe (N,), and its new lineage id
    (distinct position, outcome)."""
    n, n_out = positions.shape[0], disp.shape[0]
    moved = np.empty((n, 2))
    ends = np.empty((n, 2))
    first = np.empty(n, dtype=np.intp)
    goal = np.empty(n, dtype=np.intp)
    cell = np.empty(n, dtype=np.intp)
    for i in range(n):
        m = outcome[i]
        u = inverse[i]
        cell[i] = u * n_out + m
        moved[i, 0] = disp[m, 0]
        moved[i, 1] = disp[m, 1]
        ends[i, 0] = positions[i, 0] + disp[m, 0]
        ends[i, 1] = positions[i, 1] + disp[m, 1]
        first[i] = first_hit[u, m]
        goal[i] = first_goal[u, m]
    return moved, ends, first, goal, cell
