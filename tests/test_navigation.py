"""The navigator: hazard-free paths one step apart, replanning, and d_hat."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.sim import navigation
from uwloc.sim.assembly import load_assets
from uwloc.sim.navigation import Navigator


def _planned() -> tuple[Navigator, object, np.ndarray]:
    """A navigator on `train` with its path planned from the start."""
    assets = load_assets("train")
    nav = Navigator(assets.planner)
    nav.set_goal(assets.map.goal)
    start = assets.map.cell_center(assets.map.start)
    nav.replan(start)
    return nav, assets, start


def test_path_is_hazard_free_and_one_step_apart():
    nav, assets, start = _planned()
    wp = nav.waypoints
    step = assets.map.cell_size
    gaps = np.hypot(*np.diff(wp, axis=0).T)
    assert np.allclose(gaps[:-1], step, atol=0.35 * step) and gaps[-1] <= step + 1e-9
    assert np.allclose(wp[0], start) and np.allclose(wp[-1], nav.goal_position)
    field = assets.field
    probes = field.probes(wp[:-1], np.diff(wp, axis=0), field.radius)
    # a noise-free run of the path never touches rock, and keeps a margin from it
    assert (field.distance(probes) > 2 * field.radius).all()
    assert 45 <= nav.path_steps <= 65  # "about 55 steps"


def test_the_cells_of_many_points_are_each_points_cell() -> None:
    """``nodes`` (one pass over a path) gives ``node`` of every point: cell borders, rock
    (its nearest open cell) and points off the map included."""
    nav, assets, _ = _planned()
    planner, step = nav.planner, assets.map.cell_size
    w, h = assets.map.size_m
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.uniform([-2 * step, -2 * step], [w + 2 * step, h + 2 * step],
                                         (500, 2)),
                             step * rng.integers(0, 20, (100, 2)).astype(float),  # borders
                             nav.waypoints])
    assert planner.nodes(points).tolist() == [planner.node(p) for p in points]


def test_replanning_from_a_fix_and_steps_to_goal():
    nav, _, start = _planned()
    full = nav.steps_to_goal(start)
    assert abs(full - nav.path_steps) <= 3
    for _ in range(10):
        nav.advance()
    here = nav.waypoints[nav.index] + np.array([2.0, -3.0])
    nav.replan(here)
    assert np.allclose(nav.waypoints[0], here) and nav.index == 0
    assert nav.steps_to_goal(here) < full - 5


def test_exhausted_path_heads_for_the_goal_from_the_belief_mean():
    nav, _, _ = _planned()
    while nav.path_steps:
        nav.advance()
    mean = nav.goal_position + np.array([4.0, 3.0])
    u, final = nav.next_command(mean)
    assert final and np.allclose(u, [-4.0, -3.0])
    far = nav.goal_position + np.array([40.0, 0.0])  # four steps away: replan instead
    u, final = nav.next_command(far)
    assert not final and nav.path_steps >= 3


def test_replanning_never_backtracks_to_the_cell_centre():
    """A vehicle that localizes after every move still makes progress (static:1 used to
    shuttle between two points, the replanned path returning to the centre of its cell)."""
    nav, _, start = _planned()
    first = nav.waypoints[1]
    nav.replan(first)  # a fix right where the first move was meant to end
    u = nav.waypoints[1] - nav.waypoints[0]
    assert np.dot(u, first - start) > 0.5 * np.dot(first - start, first - start)
    from uwloc.planners.base import make_planner
    from uwloc.planners.episode import run_episode
    from uwloc.sim.env import LocalizeEnv

    env = LocalizeEnv(map="train")
    results = [run_episode(env, make_planner("static:1"), seed) for seed in range(10)]
    assert not any(r.timeout for r in results)
    assert sum(r.success for r in results) >= 7


def test_directed_search_breaks_ties_as_scipys_undirected_one():
    """Routes search the graph stored in both directions (faster); every goal must get the
    distances and predecessors of scipy's undirected search on the one-direction graph."""
    from scipy.sparse.csgraph import dijkstra

    planner = load_assets("train").planner
    one_way = planner._build_graph()
    for goal in np.flatnonzero(planner.traversable.ravel()):
        want = dijkstra(one_way, directed=False, indices=int(goal), return_predecessors=True)
        got = dijkstra(planner._graph, directed=True, indices=int(goal),
                       return_predecessors=True)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1]), goal



@pytest.mark.parametrize("name", ["train", "chesapeake", "st_thomas", "gen:0", "gen:1"])
def test_bucketed_search_gives_scipys_tree_or_says_it_cannot(name):
    """The compiled search's tree is scipy's wherever it claims so; where equal-cost routes
    tie (gen:0 has them) it says so, and the planner's route is then scipy's all the same."""
    from scipy.sparse.csgraph import dijkstra

    planner = load_assets(name).planner
    assert planner._bucketed
    goals = np.flatnonzero(planner.traversable.ravel())
    ties = 0
    for goal in goals[:: max(1, len(goals) // 200)]:
        _, pred = dijkstra(planner._graph, directed=True, indices=int(goal),
                           return_predecessors=True)
        want = np.where(pred < 0, -1, pred)
        want[goal] = goal
        hops, unique = navigation._bucket_tree(*planner._csr, int(goal))
        if unique:
            assert hops.dtype == want.dtype and np.array_equal(hops, want), goal
        else:
            ties += 1
        route = planner._search(divmod(int(goal), planner._cols))
        assert route.hops.dtype == want.dtype and np.array_equal(route.hops, want), goal
    if name == "gen:0":  # ties do occur: the check must be able to fire
        assert ties > 0


def _lengths_by_numpy(next_hop: np.ndarray, cols: int, goal: int) -> np.ndarray:
    """The pointer doubling in numpy, as the routes were measured before it was compiled."""
    n = len(next_hop)
    reach = next_hop >= 0
    ptr = np.where(reach, next_hop, np.arange(n))
    acc = np.zeros(n)
    nodes = np.flatnonzero(reach & (ptr != np.arange(n)))
    row, col = np.divmod(nodes, cols)
    next_row, next_col = np.divmod(ptr[nodes], cols)
    acc[nodes] = np.hypot(row - next_row, col - next_col)
    while True:
        nxt = ptr[ptr]
        if np.array_equal(nxt, ptr):
            break
        acc = acc + acc[ptr]
        ptr = nxt
    acc[ptr != goal] = np.inf
    acc[goal] = 0.0
    return acc


@pytest.mark.parametrize("name", ["train", "chesapeake", "gen:0", "gen:1000"])
def test_route_lengths_match_the_numpy_pointer_doubling(name):
    planner = load_assets(name).planner
    goals = np.flatnonzero(planner.traversable.ravel())
    for goal in goals[:: max(1, len(goals) // 150)]:
        route = planner._search(divmod(int(goal), planner._cols))
        hops = np.array(route.next_hop)
        want = _lengths_by_numpy(hops, planner._cols, int(goal))
        assert route.steps.ravel().tobytes() == want.tobytes(), goal
        assert np.isinf(want).any() and (want > 50).any()  # unreachable cells and long routes


def _resample_by_numpy(polyline: np.ndarray, step: float) -> np.ndarray:
    """Waypoints as numpy placed them before the compiled version."""
    delta = np.diff(polyline, axis=0)
    seg = np.hypot(delta[:, 0], delta[:, 1])
    keep = seg > 1e-9
    if not keep.any():
        return polyline[:1].copy()
    polyline = np.concatenate([polyline[:1], polyline[1:][keep]])
    s = np.concatenate([[0.0], np.cumsum(seg[keep])])
    total = s[-1]
    n = int(np.ceil(total / step - 1e-9))
    at = np.minimum(np.arange(n + 1) * step, total)
    return np.stack([np.interp(at, s, polyline[:, 0]), np.interp(at, s, polyline[:, 1])], axis=1)


def test_waypoints_match_numpys_interpolation():
    rng = np.random.default_rng(0)
    assets = load_assets("chesapeake")
    planner = assets.planner
    cases = []
    cells = np.argwhere(planner.traversable)
    for _ in range(200):  # real routes from off-centre starts
        goal = tuple(int(v) for v in cells[rng.integers(len(cells))])
        route = planner.route_to(goal)
        start = cells[rng.integers(len(cells))]
        if not np.isfinite(route.steps[tuple(start)]):
            continue
        xy = assets.map.cell_center(tuple(start)) + rng.uniform(-4.0, 4.0, 2)
        centers = planner._chain(route, planner.node(xy))
        cases.append((np.vstack([xy[None, :], centers]), planner.step))
    for _ in range(300):  # awkward polylines: repeated and nearly repeated points, any step
        pts = rng.normal(0.0, 20.0, (int(rng.integers(1, 12)), 2))
        pts[rng.random(len(pts)) < 0.3] = pts[0]
        pts[1:][rng.random(len(pts) - 1) < 0.2] += 1e-10
        cases.append((pts, float(rng.uniform(0.5, 15.0))))
    assert len(cases) > 400
    for polyline, step in cases:
        want = _resample_by_numpy(polyline, step)
        got = navigation._resample(polyline, step)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()


def test_compiled_walk_follows_the_hops_to_the_goal():
    """``_walk`` lists the cells a Python walk of the hops visits, and ends in -1 (which
    ``_chain`` turns into an error) where a hop leads nowhere."""
    planner = load_assets("chesapeake").planner
    cells = np.argwhere(planner.traversable)
    rng = np.random.default_rng(3)
    for _ in range(40):
        route = planner.route_to(tuple(int(v) for v in cells[rng.integers(len(cells))]))
        for start in rng.choice(np.flatnonzero(route.hops >= 0), 10):
            want = [int(start)]
            while route.hops[want[-1]] != want[-1]:
                want.append(int(route.hops[want[-1]]))
            assert navigation._walk(route.hops, int(start)).tolist() == want
    broken = np.array([1, 2, -1, 3])
    assert navigation._walk(broken, 0).tolist() == [0, 1, 2, -1]
    assert navigation._walk(broken, 3).tolist() == [3]
    with pytest.raises(navigation.UwlocError, match="no path"):
        planner._chain(navigation.Route(goal=(0, 0), hops=np.full(len(route.hops), -1),
                                        steps=route.steps), 5)
