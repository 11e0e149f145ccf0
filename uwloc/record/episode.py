"""One episode as one Rerun ``.rrd`` file: the scene once, then everything per step.

The episode runs through :func:`uwloc.planners.episode.run_episode` with an :class:`EpisodeTrace`
on its hooks; the trace is written afterwards on a ``RecordingStream`` of its own (so several
files can be written at once, and nothing touches Rerun's global recording). Every entity
becomes one chunk of columns (all its steps at once) and all chunks go out in one
``send_chunks`` call; the map's static chunks are converted once per map. Logging row by row,
or one ``send_columns`` call per entity, costs several times more, and recording must stay
within 2x of an unrecorded episode. Entity paths: :mod:`uwloc.record.entities`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from rerun import ComponentColumn
from rerun.chunk import Chunk

from uwloc.atomic import atomic_path
from uwloc.cache import Memo
from uwloc.planners.base import Planner
from uwloc.planners.episode import EpisodeResult, run_episode
from uwloc.record import columns as C
from uwloc.record import entities as E
from uwloc.record import streams, style
from uwloc.record.blueprint import episode_blueprint
from uwloc.record.files import output_path
from uwloc.record.geometry import (
    circle,
    covariance_ellipses,
    hull_mesh,
    quad,
    rgba8,
    rock_mesh,
    weighted_covariance,
)
from uwloc.record.trace import EpisodeTrace
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.scene import SEABED_RGBA

PARTICLE_RADIUS = 0.5  # metres
LINE_RADIUS = 0.25
MARKER_RADIUS = 1.5


def record_episode(env: LocalizeEnv, planner: Planner, seed: int, path: str | Path,
                   trace: EpisodeTrace | None = None) -> EpisodeResult:
    """Run one episode and write it to ``path`` (``.rrd``) with its own recording id.

    The file is written even if the episode raises, up to the step that failed, so a crash can
    be replayed. Pass ``trace`` to keep the per-step data (for a figure of the same episode).
    """
    out = output_path(path, ".rrd", "recording")
    trace = trace if trace is not None else EpisodeTrace(planner)
    trace.planner = planner
    try:
        with env.full_info():  # the trace reads particles, path and sweeps from info
            result = run_episode(env, planner, seed, **trace.hooks())
    finally:
        if trace.n:
            name = f"{planner.name} on {env.map.name}, seed {seed}"
            write_episode(trace, env, out, name=name, properties={
                "planner": planner.name, "map": env.map.name, "seed": int(seed)})
    return result


def write_episode(trace: EpisodeTrace, env: LocalizeEnv, path: str | Path, name: str = "",
                  properties: dict[str, Any] | None = None) -> None:
    """Write a finished (or interrupted) trace of an episode on ``env`` to an ``.rrd`` file.

    Written to a temporary name and renamed, so ``path`` is always a complete recording.
    """
    with atomic_path(path, suffix=".rrd") as tmp:
        rec = streams.open_file(E.EPISODE_APP, tmp,
                                episode_blueprint(env.map.size_m, env.map.seabed_depth))
        try:
            if name:
                rec.send_recording_name(name)
            rec.send_property("episode", rr.AnyValues(
                **(properties or {}), outcome=trace.outcome, steps=trace.n - 1,
                localizations=len(trace.fixes)))
            chunks = _static_chunks(env, trace)
            _step_chunks(chunks, env, trace)
            rec.send_chunks(chunks)
        finally:
            streams.close(rec)
            del rec
            streams.sweep()


# ---------------------------------------------------------------------- static
def _static_chunks(env: LocalizeEnv, trace: EpisodeTrace) -> list[Chunk]:
    """The map (converted once per map), then this episode's start, goal and initial path."""
    z = env.map.cruise_depth
    look = _episode_styles()
    ring = circle(trace.goal, env.goal.radius, z)
    path = _at(trace.initial_path, z)
    episode = [
        (E.START, [*look[E.START], *C.POINTS([1], positions=[[*trace.start, z]])]),
        (E.GOAL, [*look[E.GOAL], *C.STRIPS([1], strips=(ring, [len(ring)]))]),
        (E.INITIAL_PATH, [*look[E.INITIAL_PATH], *C.STRIPS([1], strips=(path, [len(path)]))]),
    ]
    return [Chunk.from_columns(p, [], columns) for p, columns in [*_map_static(env), *episode]]


@lru_cache(maxsize=1)
def _episode_styles() -> dict[str, list[ComponentColumn]]:
    """Colours, radii and labels of the per-episode static entities."""
    return {
        E.START: _static_columns(rr.Points3D.from_fields(
            colors=style.START, radii=MARKER_RADIUS, labels="start")),
        E.GOAL: _static_columns(rr.LineStrips3D.from_fields(
            colors=style.GOAL, radii=LINE_RADIUS, labels="goal")),
        E.INITIAL_PATH: _static_columns(rr.LineStrips3D.from_fields(
            colors=style.INITIAL_PATH, radii=0.5 * LINE_RADIUS)),
    }


def _static_columns(archetype: Any) -> list[ComponentColumn]:
    """An archetype as one static row: each component batch becomes a one-row column."""
    return [b.partition([len(b.as_arrow_array())]) for b in archetype.as_component_batches()]


def _map_static(env: LocalizeEnv) -> list[tuple[str, list[ComponentColumn]]]:
    """Everything static that depends only on the map and vehicle, converted to Arrow once.

    Re-converting the rock mesh for every file would cost more than a short episode.
    """
    key = f"{env.assets.scene.key}:{env.config.vehicle}"
    return _MAP_STATIC.get(key, lambda: _convert_map_static(env))


def _convert_map_static(env: LocalizeEnv) -> list[tuple[str, list[ComponentColumn]]]:
    gmap, vehicle = env.map, env.config.vehicle
    width, height = gmap.size_m
    rocks, hull = rock_mesh(env.assets.scene), hull_mesh(vehicle)
    seabed, surface = quad(width, height, gmap.seabed_depth), quad(width, height, 0.0)
    up = [0.0, 0.0, 1.0]
    items: list[tuple[str, Any]] = [
        (E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP),
        (E.ROCKS, rr.Mesh3D(vertex_positions=rocks.vertices, triangle_indices=rocks.triangles,
                            vertex_normals=rocks.normals, vertex_colors=rocks.colors)),
        (E.SEABED, rr.Mesh3D(vertex_positions=seabed[0], triangle_indices=seabed[1],
                             vertex_normals=up, albedo_factor=rgba8(SEABED_RGBA))),
        (E.SEA_SURFACE, rr.Mesh3D(vertex_positions=surface[0], triangle_indices=surface[1],
                                  vertex_normals=up, albedo_factor=style.SEA_SURFACE)),
        (E.BOUNDS, rr.Boxes3D(mins=[0.0, 0.0, gmap.seabed_depth],
                              sizes=[width, height, -gmap.seabed_depth],
                              colors=style.INITIAL_PATH, radii=0.2)),
        (E.HULL, rr.Mesh3D(vertex_positions=hull.vertices, triangle_indices=hull.triangles,
                           vertex_normals=hull.normals, vertex_colors=hull.colors)),
        (E.COLLISION_SPHERE, rr.Ellipsoids3D(radii=[vehicle.radius], colors=(*style.START, 90),
                                             fill_mode="MajorWireframe", line_radii=0.03)),
        # the style of the per-step entities, so their columns carry geometry only
        (E.PARTICLES, rr.AnnotationContext(_particle_classes())),
        (E.PARTICLES, rr.Points3D.from_fields(radii=PARTICLE_RADIUS)),
        (E.BELIEF_MEAN, rr.Points3D.from_fields(colors=style.ESTIMATE, radii=MARKER_RADIUS)),
        (E.FIXES, rr.Points3D.from_fields(colors=style.FIX, radii=MARKER_RADIUS)),
    ]
    for path, color, radius in (
        (E.TRUE_TRAJECTORY, style.TRUE_PATH, LINE_RADIUS),
        (E.ESTIMATED_TRAJECTORY, style.ESTIMATE, LINE_RADIUS),
        (E.PLANNED_PATH, style.PLANNED_PATH, 0.6 * LINE_RADIUS),
        (E.BELIEF_ELLIPSE, style.COVARIANCE, 0.6 * LINE_RADIUS),
        (E.SWEEP, style.SWEEP, LINE_RADIUS),
        (E.SURFACING, style.SURFACING, LINE_RADIUS),
    ):
        items.append((path, rr.LineStrips3D.from_fields(colors=color, radii=radius)))
    return [(path, _static_columns(archetype)) for path, archetype in items]


# ---------------------------------------------------------------------- per step
@dataclass(frozen=True)
class _Rows:
    """The step and sim_time of every recorded state, as Rerun index columns."""

    steps: np.ndarray
    times: np.ndarray

    def index(self, keep: np.ndarray | None = None) -> list[rr.TimeColumn]:
        """Index columns of all rows, or of the rows where ``keep`` is true."""
        steps, times = (self.steps, self.times) if keep is None else (self.steps[keep],
                                                                     self.times[keep])
        return [rr.TimeColumn(E.STEP, sequence=steps), rr.TimeColumn(E.SIM_TIME, duration=times)]


def _step_chunks(chunks: list[Chunk], env: LocalizeEnv, trace: EpisodeTrace) -> None:
    """One chunk per per-step entity, each holding all the episode's steps."""
    z = env.map.cruise_depth
    rows = _Rows(np.asarray(trace.steps, dtype=np.int64), np.asarray(trace.sim_time, dtype=float))
    every = rows.index()
    poses, means = trace.poses, trace.means
    n = trace.n

    yaw = poses[:, 3]
    quats = np.c_[np.zeros((n, 2)), np.sin(yaw / 2), np.cos(yaw / 2)]  # (x, y, z, w)
    _temporal(chunks, E.VEHICLE, every, C.TRANSFORMS(translation=poses[:, :3], quaternion=quats))
    mean3 = _at(means, z)
    _temporal(chunks, E.BELIEF_MEAN, every, C.POINTS(positions=mean3))
    prefix, grown = _prefixes(n), np.arange(1, n + 1)  # row t holds states 0..t
    for path, points in ((E.TRUE_TRAJECTORY, poses[:, :3]), (E.ESTIMATED_TRAJECTORY, mean3)):
        _temporal(chunks, path, every, C.STRIPS(strips=(points[prefix], grown)))
    # the path the navigator follows now, from where the robot believes it is
    planned = [part for m, p in zip(means, trace.paths, strict=True) for part in (m[None], p)]
    _temporal(chunks, E.PLANNED_PATH, every, C.STRIPS(
        strips=(_at(np.concatenate(planned), z), [len(p) + 1 for p in trace.paths])))
    _add_sometimes(chunks, E.SWEEP, every, rows.steps, trace.sweeps, z)
    _add_sometimes(chunks, E.SURFACING, every, rows.steps, trace.surfacings)
    _add_fixes(chunks, every, rows.steps, trace)
    if trace.keep_particles:
        _add_particles(chunks, every, trace, z)
    _add_scalars(chunks, rows, every, trace)
    _add_outcome(chunks, rows, trace)
    _add_log(chunks, rows, trace)


def _add_sometimes(chunks: list[Chunk], path: str, every: list[rr.TimeColumn],
                   steps: np.ndarray, strips: dict[int, np.ndarray], z: float | None = None
                   ) -> None:
    """One strip on the steps that have one, none on the others (so it disappears).

    Strips are (k, 3) points, or (k, 2) lifted to ``z``."""
    rows = [strips[int(t)] for t in steps if int(t) in strips]
    points = np.concatenate(rows) if rows else np.zeros((0, 3))
    if z is not None:
        points = _at(points, z)
    per_row = [1 if int(t) in strips else 0 for t in steps]
    _temporal(chunks, path, every, C.STRIPS(per_row, strips=(points, [len(r) for r in rows])))


def _add_fixes(chunks: list[Chunk], every: list[rr.TimeColumn], steps: np.ndarray,
               trace: EpisodeTrace) -> None:
    """Every fix so far, as markers on the sea surface."""
    fixes = trace.fix_positions
    counts = np.searchsorted(trace.fix_steps, steps, side="right")
    positions = np.concatenate([fixes[:k] for k in counts])
    _temporal(chunks, E.FIXES, every, C.POINTS(counts, positions=_at(positions, 0.0)))


def _add_particles(chunks: list[Chunk], every: list[rr.TimeColumn], trace: EpisodeTrace,
                   z: float) -> None:
    """The cloud as weight classes (bright = likely; collided ones magenta, labelled by the
    annotation context), and its 2-sigma covariance ellipse."""
    lengths = np.array([len(p) for p in trace.particles])
    points = np.concatenate(trace.particles)
    weights = np.concatenate(trace.weights)
    classes = style.weight_classes(weights, lengths)
    classes[np.concatenate(trace.collided)] = style.COLLIDED_CLASS
    _temporal(chunks, E.PARTICLES, every,
              C.POINTS(lengths, positions=_at(points, z), class_ids=classes))
    # the filter's N is fixed: one batched computation over every step
    means, covs = weighted_covariance(points.reshape(len(lengths), -1, 2),
                                      weights.reshape(len(lengths), -1))
    rings = covariance_ellipses(means, covs, z)
    _temporal(chunks, E.BELIEF_ELLIPSE, every, C.STRIPS(
        strips=(rings.reshape(-1, 3), np.full(len(rings), rings.shape[1]))))


def _add_scalars(chunks: list[Chunk], rows: _Rows, every: list[rr.TimeColumn],
                 trace: EpisodeTrace) -> None:
    """Every step: p_hat, d_hat, localizations, error; after an action: reward, return;
    and lambda where the planner has one."""
    values = {k: trace.series(k) for k in ("p_hat", "d_hat", "localizations")}
    values["position_error"] = trace.position_error
    for key, series in values.items():
        _temporal(chunks, E.SCALARS[key], every, C.SCALARS(scalars=series))
    reward = trace.series("reward")
    lam = trace.series("lambda")
    for key, series, keep in (("reward", reward, np.isfinite(reward)),
                              ("return", np.nancumsum(reward), np.isfinite(reward)),
                              ("lambda", lam, np.isfinite(lam))):
        if keep.any():
            _temporal(chunks, E.SCALARS[key], rows.index(keep), C.SCALARS(scalars=series[keep]))


def _add_outcome(chunks: list[Chunk], rows: _Rows, trace: EpisodeTrace) -> None:
    """A labelled marker where the episode ended (success green, failure magenta)."""
    outcome = trace.outcome
    if outcome == "running":
        return
    color = style.GOAL if outcome == "success" else style.COLLIDED
    chunks.append(Chunk.from_columns(E.OUTCOME, [], _outcome_style(color)))
    last = np.arange(trace.n) == trace.n - 1
    _temporal(chunks, E.OUTCOME, rows.index(last),
              C.POINTS(positions=trace.poses[-1:, :3], labels=[outcome]))


@lru_cache(maxsize=2)
def _outcome_style(color: tuple[int, int, int]) -> list[ComponentColumn]:
    return _static_columns(rr.Points3D.from_fields(colors=color, radii=2 * MARKER_RADIUS))


def _add_log(chunks: list[Chunk], rows: _Rows, trace: EpisodeTrace) -> None:
    """A line at the start, at each surfacing, and at the end of the episode."""
    row_of = {int(t): i for i, t in enumerate(trace.steps)}
    poses, means, p_hat = trace.poses, trace.means, trace.series("p_hat")
    lines: list[tuple[int, str, str]] = [(0, rr.TextLogLevel.INFO, (
        f"start at {_xy(trace.start)}, goal {_xy(trace.goal)}, initial path "
        f"{len(trace.initial_path) - 1} waypoints"))]
    for k, t in enumerate(trace.fix_steps.tolist(), start=1):
        i = row_of[t]
        fix, true = trace.fixes[t], poses[i, :2]
        lines.append((i, rr.TextLogLevel.INFO, (
            f"surfaced #{k}: fix {_xy(fix)}, belief was "
            f"{_dist(means[i - 1], poses[i - 1, :2])} off, fix error {_dist(fix, true)}, "
            f"p_hat was {p_hat[i - 1]:.3f}")))
    outcome = trace.outcome
    if outcome != "running":
        level = rr.TextLogLevel.INFO if outcome == "success" else rr.TextLogLevel.WARN
        lines.append((trace.n - 1, level, f"{outcome} after {trace.steps[-1]} steps and "
                      f"{len(trace.fixes)} localizations"))
    keep = np.array([i for i, _, _ in lines])
    _temporal(chunks, E.LOG, _Rows(rows.steps[keep], rows.times[keep]).index(),
              C.TEXT_LOG(text=[s for _, _, s in lines], level=[lv for _, lv, _ in lines]))


# ---------------------------------------------------------------------- helpers
def _particle_classes() -> list[rr.AnnotationInfo]:
    """Colour and hover label of every particle class."""
    ramp = style.weight_ramp()
    levels = style.WEIGHT_LEVELS - 1
    infos = [rr.AnnotationInfo(id=k, label=f"weight {k / levels:.2f} of the heaviest",
                               color=tuple(int(c) for c in ramp[k])) for k in range(levels + 1)]
    infos.append(rr.AnnotationInfo(id=style.COLLIDED_CLASS, label="collided",
                                   color=style.COLLIDED))
    return infos


def _temporal(chunks: list[Chunk], path: str, index: list[rr.TimeColumn],
              columns: Iterable[ComponentColumn]) -> None:
    """One temporal chunk: all rows of one entity."""
    chunks.append(Chunk.from_columns(path, index, columns))


_MAP_STATIC: Memo[str, list[tuple[str, list[ComponentColumn]]]] = Memo(8)


def _prefixes(n: int) -> np.ndarray:
    """Row indices 0, 0 1, 0 1 2, ...: the states of every prefix of an n-state episode."""
    lengths = np.arange(1, n + 1)
    starts = np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.arange(int(lengths.sum())) - starts


def _at(xy: np.ndarray, z: float) -> np.ndarray:
    """2-D points (k, 2) lifted to height ``z``."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = np.empty((len(xy), 3))
    out[:, :2] = xy
    out[:, 2] = z
    return out


def _xy(p: np.ndarray) -> str:
    return f"({p[0]:.1f}, {p[1]:.1f})"


def _dist(a: np.ndarray, b: np.ndarray) -> str:
    return f"{float(np.linalg.norm(np.asarray(a) - np.asarray(b))):.1f} m"
