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
from numba import carray, njit

from uwloc.bitgen import float64_pointer, next_double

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
# (the generators' addresses and ``next_double``: :mod:`uwloc.bitgen`)


@njit(cache=True)
def draw_uniforms(generators: np.ndarray, n: int) -> np.ndarray:  # pragma: no cover
    """(E, n): ``n`` uniforms from each generator (E,) of :func:`uwloc.bitgen.generator_address`, in
    order: row e is ``rng_e.random(n)`` (tested)."""
    out = np.empty((generators.shape[0], n))
    for e in range(generators.shape[0]):
        for i in range(n):
            out[e, i] = next_double(generators[e])
    return out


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


# ---------------------------------------------------------------------- batched filter steps
# The filter's per-step arithmetic for E beliefs at once (rows of (E, N, ...) arrays), each
# belief in its own sequential loop: a belief gets exactly the same operations whether it is
# stepped alone (E = 1, the single env) or beside others (the vector env), so both give the
# same episodes bit for bit. Sums run in particle order.


@njit(cache=True, inline="always")
def _weighted_mean(weights: np.ndarray, positions: np.ndarray) -> tuple[float, float]:
    mx = 0.0
    my = 0.0
    for i in range(weights.shape[0]):
        mx += weights[i] * positions[i, 0]
        my += weights[i] * positions[i, 1]
    return mx, my


@njit(cache=True)
def weighted_mean(weights: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The belief mean (2,): weights (N,) times positions (N, 2), summed in particle order."""
    mx, my = _weighted_mean(weights, positions)
    out = np.empty(2)
    out[0] = mx
    out[1] = my
    return out


@njit(cache=True)
def distinct_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows (D, 2) of ``points`` (P, 2), in order of first appearance, and the
    row (P,) of each point among them; equal means equal floats (equal starts sweep alike,
    whatever lineage they carry). An open-addressing table on the points' quarter-metre
    squares finds the candidates; a point beyond 1e15 m (or NaN) is kept apart unhashed."""
    n = points.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    mask = size - 1
    slots = np.full(size, -1, dtype=np.intp)
    out = np.empty((n, 2))
    of = np.empty(n, dtype=np.intp)
    d = 0
    for i in range(n):
        x, y = points[i, 0], points[i, 1]
        found = -1
        if abs(x) < 1e15 and abs(y) < 1e15:  # False for NaN too
            h = ((int(x * 4.0) * 73856093) ^ (int(y * 4.0) * 19349663)) & mask
            while slots[h] >= 0:
                q = slots[h]
                if out[q, 0] == x and out[q, 1] == y:
                    found = q
                    break
                h = (h + 1) & mask
            if found < 0:
                slots[h] = d
        if found < 0:
            out[d, 0], out[d, 1] = x, y
            found = d
            d += 1
        of[i] = found
    return out[:d], of


@njit(cache=True)
def sweep_batch(field_ints: np.ndarray, field_floats: np.ndarray,
                positions: np.ndarray, weights: np.ndarray, ids: np.ndarray,
                collapsed: np.ndarray, disp: np.ndarray, n_out: np.ndarray,
                probs: np.ndarray, goal: np.ndarray, goal_radius: np.ndarray,
                final: np.ndarray):
    """Outcome sweeps and ``p_hat`` of E beliefs' next commands, each on its own collision
    field: row e of ``field_ints`` (E, 3) and ``field_floats`` (E, 8) is belief e's field
    (``CollisionField.sweep_row``: its samples' address, count and row length; origin,
    1 / resolution, limits, radius, margin) and probe spacing, so beliefs on different maps
    share one call (a training round's envs are on as many maps).

    Per belief e: its distinct lineages (``count[e]`` starts, numbered in increasing id order
    a particle's lineage in ``inverse[e]``, their total
    weight; one start of weight 1 when ``collapsed``), the first colliding probe and the first
    probe inside the goal disc of every (start, outcome) move (``disp[e, :n_out[e]]``), the
    probe count K_e, whether no move hits, and ``p_hat``: the weight of the moves that hit
    before reaching the goal (on the ``final`` approach: that do not reach it). A negative goal
    radius means no goal. Per-start arrays are (E, U_max, ...), belief e's in its first
    ``count[e]`` rows. Returned packed in an int and a float buffer and the clear flags;
    :func:`sweep_arrays` unpacks them.
    """
    n_env, n = positions.shape[0], positions.shape[1]
    m_max = disp.shape[1]
    first_of = np.empty((n_env, n), dtype=np.intp)  # a particle of each lineage
    inverse = np.zeros((n_env, n), dtype=np.intp)
    count = np.ones(n_env, dtype=np.intp)
    size = 1
    for e in range(n_env):
        if not collapsed[e]:
            for i in range(n):
                size = max(size, ids[e, i] + 1)
    remap = np.empty(size, dtype=np.intp)
    for e in range(n_env):
        first_of[e, 0] = 0
        if collapsed[e]:
            continue
        own = 1  # this belief's id range: another's may be far longer
        for i in range(n):
            own = max(own, ids[e, i] + 1)
        remap[:own] = 0
        for i in range(n):
            remap[ids[e, i]] = 1
        c = 0
        for v in range(own):
            if remap[v]:
                remap[v] = c
                c += 1
        for i in range(n):
            j = remap[ids[e, i]]
            inverse[e, i] = j
            first_of[e, j] = i
        count[e] = c
    u_max = 1
    for e in range(n_env):
        u_max = max(u_max, count[e])
    # two buffers (every array handed back to Python costs about a call), see sweep_arrays
    per = n_env * u_max * m_max
    ints = np.zeros(2 * n_env + n_env * n + 2 * per, dtype=np.intp)
    floats = np.zeros(n_env * u_max * 3 + n_env)
    ints[:n_env] = count
    k_out = ints[n_env : 2 * n_env]
    ints[2 * n_env : 2 * n_env + n_env * n] = inverse.ravel()
    at = 2 * n_env + n_env * n
    first_hit = ints[at : at + per].reshape((n_env, u_max, m_max))
    first_goal = ints[at + per : at + 2 * per].reshape((n_env, u_max, m_max))
    starts = floats[: n_env * u_max * 2].reshape((n_env, u_max, 2))
    totals = floats[n_env * u_max * 2 : n_env * u_max * 3].reshape((n_env, u_max))
    p_hat = floats[n_env * u_max * 3 :]
    clear_out = np.empty(n_env, dtype=np.bool_)
    for e in range(n_env):
        c = count[e]
        for j in range(c):
            i = first_of[e, j]
            starts[e, j, 0] = positions[e, i, 0]
            starts[e, j, 1] = positions[e, i, 1]
        if collapsed[e]:
            totals[e, 0] = 1.0
        else:
            for i in range(n):
                totals[e, inverse[e, i]] += weights[e, i]
        m_e = n_out[e]
        flat = carray(float64_pointer(field_ints[e, 0]), (field_ints[e, 1],))
        nx = field_ints[e, 2]
        ox, oy, inv = field_floats[e, 0], field_floats[e, 1], field_floats[e, 2]
        gmax_x, gmax_y = field_floats[e, 3], field_floats[e, 4]
        radius, margin, spacing = field_floats[e, 5], field_floats[e, 6], field_floats[e, 7]
        # lineages that reached the same point (left then right, right then left) sweep
        # alike: each distinct point once (a third of the lineages are repeats, usually)
        points, point_of = distinct_points(starts[e, :c])
        hits, k, clear = move_first_hits(flat, nx, ox, oy, inv, gmax_x, gmax_y, radius,
                                         margin, points, disp[e, :m_e], spacing)
        k_out[e] = k
        clear_out[e] = clear
        for j in range(c):
            first_hit[e, j, :m_e] = hits[point_of[j]]
        first_goal[e, :c, :m_e] = k
        # goal probes only from the starts within reach of the goal
        r = goal_radius[e]
        near = False
        if r >= 0.0:
            max_move = 0.0
            for m in range(m_e):
                max_move = max(max_move, abs(disp[e, m, 0]), abs(disp[e, m, 1]))
            reach = 1.5 * max_move + r
            gx, gy = goal[e, 0], goal[e, 1]
            r2 = r * r
            for j in range(c):
                sx, sy = starts[e, j, 0], starts[e, j, 1]
                if max(abs(sx - gx), abs(sy - gy)) > reach:
                    continue
                near = True
                for m in range(m_e):
                    dx, dy = disp[e, m, 0], disp[e, m, 1]
                    length = np.sqrt(dx * dx + dy * dy)
                    denom = max(length, 1e-12)
                    for q in range(k):
                        frac = min(spacing * (q + 1), length) / denom
                        ex = (sx + frac * dx) - gx
                        ey = (sy + frac * dy) - gy
                        if ex * ex + ey * ey <= r2:
                            first_goal[e, j, m] = q
                            break
        if not final[e] and clear and not near:
            continue  # no outcome of any particle touches rock or goal: p_hat is 0
        p = 0.0
        for j in range(c):
            acc = 0.0
            for m in range(m_e):
                reached = first_goal[e, j, m] < first_hit[e, j, m]
                fail = not reached if final[e] else (first_hit[e, j, m] < k and not reached)
                if fail:
                    acc += probs[e, m]
            p += totals[e, j] * acc
        p_hat[e] = p
    return ints, floats, clear_out


@njit(cache=True)
def sweep_arrays(ints: np.ndarray, floats: np.ndarray, n_env: int, n: int, m_max: int):
    """:func:`sweep_batch`'s two buffers as its arrays (views): count, k (E,), inverse (E, N),
    first hit and first goal (E, U, M), starts (E, U, 2), totals (E, U), p_hat (E,). The one
    definition of the layout: :func:`move_batch` reads it, Python calls it when it asks."""
    u_max = 1
    for e in range(n_env):
        u_max = max(u_max, ints[e])
    per = n_env * u_max * m_max
    at = 2 * n_env + n_env * n
    return (ints[:n_env], ints[n_env : 2 * n_env], ints[2 * n_env : at].reshape((n_env, n)),
            ints[at : at + per].reshape((n_env, u_max, m_max)),
            ints[at + per : at + 2 * per].reshape((n_env, u_max, m_max)),
            floats[: n_env * u_max * 2].reshape((n_env, u_max, 2)),
            floats[n_env * u_max * 2 : n_env * u_max * 3].reshape((n_env, u_max)),
            floats[n_env * u_max * 3 :])


@njit(cache=True, inline="always")
def _condition(weights: np.ndarray, collided: np.ndarray, reached: np.ndarray,
               out: np.ndarray, threshold: float) -> int:
    """Zero the weight of particles that collided or reached the goal and renormalise into
    ``out``. Returns 1 (done), 2 (done; the effective sample size fell below ``threshold``, so
    resample) or 3 (no weight left: the caller recovers)."""
    n = weights.shape[0]
    total = 0.0
    for i in range(n):
        w = 0.0 if (collided[i] or reached[i]) else weights[i]
        out[i] = w
        total += w
    if not total > 0.0:
        return 3
    again = 0.0
    for i in range(n):
        out[i] = out[i] / total
        again += out[i]
    squares = 0.0
    for i in range(n):
        w = out[i] / again
        squares += w * w
    return 2 if 1.0 / squares < threshold else 1


@njit(cache=True)
def move_batch(rows: np.ndarray, positions: np.ndarray, weights: np.ndarray,
               disp: np.ndarray, n_out: np.ndarray, probs: np.ndarray, sweep_ints: np.ndarray,
               sweep_floats: np.ndarray, generators: np.ndarray, survive: np.ndarray,
               threshold: float, stratified: bool = False):
    """Predict E beliefs through their drawn outcomes and, where ``survive``, condition them.

    Belief e is row ``rows[e]`` of :func:`sweep_batch`'s inputs (``positions`` to ``probs``)
    and outputs (its buffers); ``generators[e]`` (:func:`generator_address`) and ``survive[e]``
    are its own. Particle i draws the outcome ``inverse CDF(u_i * cdf[-1])`` of the CDF of
    ``probs[r, :n_out[r]]``, with u its generator's ``random(N)`` (none drawn for a single
    outcome), and moves by it. ``stratified`` draws instead one uniform U per distinct start
    point (a stratum: its particles share a position) and gives particle i the point
    ``(a_i + U * w_i) / W`` of the stratum's cumulative weight (a_i before it, W in all):
    each stratum's weighted outcome counts are then ``W * probs`` up to one particle's
    weight, unbiased still, where independent draws scatter them binomially. Its collision
    and goal probes come from
    :func:`sweep_batch`'s rows of its lineage ``inverse[e, i]``. Returns the ends (E, N, 2),
    new lineage ids (E, N: lineage * outcomes + outcome), collided and reached flags (E, N),
    the weights (E, N), a status per belief (0: not conditioned, else :func:`_condition`'s)
    and the mean (E, 2) of every belief left at status 0 or 1, packed in three buffers
    (:func:`move_views` unpacks them). Outputs are few on purpose: at 10,000 particles a
    batch's fresh arrays are megabytes, paid in page faults.
    """
    n_env, n = rows.shape[0], positions.shape[1]
    _, k, inverse, first_hit, first_goal, _, _, _ = sweep_arrays(
        sweep_ints, sweep_floats, positions.shape[0], n, disp.shape[1])
    # three buffers (every array handed back to Python costs about a call), see move_views
    floats = np.zeros(n_env * n * 3 + n_env * 2)
    ints = np.zeros(n_env * n + n_env, dtype=np.intp)
    flags = np.empty(2 * n_env * n, dtype=np.bool_)
    ends = floats[: n_env * n * 2].reshape((n_env, n, 2))
    new_weights = floats[n_env * n * 2 : n_env * n * 3].reshape((n_env, n))
    mean = floats[n_env * n * 3 :].reshape((n_env, 2))
    cell = ints[: n_env * n].reshape((n_env, n))
    status = ints[n_env * n :]
    collided = flags[: n_env * n].reshape((n_env, n))
    reached = flags[n_env * n :].reshape((n_env, n))
    cdf = np.empty(disp.shape[1])
    # per stratum (start point, < n): its weight, the weight before a particle, its uniform
    group_w = np.empty(n if stratified else 0)
    group_a = np.empty(n if stratified else 0)
    group_u = np.empty(n if stratified else 0)
    for e in range(n_env):
        r = rows[e]
        m_e = n_out[r]
        acc = 0.0
        for m in range(m_e):
            acc += probs[r, m]
            cdf[m] = acc
        if stratified and m_e > 1:
            for i in range(n):  # each stratum's total weight, and no uniform drawn yet
                group_w[inverse[r, i]] = 0.0
                group_a[inverse[r, i]] = 0.0
                group_u[inverse[r, i]] = -1.0
            for i in range(n):
                group_w[inverse[r, i]] += weights[r, i]
        for i in range(n):
            m = 0
            if m_e > 1:
                if stratified:
                    g = inverse[r, i]
                    if group_u[g] < 0.0:
                        group_u[g] = next_double(generators[e])
                    w_i = weights[r, i]
                    if group_w[g] > 0.0:
                        v = (group_a[g] + group_u[g] * w_i) / group_w[g] * acc
                    else:  # a stratum without weight: its outcomes matter to none
                        v = group_u[g] * acc
                    group_a[g] += w_i
                else:
                    v = next_double(generators[e]) * acc
                while m < m_e - 1 and cdf[m] <= v:
                    m += 1
            u = inverse[r, i]
            cell[e, i] = u * m_e + m
            ends[e, i, 0] = positions[r, i, 0] + disp[r, m, 0]
            ends[e, i, 1] = positions[r, i, 1] + disp[r, m, 1]
            f = first_hit[r, u, m]
            g = first_goal[r, u, m]
            reached[e, i] = g < f
            collided[e, i] = f < k[r] and not g < f
        if survive[e]:
            status[e] = _condition(weights[r], collided[e], reached[e], new_weights[e],
                                   threshold)
        else:
            new_weights[e] = weights[r]
        if status[e] <= 1:
            mx, my = _weighted_mean(new_weights[e], ends[e])
            mean[e, 0] = mx
            mean[e, 1] = my
    return floats, ints, flags


def move_views(floats: np.ndarray, ints: np.ndarray, flags: np.ndarray, n_env: int,
               n: int) -> tuple[np.ndarray, ...]:
    """:func:`move_batch`'s buffers as its arrays (views): ends (E, N, 2), lineage ids,
    collided, reached, weights (E, N), status (E,), mean (E, 2)."""
    size = n_env * n
    return (floats[: 2 * size].reshape(n_env, n, 2), ints[:size].reshape(n_env, n),
            flags[:size].reshape(n_env, n), flags[size:].reshape(n_env, n),
            floats[2 * size : 3 * size].reshape(n_env, n), ints[size:],
            floats[3 * size :].reshape(n_env, 2))


@njit(cache=True)
def condition_batch(weights: np.ndarray, collided: np.ndarray, reached: np.ndarray,
                    positions: np.ndarray, threshold: float):
    """:func:`_condition` for E beliefs (continuous motion, whose moves are drawn apart):
    weights (E, N), a status per belief and the mean (E, 2) where the status is 1."""
    n_env = weights.shape[0]
    out = np.empty_like(weights)
    status = np.empty(n_env, dtype=np.intp)
    mean = np.zeros((n_env, 2))
    for e in range(n_env):
        status[e] = _condition(weights[e], collided[e], reached[e], out[e], threshold)
        if status[e] == 1:
            mx, my = _weighted_mean(out[e], positions[e])
            mean[e, 0] = mx
            mean[e, 1] = my
    return out, status, mean


@njit(cache=True)
def resample_batch(positions: np.ndarray, weights: np.ndarray, ids: np.ndarray,
                   uniforms: np.ndarray):
    """Systematic resampling of E beliefs (one uniform each): new positions (E, N, 2), lineage
    ids (E, N) and means (E, 2); the weights become uniform. Particle j takes the first index
    whose normalised cumulative weight exceeds ``(u + j) / N`` (``searchsorted`` right)."""
    n_env, n = weights.shape[0], weights.shape[1]
    out = np.empty((n_env, n, 2))
    out_ids = np.empty((n_env, n), dtype=ids.dtype)
    mean = np.zeros((n_env, 2))
    cdf = np.empty(n)
    share = 1.0 / n
    for e in range(n_env):
        acc = 0.0
        for i in range(n):
            acc += weights[e, i]
            cdf[i] = acc
        for i in range(n):
            cdf[i] = cdf[i] / acc
        idx = 0
        mx = 0.0
        my = 0.0
        for j in range(n):
            at = (uniforms[e] + j) / n
            while idx < n and cdf[idx] <= at:
                idx += 1
            src = min(idx, n - 1)
            out[e, j, 0] = positions[e, src, 0]
            out[e, j, 1] = positions[e, src, 1]
            out_ids[e, j] = ids[e, src]
            mx += share * out[e, j, 0]
            my += share * out[e, j, 1]
        mean[e, 0] = mx
        mean[e, 1] = my
    return out, out_ids, mean


@njit(cache=True)
def lower_to_polygon(sdf: np.ndarray, xs: np.ndarray, ys: np.ndarray, poly: np.ndarray,
                     ix0: int, ix1: int, iy0: int, iy1: int) -> None:
    """Lower ``sdf[iy, ix]`` (float64, in place) over the box to the exact signed distance
    from grid point ``(xs[ix], ys[iy])`` to the convex counter-clockwise polygon ``poly``.

    The operations of ``field.polygon_sdf`` and ``np.minimum`` in their order, so the field is
    the same to the bit (tested), without the (points, edges, 2) temporaries of each rock.
    """
    m = poly.shape[0]
    for iy in range(iy0, iy1):
        y = ys[iy]
        for ix in range(ix0, ix1):
            x = xs[ix]
            best = np.inf
            inside = True
            for k in range(m):
                j = k + 1 if k + 1 < m else 0
                ex = poly[j, 0] - poly[k, 0]
                ey = poly[j, 1] - poly[k, 1]
                rx = x - poly[k, 0]
                ry = y - poly[k, 1]
                t = min(max((rx * ex + ry * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                dx = rx - t * ex
                dy = ry - t * ey
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
                if ex * ry - ey * rx < 0.0:
                    inside = False
            d = np.sqrt(best)
            v = -d if inside else d
            if not sdf[iy, ix] < v:  # np.minimum's choice, signed zeros included
                sdf[iy, ix] = v


@njit(cache=True)
def predict_batch(field_ints: np.ndarray, field_floats: np.ndarray, positions: np.ndarray,
                  weights: np.ndarray, ids: np.ndarray, collapsed: np.ndarray,
                  generators: np.ndarray, disp: np.ndarray, n_out: np.ndarray,
                  probs: np.ndarray, n_moves: np.ndarray, goal: np.ndarray,
                  goal_radius: np.ndarray, threshold: float, stratified: bool,
                  p_out: np.ndarray):
    """E beliefs (one filter setting) each moved ``n_moves[e]`` times, conditioned on
    surviving every move: per move, :func:`sweep_batch` (``p_hat`` into ``p_out[e, m]``),
    :func:`move_batch` with survival, then :func:`resample_batch` (one uniform from the
    belief's generator) or the recovery (each particle at its last free probe, uniform
    weights) where the status asks. That is ``assess`` then ``advance`` move after move, the
    same kernels on the same rows and draws, so the same bits (tested), without a Python
    round per move (a schedule predicts tens of moves of tens of forks per decision).

    Move m of belief e: its outcomes ``disp[e, m, :n_out[e, m]]`` with ``probs[e, m]``; its
    field row e of ``field_ints`` / ``field_floats`` (:func:`sweep_batch`; index 7: the probe
    spacing). Returns the final positions (E, N, 2), weights, lineage ids, collided and
    reached flags (E, N), and whether the last move recovered (E,); a belief that did not
    move keeps its inputs (and its ``collapsed`` flag, which a move clears)."""
    n_env, n = positions.shape[0], positions.shape[1]
    m_max = disp.shape[2]
    pos = positions.copy()
    w = weights.copy()
    idv = ids.copy()
    collided = np.zeros((n_env, n), dtype=np.bool_)
    reached = np.zeros((n_env, n), dtype=np.bool_)
    recovered = np.zeros(n_env, dtype=np.bool_)
    col = collapsed.copy()
    for m in range(disp.shape[1]):
        count = 0
        for e in range(n_env):
            if m < n_moves[e]:
                count += 1
        if count == 0:
            break
        live = np.empty(count, dtype=np.intp)
        j = 0
        for e in range(n_env):
            if m < n_moves[e]:
                live[j] = e
                j += 1
        # the live beliefs' rows, this move's outcomes (copies: the calls read them whole)
        fi, ff, ps, ws = field_ints[live], field_floats[live], pos[live], w[live]
        ii, cs, gs, rs, gens = idv[live], col[live], goal[live], goal_radius[live], \
            generators[live]
        ds, ns, qs = disp[live, m], n_out[live, m], probs[live, m]
        ints, floats, _ = sweep_batch(fi, ff, ps, ws, ii, cs, ds, ns, qs, gs, rs,
                                      np.zeros(count, dtype=np.bool_))
        at = floats.shape[0] - count
        for j in range(count):
            p_out[live[j], m] = floats[at + j]
        fbuf, ibuf, flags = move_batch(np.arange(count), ps, ws, ds, ns, qs, ints, floats,
                                       gens, np.ones(count, dtype=np.bool_), threshold,
                                       stratified)
        size = count * n
        ends = fbuf[: 2 * size].reshape((count, n, 2))
        new_w = fbuf[2 * size : 3 * size].reshape((count, n))
        cell = ibuf[:size].reshape((count, n))
        status = ibuf[size:]
        hit = flags[:size].reshape((count, n))
        goal_hit = flags[size:].reshape((count, n))
        for j in range(count):
            e = live[j]
            pos[e] = ends[j]
            w[e] = new_w[j]
            idv[e] = cell[j]
            collided[e] = hit[j]
            reached[e] = goal_hit[j]
            col[e] = False
            recovered[e] = False
            if status[j] == 3:  # no weight left: ParticleBelief._recover's last free probes
                _, k, inverse, first_hit, _, _, _, _ = sweep_arrays(ints, floats, count, n,
                                                                    m_max)
                spacing = ff[j, 7]
                for i in range(n):
                    o = cell[j, i] % ns[j]
                    f = first_hit[j, inverse[j, i], o]
                    if f < k[j]:  # field.probe_before: the probe before the first hit
                        if f > 0:
                            dx, dy = ds[j, o, 0], ds[j, o, 1]
                            length = np.sqrt(dx * dx + dy * dy)
                            frac = min(spacing * f, length) / max(length, 1e-12)
                            pos[e, i, 0] = ps[j, i, 0] + frac * dx
                            pos[e, i, 1] = ps[j, i, 1] + frac * dy
                        else:
                            pos[e, i, 0] = ps[j, i, 0]
                            pos[e, i, 1] = ps[j, i, 1]
                w[e] = 1.0 / n
                collided[e] = False
                reached[e] = False
                recovered[e] = True
            elif status[j] == 2:  # the effective sample size fell: resample (one uniform)
                u = np.empty(1)
                u[0] = next_double(generators[e])
                out, out_ids, _ = resample_batch(pos[e : e + 1], w[e : e + 1],
                                                 idv[e : e + 1], u)
                pos[e] = out[0]
                idv[e] = out_ids[0]
                w[e] = 1.0 / n
    return pos, w, idv, collided, reached, recovered, col
