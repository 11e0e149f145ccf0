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
