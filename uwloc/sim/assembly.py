"""Everything derived once from a map and shared by all its episodes.

The scene (rock meshes and the compiled MuJoCo model), the collision field built from the rocks'
cross-sections, and the route planner with its route cache. This is the env's wiring, the one
place in ``uwloc.sim`` besides the env that touches ``uwloc.estimation``. Assets are cached on
disk and in memory, so many envs on one map (evaluation, vector envs) build them once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uwloc.atomic import atomic_write_bytes
from uwloc.cache import Memo, cache_dir, cache_key
from uwloc.estimation.field import CollisionField
from uwloc.sim.maps import GridMap, load_map
from uwloc.sim.navigation import NavigatorConfig, RoutePlanner
from uwloc.sim.rocks import RockStyle
from uwloc.sim.scene import Scene, VehicleConfig, load_scene

FIELD_PAD_CELLS = 3.0
FIELD_CAP_CELLS = 2.0


@dataclass(frozen=True)
class GeometryConfig:
    """How finely the one geometry is sampled for the filter and the navigator."""

    field_resolution: float = 0.1  # collision field sample spacing, in cells
    rock_style: RockStyle = field(default_factory=RockStyle)
    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)


@dataclass
class MapAssets:
    map: GridMap
    scene: Scene
    field: CollisionField
    planner: RoutePlanner


def load_field(scene: Scene, resolution_cells: float) -> CollisionField:
    """The collision field of a scene, from the disk cache when built before."""
    gmap = scene.map
    key = cache_key(kind="field", scene=scene.key, res=resolution_cells,
                    pad=FIELD_PAD_CELLS, cap=FIELD_CAP_CELLS)
    path = cache_dir() / "fields" / f"{key}.npz"
    if path.exists():
        try:
            return CollisionField.load(path)
        except Exception:  # corrupt entry: rebuild
            pass
    cs = gmap.cell_size
    built = CollisionField.from_polygons(
        scene.sections, gmap.size_m, resolution_cells * cs, scene.vehicle.radius,
        pad=FIELD_PAD_CELLS * cs, cap=FIELD_CAP_CELLS * cs,
    )
    atomic_write_bytes(path, built.to_bytes())
    return built


def load_assets(map_ref: str | GridMap, vehicle: VehicleConfig | None = None,
                geometry: GeometryConfig | None = None) -> MapAssets:
    """Scene, field and route planner of a map (name, path or parsed map), memoised."""
    gmap = map_ref if isinstance(map_ref, GridMap) else load_map(map_ref)
    vehicle = vehicle or VehicleConfig()
    geometry = geometry or GeometryConfig()
    key = cache_key(grid=gmap.text, source=gmap.source, cell=gmap.cell_size,
                    depths=(gmap.cruise_depth, gmap.seabed_depth), seed=gmap.rock_seed,
                    vehicle=vehicle, geometry=geometry)
    return _MEMORY.get(key, lambda: _build_assets(gmap, vehicle, geometry))


def _build_assets(gmap: GridMap, vehicle: VehicleConfig, geometry: GeometryConfig) -> MapAssets:
    scene = load_scene(gmap, vehicle, geometry.rock_style)
    col = load_field(scene, geometry.field_resolution)
    centers = gmap.cell_centers(np.argwhere(np.ones(gmap.shape, dtype=bool)))
    clearance = col.distance(centers).reshape(gmap.shape)
    planner = RoutePlanner(gmap, clearance, geometry.navigator)
    return MapAssets(gmap, scene, col, planner)


_MEMORY: Memo[str, MapAssets] = Memo(8)
