"""The low-level navigator: hazard-free paths to the goal, one step per waypoint, replanning.

Routes are shortest paths on the map's cells (8-connected, no corner cutting) whose cost grows
as clearance from the rocks shrinks, so paths keep to the middle of channels. One Dijkstra from
the goal gives every cell its next hop and its distance to go, so replanning after a fix, and the
planner feature ``d_hat``, cost a table walk rather than a search. Clearance comes from the
collision field (the one geometry), sampled at cell centres and handed in by the env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from uwloc.errors import UwlocError
from uwloc.sim.maps import Cell, GridMap

_NEIGHBOURS = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]


@dataclass(frozen=True)
class NavigatorConfig:
    """Path planning settings; distances in cells."""

    min_clearance: float = 0.3  # a cell centre this close to rock is not traversable
    preferred_clearance: float = 1.5  # below this, steps cost more ...
    clearance_weight: float = 2.0  # ... by up to this factor

    def __post_init__(self) -> None:
        if self.min_clearance < 0 or self.preferred_clearance <= 0 or self.clearance_weight < 0:
            raise UwlocError("NavigatorConfig: clearances must be positive, weight >= 0")


@dataclass
class Route:
    """Shortest-path tree towards one goal cell."""

    goal: Cell
    hops: np.ndarray  # flat cell index of the next cell towards the goal (-1 unreachable)
    steps: np.ndarray  # (rows, cols) geometric path length to the goal in cells (inf: none)
    # cell centres (k, 2) from a start cell to the goal, filled as replanning asks for them
    chains: dict[int, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @cached_property
    def next_hop(self) -> list[int]:
        """``hops`` as a list, for callers that walk it hop by hop in Python (CC-POMCP's
        model); built on first use: the env's walks are short (85 us per new goal saved)."""
        return self.hops.tolist()


class RoutePlanner:
    """Route search on one map, shared by every episode on it (routes cached per goal)."""

    def __init__(self, gmap: GridMap, clearance: np.ndarray, config: NavigatorConfig | None = None,
                 cache_size: int = 16) -> None:
        self.map = gmap
        self.config = config or NavigatorConfig()
        self.step = gmap.cell_size
        self.clearance = clearance / gmap.cell_size  # cells
        self.traversable = gmap.water & (self.clearance >= self.config.min_clearance)
        self._rows, cols = gmap.shape
        self._cols = cols
        # nearest traversable cell of every cell, for beliefs that sit in or next to rock
        _, (nr, nc) = ndimage.distance_transform_edt(~self.traversable, return_indices=True)
        self.nearest = (nr * cols + nc).ravel().astype(np.int64)  # read-only, per map
        self.nearest.flags.writeable = False
        self._nearest_list = self.nearest.tolist()
        self._graph = _both_directions(self._build_graph())
        # the bucketed search's arrays (its buckets are one unit of cost wide: every step
        # costs at least 1, a clearance penalty only adds)
        graph = self._graph
        self._bucketed = graph.nnz > 0 and float(graph.data.min()) >= 1.0
        self._csr = (graph.indptr.astype(np.int64), graph.indices.astype(np.int64),
                     graph.data.astype(np.float64))
        self.centers = gmap.cell_centers(np.argwhere(np.ones(gmap.shape, dtype=bool)))
        self._center_list = self.centers.tolist()
        self._cached_search = lru_cache(maxsize=cache_size)(self._search)

    def route_to(self, goal: Cell) -> Route:
        """The shortest-path tree to ``goal`` (the ``cache_size`` most recent goals cached)."""
        return self._cached_search((int(goal[0]), int(goal[1])))

    def _search(self, goal: Cell) -> Route:
        if not self.traversable[goal]:
            raise UwlocError(f"{self.map.source}: goal cell {goal} is not open water")
        g = goal[0] * self._cols + goal[1]
        next_hop, unique = _bucket_tree(*self._csr, g) if self._bucketed else (None, False)
        if not unique:  # equal-cost routes: scipy's heap order picks, as it always did
            _, pred = dijkstra(self._graph, directed=True, indices=g, return_predecessors=True)
            next_hop = np.where(pred < 0, -1, pred)
            next_hop[g] = g
        next_hop.flags.writeable = False  # shared by every episode towards this goal
        steps = self._path_lengths(next_hop, g)
        return Route(goal=goal, hops=next_hop, steps=steps.reshape(self.map.shape))

    def steps_to_goal(self, route: Route, xy: np.ndarray) -> float:
        """Steps from ``xy`` to the route's goal along the route."""
        x, y = xy.tolist()[:2] if isinstance(xy, np.ndarray) else _floats(xy)  # (hot)
        node = self._node(x, y)
        cx, cy = self._center_list[node]
        to_center = math.hypot(cx - x, cy - y) / self.step
        return route.steps.item(node) + to_center

    def path(self, route: Route, xy: np.ndarray) -> np.ndarray:
        """Waypoints one step apart from ``xy`` along the route to its goal.

        When ``xy`` lies in the route's first cell, the path heads straight for the next cell's
        centre instead of first returning to its own cell's centre, which may be behind it: a
        vehicle that localizes after every move must still make progress. The shortcut stays in
        open water, since the route never cuts corners between neighbouring cells.
        """
        xy = np.asarray(xy, dtype=float)
        start = self.node(xy)
        centers = self._chain(route, start)
        if len(centers) > 1 and self._cell_index(xy) == start:
            centers = centers[1:]
        return _resample(np.concatenate((xy[None, :], centers)), self.step)  # vstack: +3 us

    def _chain(self, route: Route, start: int) -> np.ndarray:
        """Centres of the cells from ``start`` to the goal along the route (cached: replanning
        after every fix walks the same chains again)."""
        centers = route.chains.get(start)
        if centers is None:
            chain = _walk(route.hops, start)
            if chain[-1] < 0:
                xy = self._center_list[start]
                raise UwlocError(f"{self.map.source}: no path from {xy} to the goal")
            centers = route.chains[start] = self.centers[chain]
        return centers

    def _cell_index(self, xy: np.ndarray) -> int:
        """Flat index of the cell containing ``xy`` (-1 outside the grid)."""
        rows, cols = self.map.shape
        col = math.floor(float(xy[0]) / self.step)
        row = rows - 1 - math.floor(float(xy[1]) / self.step)
        return row * cols + col if 0 <= row < rows and 0 <= col < cols else -1

    def node(self, xy: np.ndarray) -> int:
        """Flat index of the traversable cell at, or nearest to, ``xy`` (plain Python: hot)."""
        return self._node(*_floats(xy))

    def nodes(self, xy: np.ndarray) -> np.ndarray:
        """:meth:`node` of each point of ``xy`` (k, 2), in one pass (the same floors and
        clamps: a path's cells, where a schedule reads them by the dozen)."""
        rows, cols = self._rows, self._cols
        col = np.clip(np.floor(xy[:, 0] / self.step), 0, cols - 1).astype(np.int64)
        row = np.clip(rows - 1 - np.floor(xy[:, 1] / self.step), 0, rows - 1).astype(np.int64)
        return self.nearest[row * cols + col]

    def _node(self, x: float, y: float) -> int:
        """:meth:`node` of (x, y): the grid cell clamped to the map (the clamps as
        comparisons: ``min``/``max`` calls cost d_hat a microsecond per step)."""
        rows, cols = self._rows, self._cols
        col = math.floor(x / self.step)
        col = 0 if col < 0 else cols - 1 if col > cols - 1 else col
        row = rows - 1 - math.floor(y / self.step)
        row = 0 if row < 0 else rows - 1 if row > rows - 1 else row
        return self._nearest_list[row * cols + col]

    # ------------------------------------------------------------------ internals
    def _build_graph(self) -> csr_matrix:
        """Each neighbouring pair of traversable cells once (see :func:`_both_directions`)."""
        rows, cols = self.map.shape
        t = self.traversable
        cfg = self.config
        penalty = 1.0 + cfg.clearance_weight * np.clip(
            (cfg.preferred_clearance - self.clearance) / cfg.preferred_clearance, 0.0, 1.0
        )
        src, dst, cost = [], [], []
        idx = np.arange(rows * cols).reshape(rows, cols)
        for dr, dc in _NEIGHBOURS:
            if (dr, dc) < (0, 0):
                continue  # undirected: each pair once
            r0, r1 = max(0, -dr), rows - max(0, dr)
            c0, c1 = max(0, -dc), cols - max(0, dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = t[a] & t[b]
            if dr and dc:  # diagonal: both orthogonal neighbours must be open (no corner cut)
                ok &= t[(slice(r0 + dr, r1 + dr), slice(c0, c1))]
                ok &= t[(slice(r0, r1), slice(c0 + dc, c1 + dc))]
            step_len = float(np.hypot(dr, dc))
            src.append(idx[a][ok])
            dst.append(idx[b][ok])
            cost.append(step_len * 0.5 * (penalty[a][ok] + penalty[b][ok]))
        src_a, dst_a = np.concatenate(src), np.concatenate(dst)
        n = rows * cols
        return coo_matrix((np.concatenate(cost), (src_a, dst_a)), shape=(n, n)).tocsr()

    def _path_lengths(self, next_hop: np.ndarray, goal: int) -> np.ndarray:
        """Geometric length (cells) along the next-hop tree (inf where no route)."""
        return _doubled_lengths(next_hop, self._cols, goal)


class Navigator:
    """The path the vehicle believes it is following: planned, advanced, replanned."""

    def __init__(self, planner: RoutePlanner) -> None:
        self.planner = planner
        self.step = planner.step
        self.route: Route | None = None
        self.waypoints = np.zeros((1, 2))
        self.index = 0

    def set_goal(self, goal: Cell) -> None:
        self.route = self.planner.route_to(goal)

    @property
    def goal_position(self) -> np.ndarray:
        assert self.route is not None
        return self.planner.map.cell_center(self.route.goal)

    def steps_to_goal(self, xy: np.ndarray) -> float:
        """``d_hat``: steps from ``xy`` to the goal along the planned route."""
        assert self.route is not None
        return self.planner.steps_to_goal(self.route, xy)

    def replan(self, xy: np.ndarray) -> None:
        """A fresh path from ``xy`` to the goal, as waypoints one step apart."""
        assert self.route is not None
        self.waypoints = self.planner.path(self.route, xy)
        self.index = 0

    @property
    def path_steps(self) -> int:
        """Commands left on the current path."""
        return len(self.waypoints) - 1 - self.index

    @property
    def remaining(self) -> np.ndarray:
        return self.waypoints[self.index :]

    def next_command(self, belief_mean: np.ndarray) -> tuple[np.ndarray, bool]:
        """The next displacement ``u`` and whether it is the final approach to the goal.

        Along the path, ``u`` is the next segment. Once the path is used up the vehicle believes
        it is at the goal but may not be: it heads for the goal from the belief mean, directly
        when within one step (the final approach, which ends the mission), else after replanning.
        """
        if self.index < len(self.waypoints) - 1:
            return self.waypoints[self.index + 1] - self.waypoints[self.index], False
        to_goal = self.goal_position - belief_mean
        if np.hypot(*to_goal) <= self.step:
            return to_goal, True
        self.replan(belief_mean)
        return self.next_command(belief_mean)

    def advance(self) -> None:
        """The last command was executed (the vehicle now believes it is one waypoint on)."""
        self.index = min(self.index + 1, len(self.waypoints) - 1)


def _floats(xy: np.ndarray) -> tuple[float, float]:
    """A point's two coordinates as Python floats (one ``tolist`` for an array)."""
    if isinstance(xy, np.ndarray):
        x, y = xy.tolist()[:2]
        return x, y
    return float(xy[0]), float(xy[1])


def _both_directions(graph: csr_matrix) -> csr_matrix:
    """The undirected ``graph`` as a directed one: each row lists the row of ``graph`` and
    then the row of its transpose, in stored order.

    That is the order in which scipy's undirected Dijkstra scans a node's edges, so a directed
    search on this graph breaks ties between equal-cost routes the same way (identical
    distances and predecessors for every goal on train, chesapeake and four generated maps,
    checked) without re-transposing the graph on every search (0.18 -> 0.03 ms on chesapeake).
    """
    back = graph.T.tocsr()
    n = graph.shape[0]
    fwd_len, back_len = np.diff(graph.indptr), np.diff(back.indptr)
    indptr = np.concatenate([[0], np.cumsum(fwd_len + back_len)])
    fwd_rows = np.repeat(np.arange(n), fwd_len)
    back_rows = np.repeat(np.arange(n), back_len)
    fwd_at = indptr[fwd_rows] + np.arange(graph.nnz) - graph.indptr[fwd_rows]
    back_at = indptr[back_rows] + fwd_len[back_rows] + np.arange(back.nnz) - back.indptr[back_rows]
    indices = np.empty(indptr[-1], dtype=graph.indices.dtype)
    data = np.empty(indptr[-1])
    indices[fwd_at], data[fwd_at] = graph.indices, graph.data
    indices[back_at], data[back_at] = back.indices, back.data
    return csr_matrix((data, indices, indptr), shape=graph.shape)


@njit(cache=True)
def _bucket_tree(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                 source: int) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    """The shortest-path tree towards ``source`` (each cell's next hop, int32 as scipy's
    predecessors; -1 unreachable, the source its own) as scipy's ``dijkstra`` gives it on
    this graph, and whether it is that tree for sure; twice as fast on a harbour.

    scipy's distances are each cell's least ``dist[v] + cost`` over its neighbours, summed in
    the same floats whatever the search order; its predecessor of a cell is the neighbour
    popped first among those that reach that least distance: the one nearest the source,
    unless two of them are exactly as near, where its Fibonacci heap's order decides. So the
    tree here is scipy's wherever no such tie occurs, and ``False`` says one did (the caller
    then runs scipy). The search itself is Dial's: cells in buckets one unit of cost wide,
    which every edge (cost >= 1) crosses, so a bucket's cells are final in any order."""
    n = indptr.shape[0] - 1
    dist = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    pred = np.full(n, -1, dtype=np.int32)
    tied = np.zeros(n, dtype=np.bool_)
    top = 0.0
    for e in range(data.shape[0]):
        top = max(top, data[e])
    nb = math.ceil(top) + 2  # a ring of buckets: no edge reaches farther ahead
    head = np.full(nb, -1, dtype=np.int64)
    node = np.empty(indices.shape[0] + 1, dtype=np.int64)  # entries: one per improvement
    after = np.empty(indices.shape[0] + 1, dtype=np.int64)
    dist[source] = 0.0
    pred[source] = source
    node[0], after[0], head[0] = source, -1, 0
    used, pending, b = 1, 1, 0
    while pending:
        at = head[b % nb]
        head[b % nb] = -1
        while at >= 0:
            v = node[at]
            at = after[at]
            pending -= 1
            d = dist[v]
            if done[v] or math.floor(d) != b:  # an entry made stale by an improvement
                continue
            done[v] = True
            for e in range(indptr[v], indptr[v + 1]):
                w = indices[e]
                if done[w]:
                    continue
                nd = d + data[e]
                dw = dist[w]
                if nd < dw:
                    dist[w], pred[w], tied[w] = nd, v, False
                    s = math.floor(nd) % nb
                    node[used], after[used], head[s] = w, head[s], used
                    used += 1
                    pending += 1
                elif nd == dw:  # another way to the same distance: the nearer one wins
                    dp = dist[pred[w]]
                    if d < dp:
                        pred[w], tied[w] = v, False
                    elif d == dp:
                        tied[w] = True
        b += 1
    for w in range(n):
        if tied[w]:
            return pred, False
    return pred, True


@njit(cache=True)
def _resample(polyline: np.ndarray, step: float) -> np.ndarray:  # pragma: no cover - compiled
    """Points every ``step`` metres along a polyline, starting at its first point and ending at
    its last (the final gap may be shorter); segments under 1e-9 m are dropped. Compiled (a
    replan after every fix made this a dozen numpy calls), with the numpy version's arithmetic:
    segment lengths by ``hypot``, their running sum in order, ``np.interp``'s rule per point
    (the same waypoints to the bit, tested)."""
    k = polyline.shape[0]
    kept = np.empty((k, 2))
    s = np.empty(k)
    kept[0, 0], kept[0, 1], s[0] = polyline[0, 0], polyline[0, 1], 0.0
    m, total = 1, 0.0
    for i in range(1, k):
        seg = np.hypot(polyline[i, 0] - polyline[i - 1, 0], polyline[i, 1] - polyline[i - 1, 1])
        if seg > 1e-9:
            total += seg
            s[m], kept[m, 0], kept[m, 1] = total, polyline[i, 0], polyline[i, 1]
            m += 1
    if m == 1:
        return polyline[:1].copy()
    n = int(np.ceil(total / step - 1e-9))
    out = np.empty((n + 1, 2))
    j = 0
    for i in range(n + 1):
        at = min(i * step, total)
        while j < m - 1 and s[j + 1] <= at:  # s[j] <= at < s[j + 1], or j the last point
            j += 1
        for c in range(2):
            if j == m - 1 or s[j] == at:
                out[i, c] = kept[j, c]
            else:  # np.interp's slope form, and its fall-back when that is not finite
                slope = (kept[j + 1, c] - kept[j, c]) / (s[j + 1] - s[j])
                v = slope * (at - s[j]) + kept[j, c]
                if np.isnan(v):
                    v = slope * (at - s[j + 1]) + kept[j + 1, c]
                    if np.isnan(v) and kept[j, c] == kept[j + 1, c]:
                        v = kept[j, c]
                out[i, c] = v
    return out


@njit(cache=True)
def _walk(hops: np.ndarray, start: int) -> np.ndarray:  # pragma: no cover - compiled
    """The cells (flat indices) from ``start`` along ``hops`` to the cell that hops to itself
    (the goal), both ends included; ending in -1 where a hop leads nowhere. Compiled: a new
    start's walk, hop by hop in Python, cost a replan 15-50 us on a harbour."""
    n = hops.shape[0]
    out = np.empty(n + 1, dtype=np.int64)
    out[0] = start
    m = 1
    cell = start
    while m <= n:  # a tree from Dijkstra has no cycle: at most n cells
        nxt = hops[cell]
        if nxt == cell:
            break
        out[m] = nxt
        m += 1
        if nxt < 0:
            break
        cell = nxt
    return out[:m]


@njit(cache=True)
def _doubled_lengths(next_hop: np.ndarray, cols: int, goal: int) -> np.ndarray:
    """Each cell's geometric length (cells) to ``goal`` along ``next_hop`` (-1: no route), by
    pointer doubling: round after round a cell adds the length its pointer has gathered and
    jumps to that pointer's pointer, so the sums associate as in the numpy version this
    replaced (the same lengths to the bit, tested). A cell whose pointer has stopped (the
    goal, or a cell without a route, both of length 0) is done: adding 0 changes nothing."""
    n = len(next_hop)
    ptr = np.empty(n, dtype=np.int64)
    acc = np.zeros(n)
    diagonal = np.hypot(1.0, 1.0)  # a hop's length, 1 or sqrt 2 (np.hypot's, as before)
    active = np.empty(n, dtype=np.int64)  # the cells whose pointer still moves
    m = 0
    for v in range(n):
        h = next_hop[v]
        ptr[v] = h if h >= 0 else v
        if h >= 0 and h != v:  # one hop: 1 or sqrt 2, as in the graph
            acc[v] = diagonal if v // cols != h // cols and v % cols != h % cols else 1.0
            active[m] = v
            m += 1
    nxt_ptr = ptr.copy()
    nxt_acc = acc.copy()
    while m:
        # one round from (ptr, acc) into (nxt_ptr, nxt_acc), then the two swap: a cell done
        # this round writes its final values into both, so either may be read from then on
        keep = 0
        for i in range(m):
            v = active[i]
            p = ptr[v]
            nxt_acc[v] = acc[v] + acc[p]
            nxt_ptr[v] = ptr[p]
        for i in range(m):
            v = active[i]
            q = nxt_ptr[v]
            if nxt_ptr[q] != q:
                active[keep] = v
                keep += 1
            else:
                ptr[v], acc[v] = q, nxt_acc[v]
        m = keep
        ptr, nxt_ptr = nxt_ptr, ptr
        acc, nxt_acc = nxt_acc, acc
    out = np.empty(n)
    for v in range(n):
        out[v] = acc[v] if ptr[v] == goal else np.inf
    out[goal] = 0.0
    return out


def route_tree_arrays(planner: RoutePlanner, route: Route) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
    """Read-only arrays of ``route`` for the estimation side (``uwloc.estimation.lm_floor``):
    each cell's next hop towards the goal (-1: unreachable), the traversable cell a plan from
    each cell starts at (``RoutePlanner.node``), and each cell's path length to the goal."""
    return (route.hops.astype(np.int64, copy=False),
            planner.nearest, route.steps.ravel())
