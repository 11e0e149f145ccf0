"""The world's collision queries: the short sweeps find what the longest one finds, in any
order of queries, and the queries skipped as out of reach would have found nothing."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.estimation.noise import FixModel, FixNoise, MotionModel, MotionNoise
from uwloc.sim.assembly import load_assets
from uwloc.sim.scene import SWEEP_PROBES
from uwloc.sim.world import World


def _moves(assets, world: World, n: int, rng: np.random.Generator):
    """Starts, displacements and probe distances of ``n`` moves from jittered water cells:
    one-cell moves, diagonal ones and longer ones, in every direction."""
    water = np.argwhere(assets.map.water)
    starts = assets.map.cell_centers(water[rng.integers(len(water), size=n)])
    starts += rng.uniform(-3.0, 3.0, starts.shape)
    scale = assets.map.cell_size * rng.choice([0.3, 1.0, np.sqrt(2), 2.5, 5.0], size=n)
    angle = rng.uniform(-np.pi, np.pi, n)
    disps = np.stack([np.cos(angle), np.sin(angle)], axis=1) * scale[:, None]
    steps = []
    for d in disps:
        s = world.spacing * np.arange(1, max(int(np.ceil(np.hypot(*d) / world.spacing)), 1) + 1)
        s[-1] = np.hypot(*d)
        steps.append(s)
    return starts, disps, steps


def _world(name: str) -> tuple[World, object]:
    assets = load_assets(name)
    cs = assets.map.cell_size
    world = World(assets.scene, MotionModel(MotionNoise(), cs, cs), FixModel(FixNoise(), cs))
    return world, assets


@pytest.mark.parametrize("name", ["train", "chesapeake", "gen:1000"])
def test_short_sweeps_find_the_contacts_of_the_longest(name):
    world, assets = _world(name)
    lengths = [n for n, _ in assets.scene.sweeps]
    assert lengths[-1] == SWEEP_PROBES and len(lengths) > 1
    world.reach = None  # every query through MuJoCo
    rng = np.random.default_rng(0)
    starts, disps, steps = _moves(assets, world, 1500, rng)
    short = [world.first_contact(a, d, s) for a, d, s in zip(starts, disps, steps, strict=True)]
    # in another order: a sweep left out by one query must not touch the next one's probes
    order = rng.permutation(len(starts))
    shuffled = {int(i): world.first_contact(starts[i], disps[i], steps[i]) for i in order}
    assert [shuffled[i] for i in range(len(starts))] == short
    longest = assets.scene.sweeps[-1][1]
    world._sweep_for = [longest] * SWEEP_PROBES  # every query on the longest sweep
    long = [world.first_contact(a, d, s) for a, d, s in zip(starts, disps, steps, strict=True)]
    assert short == long
    hits = np.array(short) < np.array([len(s) for s in steps])
    assert 0.1 < hits.mean() < 0.9  # both outcomes well sampled


@pytest.mark.parametrize("name", ["train", "chesapeake", "gen:1000"])
def test_queries_out_of_reach_of_rocks_find_nothing(name):
    world, assets = _world(name)
    rng = np.random.default_rng(2)
    starts, disps, steps = _moves(assets, world, 3000, rng)
    reach = world.reach
    assert reach is not None and not reach.seabed_reachable
    queries = []
    collide = world._collide

    def counting(*args):
        queries.append(args)
        return collide(*args)

    world._collide = counting  # type: ignore[method-assign]
    fast = [world.first_contact(a, d, s) for a, d, s in zip(starts, disps, steps, strict=True)]
    ran = len(queries)
    world.reach = None  # every query through MuJoCo
    full = [world.first_contact(a, d, s) for a, d, s in zip(starts, disps, steps, strict=True)]
    del world._collide
    assert fast == full
    skipped = 1.0 - ran / (len(queries) - ran)
    assert 0.2 < skipped < 0.95  # many queries skipped, many not


def test_compiled_hypot_is_pythons():
    """The compiled moves' lengths: CPython's ``math.hypot`` to the bit (libm's differs)."""
    import math

    from uwloc.sim.pyfloat import MATCHES_PYTHON, hypot

    if not MATCHES_PYTHON:
        pytest.skip("another interpreter's math.hypot: the moves take the Python path")

    rng = np.random.default_rng(7)
    n = 40_000
    near = rng.uniform(0.0, 20.0, n)
    pairs = [
        (rng.uniform(-30.0, 30.0, n), rng.uniform(-30.0, 30.0, n)),
        (np.round(rng.uniform(-20.0, 20.0, n), 2), np.round(rng.uniform(-20.0, 20.0, n), 1)),
        (near, near * (1.0 + rng.normal(0.0, 1e-8, n))),
        (rng.uniform(0.0, 20.0, n), rng.uniform(0.0, 1e-6, n)),
        (np.exp(rng.uniform(-700.0, 700.0, n)), -np.exp(rng.uniform(-700.0, 700.0, n))),
        tuple(rng.integers(0, 2**63, (2, n), dtype=np.uint64).view(np.float64)),
        tuple(rng.integers(0, 2**52, (2, n), dtype=np.uint64).view(np.float64)),  # subnormal
    ]
    special = [0.0, -0.0, 1.0, -3.0, 4.0, 1.44, 0.6, 5e-324, 2.2250738585072014e-308,
               1.7976931348623157e308, math.inf, -math.inf, math.nan]
    pairs.append((np.repeat(special, len(special)), np.tile(special, len(special))))
    for xs, ys in pairs:
        for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
            want, got = math.hypot(x, y), hypot(x, y)
            assert got == want or (math.isnan(got) and math.isnan(want)), (x, y, got, want)
    xs, ys = pairs[0]
    libm = np.hypot(xs, ys).tolist()
    assert any(math.hypot(x, y) != v for x, y, v in zip(xs.tolist(), ys.tolist(), libm,
                                                        strict=True))  # libm's is another


@pytest.mark.parametrize("name", ["train", "chesapeake", "gen:1000"])
def test_compiled_move_gives_the_python_moves(name):
    """A move that the compiled call finishes (no rock in reach, inside the map) is the move
    the Python steps make (``reach=None`` takes them all): every field, to the bit."""
    fast, assets = _world(name)
    slow, _ = _world(name)
    slow.reach = None
    rng = np.random.default_rng(5)
    water = np.argwhere(assets.map.water)
    starts = assets.map.cell_centers(water[rng.integers(len(water), size=1500)])
    starts += rng.uniform(-3.0, 3.0, starts.shape)
    angle = rng.uniform(-np.pi, np.pi, len(starts))
    scale = assets.map.cell_size * rng.choice([0.0, 0.5, 1.0, np.sqrt(2), 3.0], len(starts))
    commands = np.stack([np.cos(angle), np.sin(angle)], axis=1) * scale[:, None]
    fields = ("dx", "dy", "first_hit", "collided", "out_of_bounds", "duration", "n_probes")
    kinds = set()
    for i, (xy, u) in enumerate(zip(starts, commands, strict=True)):
        for world in (fast, slow):
            world.reset(xy, 0.3, np.random.default_rng(i), np.random.default_rng(0))
        a, b = fast.move(u), slow.move(u)
        assert a.start.tobytes() == b.start.tobytes() and a.end.tobytes() == b.end.tobytes()
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields], i
        assert (fast.heading, fast.time) == (slow.heading, slow.time), i
        kinds.add((a.collided, a.first_hit == a.n_probes))
    assert kinds >= {(False, True), (True, False)}  # free moves and collisions both seen


def test_batched_moves_are_the_worlds_own_moves():
    """``move_worlds`` (the vector env's moves: draws and free moves of many worlds in one
    compiled call) gives every world the moves ``World.move`` gives it alone: every field to
    the bit, the generators left in step, over consecutive moves free and colliding, on two
    scenes in one call, with the paper's noise, none, a current, and Gaussian noise (drawn in
    Python)."""
    from uwloc.sim.world import move_worlds

    noises = [MotionNoise(), MotionNoise(kind="none"), MotionNoise(current=(0.3, -0.2)),
              MotionNoise(kind="gaussian")]
    pairs, assets_of = [], {}
    for name in ("chesapeake", "gen:1000"):
        assets_of[name] = assets = load_assets(name)
        cs = assets.map.cell_size
        for noise in noises:
            for _ in range(3):
                pairs.append(tuple(World(assets.scene, MotionModel(noise, cs, cs),
                                         FixModel(FixNoise(), cs)) for _ in range(2)))
    assert pairs[0][0].compiled_moves and not pairs[3 * 3][0].compiled_moves
    rng = np.random.default_rng(8)
    for e, (alone, batched) in enumerate(pairs):
        gmap = alone.scene.map
        water = np.argwhere(gmap.water)
        xy = gmap.cell_centers(water[rng.integers(len(water), size=1)])[0]
        for world in (alone, batched):
            world.reset(xy, 0.1, np.random.default_rng(e), np.random.default_rng(0))
    fields = ("dx", "dy", "first_hit", "collided", "out_of_bounds", "duration", "n_probes")
    kinds = set()
    for _ in range(60):
        commands = []
        for alone, _ in pairs:
            angle = rng.uniform(-np.pi, np.pi)
            length = alone.scene.map.cell_size * rng.choice([0.0, 1.0, np.sqrt(2), 2.0])
            commands.append(np.array([np.cos(angle), np.sin(angle)]) * length)
        moved = move_worlds([b for _, b in pairs], commands)
        for (alone, batched), u, b in zip(pairs, commands, moved, strict=True):
            a = alone.move(u)
            assert a.start.tobytes() == b.start.tobytes() and a.end.tobytes() == b.end.tobytes()
            assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
            assert (alone.heading, alone.time) == (batched.heading, batched.time)
            assert alone.position.tobytes() == batched.position.tobytes()
            kinds.add((a.collided, a.first_hit == a.n_probes))
            if a.collided or a.out_of_bounds:  # start again from water, both alike
                gmap = alone.scene.map
                water = np.argwhere(gmap.water)
                xy = gmap.cell_centers(water[rng.integers(len(water), size=1)])[0]
                for world in (alone, batched):
                    world.position = xy.copy()
    for alone, batched in pairs:  # the generators in step afterwards
        assert alone._rng_motion.random() == batched._rng_motion.random()
    assert kinds >= {(False, True), (True, False)}


def test_a_copied_world_draws_from_its_own_generator():
    """A copy (or an unpickled world) takes its own generator's address for the compiled
    draws: it moves as the original would, and moving it leaves the original's generator
    alone (an address copied over would draw from the original's)."""
    import copy

    from uwloc.sim.world import move_worlds

    original, assets = _world("gen:1000")
    replica, _ = _world("gen:1000")
    xy = assets.map.cell_centers(np.argwhere(assets.map.water)[:1])[0]
    for world in (original, replica):
        world.reset(xy, 0.0, np.random.default_rng(3), np.random.default_rng(0))
    clone = copy.deepcopy(original)
    u = np.array([0.01, 0.0])  # a short move in open water: drawn in the compiled call
    assert clone.compiled_moves
    # the compiled moves read the reach table by address: the clone's own table
    assert clone.reach is not None and original.reach is not None
    assert clone.reach.kernel_ints[0] == clone.reach.table.ctypes.data
    assert clone.reach.kernel_ints[0] != original.reach.kernel_ints[0]
    for _ in range(20):
        a, b = move_worlds([clone, replica], [u, u])
        assert (a.dx, a.dy) == (b.dx, b.dy)
    assert original._rng_motion.random() == np.random.default_rng(3).random()


def test_a_sampler_without_compiled_constants_is_drawn_in_python():
    """A user's own motion sampler needs only ``draw``: without ``draw_constants`` the world
    takes ``World.move`` in ``move_worlds`` too, and draws through the sampler."""
    from uwloc.sim.world import move_worlds

    class Nudge:
        def draw(self, ux: float, uy: float, rng: np.random.Generator) -> tuple[float, float]:
            return ux + 0.01 * rng.random(), uy

    assets = load_assets("gen:1000")
    cs = assets.map.cell_size
    world = World(assets.scene, Nudge(), FixModel(FixNoise(), cs))
    xy = assets.map.cell_centers(np.argwhere(assets.map.water)[:1])[0]
    world.reset(xy, 0.0, np.random.default_rng(1), np.random.default_rng(0))
    assert not world.compiled_moves
    (move,) = move_worlds([world], [np.array([0.05, 0.0])])
    assert move.dx == 0.05 + 0.01 * np.random.default_rng(1).random()
