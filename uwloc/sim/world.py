"""The world: the vehicle's true pose, noisy kinematic motion and surfacing, checked in MuJoCo.

The world knows the truth and never reads the belief. Its motion and fix noise are injected
objects (the env binds them from the world's noise configuration), so the same model classes
serve the truth and the filter's assumption without this module depending on the filter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar, Protocol

import mujoco
import numpy as np
from numba import carray, njit

from uwloc.bitgen import CompiledDraws, generator_address, int64_pointer, next_double
from uwloc.sim.kinematics import MovingKinematics
from uwloc.sim.pyfloat import MATCHES_PYTHON, hypot
from uwloc.sim.scene import SWEEP_PROBES, RockReach, Scene, _next_query


class MotionSampler(Protocol):
    """The world's motion noise. ``draw_constants`` (optional: a sampler without it, or with
    None, is drawn in Python) are :meth:`draw`'s constants for the compiled :func:`_draw`."""

    def draw(self, ux: float, uy: float, rng: np.random.Generator) -> tuple[float, float]: ...


class FixSampler(Protocol):
    def sample(self, position: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


@dataclass
class MoveResult:
    """What really happened during one MOVE (a record no one changes; not frozen: a frozen
    dataclass's ``__init__`` cost 1.2 us of every move, a tenth of the world's move)."""

    start: np.ndarray  # (2,) true position before
    end: np.ndarray  # (2,) true position after (the last free probe when the move collided)
    dx: float  # the executed (noisy) displacement, as floats (most moves never build the array)
    dy: float
    first_hit: int  # index of the first probe in contact (K when none)
    collided: bool  # touched a rock
    out_of_bounds: bool  # left the map
    duration: float  # simulated seconds
    n_probes: int  # K, the probes checked along the move
    spacing: float  # metres between probes

    @cached_property
    def displacement(self) -> np.ndarray:
        """(2,) the executed (noisy) displacement."""
        return np.array([self.dx, self.dy])

    @cached_property
    def probes(self) -> np.ndarray:
        """(K, 2) true positions checked along the move, the last is its end: every
        ``spacing`` metres and at the end (built when asked: most steps never do)."""
        return _probes(self.start, self.displacement, self.n_probes, self.spacing)


def _probes(start: np.ndarray, disp: np.ndarray, k: int, spacing: float) -> np.ndarray:
    length = math.hypot(*disp.tolist())
    steps = spacing * np.arange(1, k + 1, dtype=float)
    steps[-1] = length
    frac = steps / length if length > 0 else np.zeros(1)
    return start + frac[:, None] * disp


@dataclass(frozen=True)
class SurfaceResult:
    """One LOCALIZE: ascent, a noisy fix at the surface, descent."""

    fix: np.ndarray  # (2,) the measured position
    trajectory: np.ndarray  # (3, 3) cruise -> surface -> cruise, true xyz
    duration: float  # simulated seconds


class World(CompiledDraws):
    """Ground truth of one episode on a :class:`Scene`."""

    ADDRESSES: ClassVar[dict[str, str]] = {"_motion_generator": "_rng_motion"}

    def __init__(self, scene: Scene, motion: MotionSampler, fix: FixSampler) -> None:
        self.scene = scene
        self.motion = motion
        self.fix = fix
        self.spacing = scene.vehicle.radius
        self._size = scene.map.size_m
        self._speed = scene.vehicle.speed
        # where a collision query can find nothing and is skipped (None: query every move)
        self.reach: RockReach | None = scene.reach
        self.data = mujoco.MjData(scene.model)  # per world: scenes are shared between envs
        self._qpos = self.data.qpos  # a view, fetched once: each attribute access builds one
        # the vehicle's and the sweeps' poses alone (the rocks never move): mj_kinematics'
        # state for them, bit for bit, at a fraction of its cost on a large map
        self._kinematics = MovingKinematics(scene.model, self.data)
        # the qpos address of the shortest sweep with at least k probes, for k = 1..SWEEP_PROBES
        self._sweep_for = [next(adr for n, adr in scene.sweeps if n >= k)
                           for k in range(1, SWEEP_PROBES + 1)]
        self._sweep_out: int | None = None  # the sweep out of its park
        self._vehicle_q = scene.vehicle_qpos
        self.position = np.zeros(2)
        self.heading = 0.0
        self.time = 0.0
        self._rng_motion = np.random.default_rng(0)
        self._motion_generator = generator_address(self._rng_motion)
        self._compiled_draw = (MATCHES_PYTHON
                               and getattr(motion, "draw_constants", None) is not None)
        self._rng_fix = np.random.default_rng(0)

    @property
    def move_floats(self) -> tuple[float, ...]:
        """This world's floats for :func:`_free_moves`: its reach table's origin,
        1 / resolution and radius, the probe spacing, the map's size and the speed."""
        reach = self.reach
        assert reach is not None
        return (*reach.kernel_args[3:], self.spacing, *self._size, self._speed)

    @property
    def compiled_moves(self) -> bool:
        """Can :func:`move_worlds` draw and place this world's free moves in compiled code?
        Where a collision query may be needed anywhere (no reach map, or one that reaches the
        seabed), where the compiled ``hypot`` is not this Python's, or for noise drawn in
        Python (Gaussian), :meth:`move` does each move."""
        reach = self.reach
        return reach is not None and not reach.seabed_reachable and self._compiled_draw

    @property
    def depth(self) -> float:
        return self.scene.map.cruise_depth

    @property
    def pose(self) -> np.ndarray:
        """True pose (x, y, z, yaw)."""
        x, y = self.position.tolist()
        return np.array([x, y, self.scene.map.cruise_depth, self.heading])

    def reset(self, position: np.ndarray, heading: float, rng_motion: np.random.Generator,
              rng_fix: np.random.Generator) -> None:
        self.position = np.asarray(position, dtype=float)[:2].copy()
        self.heading = float(heading)
        self.time = 0.0
        self._rng_motion = rng_motion
        self._motion_generator = generator_address(rng_motion)  # its draws, compiled
        self._rng_fix = rng_fix
        self._place_vehicle(self.position, self.heading)

    def move(self, u: np.ndarray) -> MoveResult:
        """Execute command ``u`` ((2,) array) with the world's motion noise; contacts come from
        MuJoCo."""
        start = self.position
        cx, cy = u.tolist()
        dx, dy = self.motion.draw(cx, cy, self._rng_motion)
        sx, sy = start.tolist()
        reach = self.reach
        if reach is not None and not reach.seabed_reachable and MATCHES_PYTHON:
            # most moves: no rock within reach, inside the map; one compiled call says so
            # and places the end as the steps below would (its hypot is this Python's)
            w, h = self._size
            length, heading, k, chunk, inside, ex, ey, duration = _free_move(
                *reach.kernel_args, self.spacing, w, h, self._speed, sx, sy, dx, dy)
            if length > 0:
                self.heading = heading
            if chunk < 0 and inside:
                self.position = end = np.array([ex, ey])
                self.time += duration
                return MoveResult(start, end, dx, dy, k, False, False, duration, k,
                                  self.spacing)
        else:
            length = math.hypot(dx, dy)
            if length > 0:
                self.heading = math.atan2(dy, dx)
        return self._move_near_rocks(start, sx, sy, dx, dy, length)

    def _move_near_rocks(self, start: np.ndarray, sx: float, sy: float, dx: float, dy: float,
                         length: float) -> MoveResult:
        """The rest of :meth:`move` (the heading set) for a move that may touch a rock or
        leave the map: MuJoCo's queries along it, and its end at the last free probe."""
        k = max(math.ceil(length / self.spacing) - 1, 0) + 1  # probes: inner ones, the end
        first = self._first_contact(sx, sy, dx, dy, length, k - 1)
        # the map is a rectangle, so a straight move leaves it only if its end point does
        first_out = k
        w, h = self._size
        if not (0.0 <= sx + dx <= w and 0.0 <= sy + dy <= h):  # GridMap.in_bounds
            first_out = int(np.argmin(self.scene.map.in_bounds(
                _probes(start, np.array([dx, dy]), k, self.spacing))))
        first_hit = min(first, first_out)
        # the end: probe first_hit - 1 (the last free one) as _probes places it, in floats
        if first_hit == 0 or length == 0:
            ex, ey = sx, sy
        else:
            f = 1.0 if first_hit == k else self.spacing * first_hit / length
            ex, ey = sx + f * dx, sy + f * dy
        # one array for the new position and the record's end: both are replaced, never
        # written (MuJoCo's qpos keeps the last query's poses)
        self.position = end = np.array([ex, ey])
        duration = math.hypot(ex - sx, ey - sy) / self._speed
        self.time += duration
        # by position (keywords cost 0.3 us a move): start, end, dx, dy, first_hit, collided,
        # out_of_bounds, duration, n_probes, spacing
        return MoveResult(start, end, dx, dy, first_hit, first < k and first <= first_out,
                          first_out < k and first_out < first, duration, k, self.spacing)

    def surface(self) -> SurfaceResult:
        """Ascend to z = 0, take a fix with the world's fix noise, dive back to cruise depth."""
        v = self.scene.vehicle
        x, y = self.position
        trajectory = np.array([[x, y, self.depth], [x, y, 0.0], [x, y, self.depth]])
        fix = self.fix.sample(self.position, self._rng_fix)
        duration = 2 * abs(self.depth) / v.vertical_speed + v.fix_time
        self.time += duration
        return SurfaceResult(fix=np.asarray(fix, dtype=float), trajectory=trajectory,
                             duration=duration)

    def first_contact(self, start: np.ndarray, disp: np.ndarray, steps: np.ndarray) -> int:
        """Index of the first probe (at ``steps`` metres along ``disp``) touching rock, MuJoCo.

        Inner probes ride on a sweep body, the end point on the vehicle's hull, so a move of
        up to ``SWEEP_PROBES`` inner probes costs one collision call.
        """
        (sx, sy), (dx, dy) = start.tolist(), disp.tolist()
        return self._first_contact(sx, sy, dx, dy, float(steps[-1]), len(steps) - 1)

    def _first_contact(self, sx: float, sy: float, dx: float, dy: float, length: float,
                       n_inner: int) -> int:
        """:meth:`first_contact` of the move (dx, dy) from (sx, sy) with ``n_inner`` probes
        before its end. A query whose spheres are all out of reach of every rock
        (:class:`~uwloc.sim.scene.RockReach`) is not run: MuJoCo would find no contact. Poses
        are set in plain Python floats (a handful of numpy scalar calls per query would cost
        more than MuJoCo's collision pass on a small map)."""
        ux, uy = (dx / length, dy / length) if length > 0 else (1.0, 0.0)
        quat: tuple[float, float] | None = None  # the yaw about z, once a query runs
        r, reach = self.spacing, self.reach
        chunk = 0
        while chunk < max(n_inner, 1):
            if reach is not None:  # skip the chunks with no rock within reach of a sphere
                chunk = reach.next_query(sx, sy, dx, dy, ux, uy, n_inner, chunk)
                if chunk < 0:
                    break
            count = min(SWEEP_PROBES, n_inner - chunk)
            at = chunk * r
            ox, oy = sx + ux * at, sy + uy * at
            end = (sx + dx, sy + dy) if chunk + SWEEP_PROBES >= n_inner else None
            if quat is None:
                half = math.atan2(uy, ux) / 2
                quat = (math.cos(half), math.sin(half))
            hits = self._collide(ox, oy, *quat, count, end)
            if hits is not None:
                k, is_end = hits
                return n_inner if is_end else chunk + k
            chunk += SWEEP_PROBES
        return n_inner + 1

    def hull_in_contact(self, position: np.ndarray) -> bool:
        """Does the hull sphere at ``position`` (cruise depth) touch a rock? For tests."""
        self._park_sweep()
        self._place_vehicle(np.asarray(position, dtype=float), 0.0)
        m, d = self.scene.model, self.data
        self._kinematics.update()
        mujoco.mj_collision(m, d)
        hit = bool((self.scene.geom_probe[d.contact.geom[: d.ncon]] == SWEEP_PROBES).any())
        self._place_vehicle(self.position, self.heading)
        return hit

    # ------------------------------------------------------------------ internals
    def _collide(self, ox: float, oy: float, qw: float, qz: float, count: int,
                 end: tuple[float, float] | None) -> tuple[int, bool] | None:
        """One collision query: ``count`` probes from (ox, oy) along the yaw of the quaternion
        (qw, 0, 0, qz), on the shortest sweep that has them (the others parked), and the hull
        at ``end`` (parked far above when None). The sweep stays out until a query takes
        another one (every query sets the vehicle and the sweep it uses)."""
        m, d, sc, qpos = self.scene.model, self.data, self.scene, self._qpos
        v, z = self._vehicle_q, self.depth
        q = self._sweep_for[count - 1] if count > 0 else None
        if self._sweep_out is not None and self._sweep_out != q:
            self._park_sweep()
        if q is not None:
            qpos[q : q + 7] = (ox, oy, z, qw, 0.0, 0.0, qz)
            self._sweep_out = q
        if end is not None:
            qpos[v : v + 7] = (end[0], end[1], z, qw, 0.0, 0.0, qz)
        else:
            qpos[v : v + 7] = (ox, oy, 1000.0 + 10.0, qw, 0.0, 0.0, qz)
        self._kinematics.update()
        mujoco.mj_collision(m, d)
        ncon = d.ncon
        if ncon == 0:
            return None
        idx = sc.geom_probe[d.contact.geom[:ncon]].max(axis=1)  # the non-rock side
        idx = idx[(idx >= 0) & ((idx < count) | (idx == SWEEP_PROBES))]
        if len(idx) == 0:
            return None
        k = int(idx.min())
        return (k, k == SWEEP_PROBES)

    def _place_vehicle(self, xy: np.ndarray, yaw: float, parked: bool = False) -> None:
        z = 1000.0 + 10.0 if parked else self.depth
        v = self._vehicle_q
        self._qpos[v : v + 7] = (xy[0], xy[1], z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def _park_sweep(self) -> None:
        q = self._sweep_out
        if q is not None:
            self._qpos[q : q + 3] = (0.0, 0.0, 1000.0)
            self._sweep_out = None


@njit(cache=True)
def _free_move(table: np.ndarray, ny: int, nx: int, ox: float, oy: float, inv: float,
               radius: float, spacing: float, w: float, h: float, speed: float, sx: float,
               sy: float, dx: float, dy: float,
               ) -> tuple[float, float, int, int, bool, float, float, float]:  # pragma: no cover
    """:meth:`World.move`'s floats for the move (dx, dy) from (sx, sy), in one compiled call:
    its length and heading (Python's ``math.hypot``, :func:`~uwloc.sim.pyfloat.hypot`, and
    ``atan2``), its probe count, the first chunk whose spheres may touch a rock
    (:func:`~uwloc.sim.scene._next_query` from the start; -1: none), whether it ends inside
    the map, and, for a free move inside it, its end and duration, as the move's Python
    steps compute them."""
    length = hypot(dx, dy)
    heading = math.atan2(dy, dx) if length > 0 else 0.0
    k = max(math.ceil(length / spacing) - 1, 0) + 1
    ux, uy = (dx / length, dy / length) if length > 0 else (1.0, 0.0)
    chunk = _next_query(table, ny, nx, ox, oy, inv, radius, sx, sy, dx, dy, ux, uy, k - 1, 0)
    inside = 0.0 <= sx + dx <= w and 0.0 <= sy + dy <= h
    if length == 0:
        ex, ey = sx, sy
    else:
        ex, ey = sx + 1.0 * dx, sy + 1.0 * dy
    return length, heading, k, chunk, inside, ex, ey, hypot(ex - sx, ey - sy) / speed


def move_worlds(worlds: Sequence[World], commands: Sequence[np.ndarray]) -> list[MoveResult]:
    """:meth:`World.move` of each world with its command (the vector env's moves). The draws
    and free moves of the worlds whose moves compile (:attr:`World.compiled_moves`), on any
    scenes, run in one compiled call (:func:`_free_moves`): the same
    draws from each world's generator and the same floats as :meth:`World.move` (tested), for
    a fraction of a Python call per world. Moves near a rock or off the map, and the other
    worlds, take :meth:`World.move`'s Python steps."""
    out: list[MoveResult | None] = [None] * len(worlds)
    group: list[int] = []
    for i, world in enumerate(worlds):
        if world.compiled_moves:
            group.append(i)
        else:
            out[i] = world.move(commands[i])
    if group:
        ws = [worlds[i] for i in group]
        floats, ends, ints = _free_moves(
            np.array([world._motion_generator for world in ws], dtype=np.intp),
            np.array([world.motion.draw_constants for world in ws]),
            np.array([commands[i] for i in group], dtype=float).reshape(len(ws), 2),
            np.array([world.position for world in ws]),
            np.array([world.reach.kernel_ints for world in ws],  # type: ignore[union-attr]
                     dtype=np.int64),
            np.array([world.move_floats for world in ws]))
        for i, world, end, (dx, dy, length, heading, duration), (k, chunk, inside) in zip(
                group, ws, ends, floats.tolist(), ints.tolist(), strict=True):
            start = world.position
            if length > 0:
                world.heading = heading
            if chunk < 0 and inside:  # a row of one fresh array: replaced, never written
                world.position = end
                world.time += duration
                out[i] = MoveResult(start, end, dx, dy, k, False, False, duration, k,
                                    world.spacing)
            else:
                sx, sy = start.tolist()
                out[i] = world._move_near_rocks(start, sx, sy, dx, dy, length)
    return out  # type: ignore[return-value]


@njit(cache=True)
def _draw(generator: int, c: np.ndarray, ux: float, uy: float,
          ) -> tuple[float, float]:  # pragma: no cover - compiled
    """``MotionModel.draw`` of the command (ux, uy) from the generator at ``generator``
    (:func:`uwloc.bitgen.generator_address`), with its ``draw_constants`` ``c``: the same
    IEEE operations in the same order, one uniform for the paper's noise, none without."""
    length = hypot(ux, uy)
    scale = length / c[3] if c[3] > 0 else 0.0
    bx = ux + c[1] * scale
    by = uy + c[2] * scale
    if c[0] == 0.0 or length == 0.0:  # one outcome: nothing drawn
        return bx, by
    r = next_double(generator) * c[5]
    if r < c[6]:
        return bx, by
    lateral = c[4] * scale
    lx = lateral * (-uy / length)
    ly = lateral * (ux / length)
    if r < c[7]:
        return bx + lx, by + ly
    return bx - lx, by - ly


@njit(cache=True)
def _free_moves(generators: np.ndarray, draws: np.ndarray, commands: np.ndarray,
                starts: np.ndarray, reach_ints: np.ndarray, move_floats: np.ndarray,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """:func:`_draw` then :func:`_free_move` for each world (E,), each on its own scene (row
    e of ``reach_ints``, ``RockReach.kernel_ints``: its reach table's address, size and
    shape; of ``move_floats``, ``World.move_floats``: the table's origin, 1 / resolution and
    radius, the probe spacing, the map's size and the speed): its draw (``dx``, ``dy``),
    length, heading and duration (E, 5), its end (E, 2; a free move's, inside the map) and
    its probe count, first chunk within reach of a rock (-1: none) and whether it ends
    inside the map (E, 3)."""
    n = generators.shape[0]
    floats = np.empty((n, 5))
    ends = np.empty((n, 2))
    ints = np.empty((n, 3), dtype=np.int64)
    for e in range(n):
        dx, dy = _draw(generators[e], draws[e], commands[e, 0], commands[e, 1])
        table = carray(int64_pointer(reach_ints[e, 0]), (reach_ints[e, 1],))
        f = move_floats[e]
        length, heading, k, chunk, inside, ex, ey, duration = _free_move(
            table, reach_ints[e, 2], reach_ints[e, 3], f[0], f[1], f[2], f[3], f[4], f[5],
            f[6], f[7], starts[e, 0], starts[e, 1], dx, dy)
        floats[e, 0] = dx
        floats[e, 1] = dy
        floats[e, 2] = length
        floats[e, 3] = heading
        floats[e, 4] = duration
        ends[e, 0] = ex
        ends[e, 1] = ey
        ints[e, 0] = k
        ints[e, 1] = chunk
        ints[e, 2] = 1 if inside else 0
    return floats, ends, ints
