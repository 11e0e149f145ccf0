"""One geometry: rocks, the MuJoCo scene and the collision field agree."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.estimation.field import polygon_sdf
from uwloc.estimation.noise import FixModel, FixNoise, MotionModel, MotionNoise
from uwloc.sim.assembly import load_assets
from uwloc.sim.rocks import build_rocks, shore_mask
from uwloc.sim.scene import load_scene
from uwloc.sim.world import World


def _world(name: str) -> tuple[World, object]:
    assets = load_assets(name)
    cs = assets.map.cell_size
    world = World(assets.scene, MotionModel(MotionNoise(), cs, cs), FixModel(FixNoise(), cs))
    return world, assets


def _poses(assets, n: int, rng: np.random.Generator) -> np.ndarray:
    """Half uniform over the map, half within two vehicle radii of a rock surface."""
    w, h = assets.map.size_m
    field = assets.field
    uniform = rng.uniform([0, 0], [w, h], (n // 2, 2))
    near = []
    while sum(len(a) for a in near) < n - n // 2:
        cand = rng.uniform([0, 0], [w, h], (20 * n, 2))
        d = field.distance(cand)
        near.append(cand[(d > 0) & (d < 2 * field.radius)])
    return np.vstack([uniform, np.vstack(near)[: n - n // 2]])


@pytest.mark.parametrize("name", ["train", "chesapeake"])
def test_field_agrees_with_mujoco_contacts(name):
    world, assets = _world(name)
    field = assets.field
    rng = np.random.default_rng(0)
    poses = _poses(assets, 10_000, rng)
    truth = np.array([world.hull_in_contact(p) for p in poses])
    inside = assets.map.in_bounds(poses)
    pred = field.collides(poses)
    agree = (truth == pred) | ~inside  # out of bounds is the field's business, not MuJoCo's
    assert truth.sum() > 1000 and (~truth).sum() > 1000  # both sides well sampled
    # any disagreement lies within the field's resolution of a rock surface
    margin = np.abs(field.distance(poses) - field.radius)
    assert (margin[~agree] <= field.resolution).all()
    assert agree.mean() > 0.99


def test_swept_moves_agree_between_world_and_field():
    world, assets = _world("train")
    field = assets.field
    rng = np.random.default_rng(1)
    water = np.argwhere(assets.map.water)
    starts = assets.map.cell_centers(water[rng.integers(len(water), size=1500)])
    starts += rng.uniform(-2, 2, starts.shape)
    angles = rng.uniform(0, 2 * np.pi, len(starts))
    lengths = rng.uniform(0, 1.6 * assets.map.cell_size, len(starts))
    disp = np.c_[np.cos(angles), np.sin(angles)] * lengths[:, None]
    ok = ~field.collides(starts)
    starts, disp = starts[ok], disp[ok]
    probes = field.probes(starts, disp, field.radius)
    pred = field.first_hit(probes) < probes.shape[1]
    truth = []
    for s, d in zip(starts, disp, strict=True):
        length = float(np.hypot(*d))
        n_inner = max(int(np.ceil(length / field.radius)) - 1, 0)
        steps = field.radius * np.arange(1, n_inner + 2, dtype=float)
        steps[-1] = length
        truth.append(world.first_contact(s, d, steps) < len(steps) if length > 0 else False)
    truth = np.array(truth)
    assert truth.sum() > 100
    assert (truth == pred).mean() > 0.98


def test_rocks_are_convex_and_cover_their_cells():
    gmap = load_assets("train").map
    rocks = build_rocks(gmap)
    shore = shore_mask(gmap)
    assert sum(r.kind == "boulder" for r in rocks) == shore.sum()
    covered = np.zeros(gmap.shape, dtype=bool)
    for rock in rocks:
        assert rock.mesh.is_convex
        assert rock.mesh.bounds[1, 2] > 0 > gmap.cruise_depth  # tops stand above the surface
        r0, c0, r1, c1 = rock.cells
        covered[r0 : r1 + 1, c0 : c1 + 1] = True
    assert np.array_equal(covered, gmap.rock)
    scene = load_assets("train").scene
    # every cell corner of a rock cell is inside (or on) the rock's cruise-depth section
    for rock, section in zip(rocks[:50], scene.sections[:50], strict=True):
        r0, c0, r1, c1 = rock.cells
        lo = gmap.cell_center((r1, c0)) - gmap.cell_size / 2
        hi = gmap.cell_center((r0, c1)) + gmap.cell_size / 2
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        assert (polygon_sdf(corners, section) <= 1e-6).all()


def test_rocks_are_deterministic_for_a_seed():
    gmap = load_assets("train").map
    a = build_rocks(gmap)
    b = build_rocks(gmap)
    assert all(np.array_equal(x.mesh.vertices, y.mesh.vertices) for x, y in zip(a, b, strict=True))


def test_harbour_scene_loads_from_cache_without_rebuilding(monkeypatch):
    gmap = load_assets("st_thomas").map  # built (or loaded) once

    def rebuilt(*args, **kwargs):
        raise AssertionError("the cached scene was rebuilt")

    monkeypatch.setattr("uwloc.sim.scene.build_rocks", rebuilt)
    scene = load_scene(gmap)
    assert scene.model.ngeom > 500
    assert len(scene.rocks) == len(scene.sections)


def test_skipping_far_starts_never_changes_a_sweep():
    field = load_assets("train").field
    rng = np.random.default_rng(2)
    w, h = load_assets("train").map.size_m
    starts = rng.uniform([0, 0], [w, h], (3000, 2))
    starts = starts[~field.collides(starts)]
    disp = np.array([[10.0, 0.0], [10.0, 10.0], [10.0, -10.0], [0.0, -3.0]])
    first, k, _ = field.sweep_first_hits(starts, disp, field.radius)
    full = field.first_hit(field.probes(starts[:, None, :], disp[None], field.radius))
    assert k == full.max() or (full < k).all()
    assert np.array_equal(first, full)
    assert (first < k).any() and (first == k).any()


def test_compiled_lookups_agree_with_the_scalar_one_and_the_probe_rule():
    """The field's array lookup and sweeps (compiled) give the scalar lookup's values and the
    first hit of the explicit probe points, to the bit."""
    field = load_assets("chesapeake").field
    rng = np.random.default_rng(1)
    w, h = field.bounds
    points = rng.uniform([-20, -20], [w + 20, h + 20], (4000, 2))
    scalar = np.array([field.distance_at(x, y) for x, y in points.tolist()])
    assert np.array_equal(field.distance(points), scalar)
    near_rock = points[np.abs(scalar - field.radius) < 15.0][:300]
    disp = rng.normal(0.0, 6.0, (5, 2))
    first, k, clear = field.sweep_first_hits(near_rock, disp, field.radius)
    probes = field.probes(near_rock[:, None, :], disp[None], field.radius)
    hit = field.distance(probes) < field.radius
    expected = np.where(hit.any(-1), hit.argmax(-1), k)
    assert np.array_equal(first, expected) and not clear
    assert np.array_equal(field.first_hit(probes), expected)
    assert 0 < (first < k).mean() < 1  # both kinds of move are in the sample



def test_the_compiled_rasterisation_is_the_numpy_one_to_the_bit() -> None:
    """``CollisionField.from_polygons`` lowers the grid rock by rock in one compiled call;
    the field equals ``polygon_sdf`` and ``np.minimum`` over every grid point, signed zeros
    included, on overlapping random rocks and on a square whose corners and edges lie on grid
    points (distance exactly 0 there)."""
    from scipy.spatial import ConvexHull

    from uwloc.estimation.field import CollisionField

    rng = np.random.default_rng(4)
    polygons = [np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]])]
    for _ in range(30):
        pts = rng.uniform(0, 10, 2) + rng.normal(0, 0.8, (8, 2))
        polygons.append(pts[ConvexHull(pts).vertices])  # counter-clockwise
    width, height, res, radius, pad, cap = 10.0, 8.0, 0.25, 0.3, 1.0, 2.0
    built = CollisionField.from_polygons(polygons, (width, height), res, radius, pad, cap)
    xs = -pad + np.arange(built.sdf.shape[1]) * res
    ys = -pad + np.arange(built.sdf.shape[0]) * res
    gx, gy = np.meshgrid(xs, ys)
    sdf = np.minimum(np.minimum.reduce([gx, width - gx, gy, height - gy]) + radius, cap)
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    for poly in polygons:  # every grid point: beyond the field's box no distance is below cap
        np.minimum(sdf, polygon_sdf(points, poly).reshape(sdf.shape), out=sdf)
    assert (sdf == 0).any()
    assert built.sdf.tobytes() == sdf.astype(np.float32).tobytes()
