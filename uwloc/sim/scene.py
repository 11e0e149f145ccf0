"""The MuJoCo scene: static rock meshes, a seabed, and the vehicle as a free-joint body.

Built with the MjSpec API and cached on disk as a compiled binary model together with the rock
meshes, keyed by everything it derives from, so a harbour scene loads in a fraction of a second
after the first build. Besides the vehicle there are "sweep" bodies: rows of probe spheres of the
vehicle's radius, placed along a move so that one collision call checks the whole move. They
come in a few lengths (:func:`sweep_lengths`: a one-cell move, a diagonal one, and the longest,
``SWEEP_PROBES``) because MuJoCo's cost grows with the probes that sit near rock: a query uses
the shortest row that covers its move and leaves the others parked far above the scene.
"""

from __future__ import annotations

import io
import math
from dataclasses import asdict, dataclass
from functools import cached_property

import mujoco
import numpy as np
import trimesh
from numba import njit

from uwloc.atomic import atomic_path, atomic_write_bytes
from uwloc.bitgen import ArrayAddresses, array_address
from uwloc.cache import cache_dir, cache_key
from uwloc.errors import UwlocError
from uwloc.sim.maps import GridMap
from uwloc.sim.rocks import Rock, RockStyle, build_rocks, convex_section

ROCK_RGBA = (0.45, 0.40, 0.35, 1.0)
LAND_RGBA = (0.42, 0.50, 0.33, 1.0)
SEABED_RGBA = (0.76, 0.70, 0.50, 1.0)
HULL_RGBA = (0.95, 0.75, 0.10, 1.0)
SWEEP_PROBES = 24


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle: a collision sphere and the speeds that turn steps into simulated time."""

    radius: float = 1.5  # metres, the collision sphere that encloses the hull
    length: float = 3.0  # metres, visual hull only
    speed: float = 1.5  # m/s while cruising
    vertical_speed: float = 0.5  # m/s while surfacing and diving
    fix_time: float = 30.0  # seconds at the surface for a position fix

    def __post_init__(self) -> None:
        for name in ("radius", "length", "speed", "vertical_speed"):
            value = getattr(self, name)
            if not value > 0:
                raise UwlocError(f"VehicleConfig.{name} must be positive, got {value}")
        if self.fix_time < 0:
            raise UwlocError("VehicleConfig.fix_time must be >= 0")


class Scene:
    """A compiled MuJoCo model of one map plus the rock meshes it was built from."""

    def __init__(self, gmap: GridMap, model: mujoco.MjModel, rocks: list[Rock],
                 vehicle: VehicleConfig, style: RockStyle) -> None:
        self.map = gmap
        self.style = style
        self.model = model
        self.rocks = rocks
        self.vehicle = vehicle
        m = model
        self.vehicle_qpos = _qpos_address(m, "vehicle")
        self.hull_geom = m.geom("hull").id
        # the sweeps, shortest first: (probes, qpos address)
        self.sweeps = [(n, _qpos_address(m, f"sweep{n}")) for n in sweep_lengths(gmap, vehicle)]
        # probe index of every geom: k for probe k of any sweep, SWEEP_PROBES for the hull,
        # -1 otherwise
        self.geom_probe = np.full(m.ngeom, -1, dtype=np.int64)
        for n, _ in self.sweeps:
            self.geom_probe[[m.geom(f"probe{n}_{k}").id for k in range(n)]] = np.arange(n)
        self.geom_probe[self.hull_geom] = SWEEP_PROBES
        self.rock_geoms = np.array([m.geom(f"rock{i}").id for i in range(len(rocks))], dtype=int)

    @property
    def key(self) -> str:
        """Cache key of everything this scene derives from."""
        return scene_key(self.map, self.vehicle, self.style)

    @cached_property
    def reach(self) -> RockReach:
        """Where the vehicle's spheres may touch a rock or the seabed (shared by every world on
        this scene)."""
        return RockReach(self)

    @cached_property
    def sections(self) -> list[np.ndarray]:
        """Cross-sections of every rock at cruise depth: what the collision field is built from."""
        return [convex_section(r.mesh, self.map.cruise_depth) for r in self.rocks]


class RockReach(ArrayAddresses):
    """A conservative map of where a sphere of the vehicle's radius may touch the scene.

    MuJoCo collides a mesh through its convex hull, which lies inside the mesh's bounding box,
    so a sphere whose centre is farther than its radius from every rock's box touches no rock.
    The plane is cut into squares of a quarter cell; a square is marked when it meets a rock's
    box grown by the radius (and 1 mm for the solver's tolerance). A collision query whose
    sphere centres all lie in unmarked squares cannot produce a contact and is skipped
    (``tests/test_world.py`` runs MuJoCo on every skipped query: none touches). Nothing is
    skipped where the seabed could be touched at cruise depth.
    """

    kernel_ints: tuple[int, ...]  # the table's address, size and shape (move_worlds)

    def __init__(self, scene: Scene) -> None:
        gmap, r = scene.map, scene.vehicle.radius + 1e-3
        self.radius = scene.vehicle.radius  # metres between a move's probes
        self.res = gmap.cell_size / 4
        lo = np.array([r.mesh.bounds[0, :2] for r in scene.rocks]).reshape(-1, 2) - r
        hi = np.array([r.mesh.bounds[1, :2] for r in scene.rocks]).reshape(-1, 2) + r
        width, height = gmap.size_m
        self.origin = np.minimum(lo.min(axis=0, initial=0.0), [0.0, 0.0]) - self.res
        top = np.maximum(hi.max(axis=0, initial=0.0), [width, height]) + self.res
        nx, ny = np.ceil((top - self.origin) / self.res).astype(int)
        marked = np.zeros((ny, nx), dtype=np.int64)
        # the squares each grown box meets, floor to floor (a box edge on a square's edge
        # marks both squares)
        i0, j0 = np.floor((lo - self.origin) / self.res).astype(int).T[::-1]
        i1, j1 = np.floor((hi - self.origin) / self.res).astype(int).T[::-1]
        for a, b, c, d in zip(i0.tolist(), i1.tolist(), j0.tolist(), j1.tolist(), strict=True):
            marked[a : b + 1, c : d + 1] = 1
        self.shape = (ny, nx)
        self.seabed_reachable = gmap.cruise_depth - r <= gmap.seabed_depth
        # summed-area table, flat with a zero row and column in front: one lookup per corner
        table = np.zeros((ny + 1, nx + 1), dtype=np.int64)
        table[1:, 1:] = marked.cumsum(axis=0).cumsum(axis=1)
        self.table = table.ravel()
        self.table.flags.writeable = False  # shared by every world on this scene
        self._ox, self._oy = self.origin.tolist()
        self._inv = 1.0 / self.res
        # the leading arguments of _next_query, for compiled callers (World.move)
        self.kernel_args = (self.table, ny, nx, self._ox, self._oy, self._inv, self.radius)
        self._set_addresses()  # kernel_ints: the table by address, for move_worlds

    def _addresses(self) -> dict[str, tuple[int, ...]]:
        return {"kernel_ints": (*array_address(self.table, np.int64), *self.shape)}

    def next_query(self, sx: float, sy: float, dx: float, dy: float, ux: float, uy: float,
                   n_inner: int, chunk: int) -> int:
        """The first chunk of the move (dx, dy) from (sx, sy), from ``chunk`` on, that may touch
        (:func:`_next_query`), or -1 where none may: the world's queries to run, in one
        compiled call (the Python box test cost a move 7 us on a slow core)."""
        if self.seabed_reachable:
            return chunk
        return _next_query(self.table, *self.shape, self._ox, self._oy, self._inv, self.radius,
                           sx, sy, dx, dy, ux, uy, n_inner, chunk)


@njit(cache=True)
def _box_clear(table: np.ndarray, ny: int, nx: int, ox: float, oy: float, inv: float,
               xmin: float, ymin: float, xmax: float, ymax: float) -> bool:  # pragma: no cover
    """No marked square meets the box (the summed-area table's four corners)."""
    # int() truncates where floor rounds down, which differs below 0 only: clamped to 0
    j0 = min(max(int((xmin - ox) * inv), 0), nx - 1)
    j1 = min(max(int((xmax - ox) * inv), 0), nx - 1)
    i0 = min(max(int((ymin - oy) * inv), 0), ny - 1)
    i1 = min(max(int((ymax - oy) * inv), 0), ny - 1)
    w = nx + 1
    return (table[(i1 + 1) * w + j1 + 1] - table[i0 * w + j1 + 1] - table[(i1 + 1) * w + j0]
            + table[i0 * w + j0]) == 0


@njit(cache=True)
def _next_query(table: np.ndarray, ny: int, nx: int, ox: float, oy: float, inv: float,
                r: float, sx: float, sy: float, dx: float, dy: float, ux: float, uy: float,
                n_inner: int, chunk: int) -> int:  # pragma: no cover - compiled
    """The first chunk (a multiple of ``SWEEP_PROBES``, from ``chunk``) of the move's
    ``n_inner`` inner probes, ``r`` apart along the unit direction (ux, uy), whose spheres may
    touch a rock, or -1. A chunk's spheres: its probes (the box of the first and the last
    centre), and in the last chunk the hull at the move's end (a move without inner probes:
    the hull alone); the poses :meth:`World._collide` gives them, in the same floats."""
    while chunk < max(n_inner, 1):
        count = min(SWEEP_PROBES, n_inner - chunk)
        at = chunk * r
        px, py = sx + ux * at, sy + uy * at
        if count > 0:  # the box of the first and the last probe's centres ...
            ax, bx = px + ux * r, px + ux * (count * r)
            ay, by = py + uy * r, py + uy * (count * r)
            x0, x1 = (ax, bx) if ax <= bx else (bx, ax)
            y0, y1 = (ay, by) if ay <= by else (by, ay)
            if chunk + SWEEP_PROBES >= n_inner:  # ... and the hull's
                ex, ey = sx + dx, sy + dy
                x0, x1 = (ex if ex < x0 else x0), (ex if ex > x1 else x1)
                y0, y1 = (ey if ey < y0 else y0), (ey if ey > y1 else y1)
        else:
            x0 = x1 = sx + dx
            y0 = y1 = sy + dy
        if not _box_clear(table, ny, nx, ox, oy, inv, x0, y0, x1, y1):
            return chunk
        chunk += SWEEP_PROBES
    return -1


def load_scene(gmap: GridMap, vehicle: VehicleConfig | None = None,
               style: RockStyle | None = None) -> Scene:
    """The scene of ``gmap``, from the disk cache when it was built before."""
    vehicle = vehicle or VehicleConfig()
    style = style or RockStyle()
    key = scene_key(gmap, vehicle, style)
    root = cache_dir() / "scenes"
    mjb, meshes = root / f"{key}.mjb", root / f"{key}.rocks.npz"
    if mjb.exists() and meshes.exists():
        try:
            model = mujoco.MjModel.from_binary_path(str(mjb))
            rocks = _load_rocks(meshes)
            return Scene(gmap, model, rocks, vehicle, style)
        except Exception:  # a corrupt cache entry is rebuilt, never trusted
            pass
    rocks = build_rocks(gmap, style)
    model = build_spec(gmap, rocks, vehicle).compile()
    buf = io.BytesIO()
    np.savez(
        buf,
        kinds=np.array([r.kind for r in rocks]),
        cells=np.array([r.cells for r in rocks], dtype=np.int64).reshape(-1, 4),
        **{f"v{i}": r.mesh.vertices for i, r in enumerate(rocks)},
        **{f"f{i}": r.mesh.faces for i, r in enumerate(rocks)},
    )
    atomic_write_bytes(meshes, buf.getvalue())
    with atomic_path(mjb, suffix=".mjb") as tmp:
        mujoco.mj_saveModel(model, str(tmp), None)
    return Scene(gmap, model, rocks, vehicle, style)


def scene_key(gmap: GridMap, vehicle: VehicleConfig, style: RockStyle) -> str:
    return cache_key(
        kind="scene",
        grid=gmap.text,
        cell=gmap.cell_size,
        cruise=gmap.cruise_depth,
        seabed=gmap.seabed_depth,
        seed=gmap.rock_seed,
        style=asdict(style),
        radius=vehicle.radius,
        length=vehicle.length,
        probes=SWEEP_PROBES,
        sweeps=sweep_lengths(gmap, vehicle),
        mujoco=mujoco.__version__,
    )


def sweep_lengths(gmap: GridMap, vehicle: VehicleConfig) -> tuple[int, ...]:
    """Probes of the scene's sweeps: the inner probes of a one-cell move and of a diagonal one
    (the paper model's moves, drift included), and ``SWEEP_PROBES`` for the rest."""
    def inner(length: float) -> int:  # as World.move counts them
        return max(math.ceil(length / vehicle.radius) - 1, 1)

    cell = gmap.cell_size
    return tuple(sorted({min(inner(cell), SWEEP_PROBES), min(inner(math.sqrt(2) * cell),
                                                             SWEEP_PROBES), SWEEP_PROBES}))


def _qpos_address(model: mujoco.MjModel, body: str) -> int:
    return int(model.jnt_qposadr[model.body_jntadr[model.body(body).id]])


def build_spec(gmap: GridMap, rocks: list[Rock], vehicle: VehicleConfig) -> mujoco.MjSpec:
    """The scene as an MjSpec: rocks, seabed, vehicle and sweep probes."""
    spec = mujoco.MjSpec()
    spec.modelname = f"uwloc_{gmap.name}"
    spec.option.gravity = [0.0, 0.0, 0.0]  # kinematic vehicle: poses are set, not integrated
    world = spec.worldbody
    for i, rock in enumerate(rocks):
        mesh = spec.add_mesh()
        mesh.name = f"rockmesh{i}"
        mesh.uservert = rock.mesh.vertices.ravel().tolist()
        mesh.userface = rock.mesh.faces.ravel().tolist()
        geom = world.add_geom()
        geom.name = f"rock{i}"
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
        geom.rgba = ROCK_RGBA if rock.kind == "boulder" else LAND_RGBA
    width, height = gmap.size_m
    seabed = world.add_geom()
    seabed.name = "seabed"
    seabed.type = mujoco.mjtGeom.mjGEOM_BOX
    seabed.size = [width / 2, height / 2, 0.5]
    seabed.pos = [width / 2, height / 2, gmap.seabed_depth - 0.5]
    seabed.rgba = SEABED_RGBA

    body = world.add_body()
    body.name = "vehicle"
    body.pos = [0.0, 0.0, gmap.cruise_depth]
    body.add_freejoint()
    hull = body.add_geom()
    hull.name = "hull"
    hull.type = mujoco.mjtGeom.mjGEOM_SPHERE
    hull.size = [vehicle.radius, 0, 0]
    hull.rgba = (*HULL_RGBA[:3], 0.15)
    look = body.add_geom()
    look.name = "hull_visual"
    look.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    look.size = [vehicle.length / 8, vehicle.length / 2 - vehicle.length / 8, 0]
    look.quat = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # capsule axis along the body's x
    look.contype = 0
    look.conaffinity = 0
    look.rgba = HULL_RGBA

    moving = ["vehicle"]
    for n in sweep_lengths(gmap, vehicle):
        sweep = world.add_body()
        sweep.name = f"sweep{n}"
        sweep.pos = [0.0, 0.0, 1000.0]  # parked far above the scene when unused
        sweep.add_freejoint()
        for k in range(n):
            probe = sweep.add_geom()
            probe.name = f"probe{n}_{k}"
            probe.type = mujoco.mjtGeom.mjGEOM_SPHERE
            probe.size = [vehicle.radius, 0, 0]
            probe.pos = [(k + 1) * vehicle.radius, 0.0, 0.0]
            probe.rgba = (0.2, 0.6, 1.0, 0.0)
        moving.append(sweep.name)
    for i, a in enumerate(moving):  # the moving bodies touch rocks only, never each other
        for b in moving[i + 1 :]:
            exclude = spec.add_exclude()
            exclude.bodyname1, exclude.bodyname2 = a, b
    return spec


def _load_rocks(path) -> list[Rock]:
    with np.load(path) as data:
        kinds = data["kinds"]
        cells = data["cells"]
        return [
            Rock(
                trimesh.Trimesh(vertices=data[f"v{i}"], faces=data[f"f{i}"], process=False),
                str(kinds[i]),
                tuple(int(v) for v in cells[i]),  # type: ignore[arg-type]
            )
            for i in range(len(kinds))
        ]
