"""The robot's belief: a particle filter over its 2-D position at cruise depth.

Small pure functions (resampling, effective sample size) plus one stateful class in the style of
FilterPy. Everything is vectorised over particles (numpy, or the compiled per-particle passes of
``kernels``); nothing here knows about MuJoCo or the true pose: the filter sees only its own
commands, its own noise models, the collision field and fixes.

Particles that share their whole history share their position. Each particle carries a lineage
id (equal ids, equal positions), so collision sweeps run once per distinct position; with the
paper's discrete motion model and exact fixes that is a handful of positions, not thousands.
The sweeps of every motion outcome for the next command are computed once, for ``p_hat``, and
reused when that command is executed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwloc.errors import UwlocError
from uwloc.estimation import kernels
from uwloc.estimation.field import CollisionField
from uwloc.estimation.goal import Goal, first_goal_probe, goal_in_reach, starts_in_reach
from uwloc.estimation.noise import FixModel, MotionModel


def effective_sample_size(weights: np.ndarray) -> float:
    """1 / sum(w^2) of normalised weights: N for uniform weights, 1 for a single particle."""
    total = weights.sum()
    if total <= 0:
        return 0.0
    w = weights / total
    return float(1.0 / np.dot(w, w))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices of a systematic resample (one uniform draw, low variance)."""
    n = len(weights)
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, positions, side="right"), n - 1)


@dataclass(frozen=True)
class MoveDraw:
    """One draw of the motion model for every particle, with the sweep events of each move."""

    disp: np.ndarray  # (N, 2) displacements
    ends: np.ndarray  # (N, 2) positions after the move (start + displacement)
    first: np.ndarray  # (N,) first colliding probe (k when none)
    goal_first: np.ndarray  # (N,) first probe inside the goal region (k when none)
    k: int  # probes per move
    ids: np.ndarray  # (N,) lineage after the move


_UNSET = object()


class OutcomeSweeps:
    """Every motion outcome of one command from every distinct particle position.

    Collision indices are computed up front (compiled, see ``sweep_first_hits``); probe points
    are built only for the starts near the goal, and only when a goal check asks.
    """

    def __init__(self, belief: ParticleBelief, command: tuple[float, float], starts: np.ndarray,
                 inverse: np.ndarray, weights: np.ndarray) -> None:
        self.command = command
        self.starts = starts  # (U, 2) distinct particle positions
        self.inverse = inverse  # (N,) particle -> distinct position
        self.weights = weights  # (U,) total weight of each distinct position
        self.disp, self.probs = belief.motion.outcomes(np.asarray(command))  # (M, 2), (M,)
        self.max_move = float(np.abs(self.disp).max())
        self._field = belief.field
        self._spacing = belief.spacing
        self.first_hit, self.k, self.clear = belief.field.sweep_first_hits(
            starts, self.disp, belief.spacing)
        self._goal_key: object = _UNSET  # the goal the two caches below answer for
        self._near = False
        self._first_goal: np.ndarray | None = None

    def goal_in_reach(self, goal: Goal | None) -> bool:
        """Can any outcome from any start touch the goal region? (cached per goal)"""
        if self._goal_key is not goal:
            self._goal_key, self._first_goal = goal, None
            self._near = goal_in_reach(goal, self.starts, self.max_move)
        return self._near

    def first_goal(self, goal: Goal | None) -> np.ndarray:
        """(U, M) first probe inside the goal region (K when none; cached per goal)."""
        near = self.goal_in_reach(goal)
        if self._first_goal is None:
            first = np.full(self.first_hit.shape, self.k, dtype=np.intp)
            if near:  # probe only the starts within reach of the goal
                assert goal is not None
                rows = np.flatnonzero(starts_in_reach(goal, self.starts, self.max_move))
                first[rows] = first_goal_probe(
                    self._field.probes(self.starts[rows, None, :], self.disp[None],
                                       self._spacing), goal)
            self._first_goal = first
        return self._first_goal


@dataclass(frozen=True)
class FilterConfig:
    """Particle filter settings (the noise models are passed separately, bound to the map)."""

    n_particles: int = 100
    resample_threshold: float = 0.5  # resample when ESS < threshold * N

    def __post_init__(self) -> None:
        if not isinstance(self.n_particles, int) or self.n_particles < 1:
            raise UwlocError(f"FilterConfig.n_particles must be a positive integer, got "
                             f"{self.n_particles!r}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise UwlocError("FilterConfig.resample_threshold must lie in [0, 1]")


class ParticleBelief:
    """Weighted particles; arrays are replaced, never mutated, so callers may keep references."""

    def __init__(
        self,
        field: CollisionField,
        motion: MotionModel,
        fix: FixModel,
        config: FilterConfig,
    ) -> None:
        self.field = field
        self.motion = motion
        self.fix = fix
        self.config = config
        self.spacing = field.radius
        n = config.n_particles
        self.positions = np.zeros((n, 2))
        self.weights = np.full(n, 1.0 / n)
        self.collided = np.zeros(n, dtype=bool)
        self.reached = np.zeros(n, dtype=bool)
        self.recovered = False
        self._zeros = np.zeros(n, dtype=np.intp)
        self._arange = np.arange(n)
        self._first0 = np.zeros(1, dtype=np.intp)
        self._one = np.ones(1)
        self.ids = self._zeros
        self._collapsed = True
        self._rng = np.random.default_rng(0)
        self._sweeps: OutcomeSweeps | None = None
        self._mean: np.ndarray | None = None
        self._last_move: tuple[np.ndarray, MoveDraw] | None = None

    @property
    def n(self) -> int:
        return self.config.n_particles

    # ------------------------------------------------------------------ life cycle
    def reset(self, position: np.ndarray, rng: np.random.Generator) -> None:
        """All particles at the known start position (the paper's initial belief)."""
        self._rng = rng
        self.positions = np.repeat(np.asarray(position, dtype=float)[None, :2], self.n, axis=0)
        self.weights = np.full(self.n, 1.0 / self.n)
        self.collided = np.zeros(self.n, dtype=bool)
        self.reached = self.collided
        self.recovered = False
        self._last_move = None
        self._set_ids(self._zeros, collapsed=True)

    def outcome_sweeps(self, u: np.ndarray) -> OutcomeSweeps:
        """Sweeps of all outcomes of command ``u`` from the distinct positions (cached)."""
        key = (float(u[0]), float(u[1]))
        if self._sweeps is not None and self._sweeps.command == key:
            return self._sweeps
        if self._collapsed:  # one distinct position
            first, inverse, weights = self._first0, self._zeros, self._one
        else:  # distinct lineage ids by counting (ids are small integers), not by sorting
            first, inverse, weights = kernels.lineages(self.ids, self.weights)
        self._sweeps = OutcomeSweeps(self, key, self.positions[first], inverse, weights)
        return self._sweeps

    def predict(self, u: np.ndarray, goal: Goal | None = None) -> None:
        """Propagate every particle through its own draw of the motion model for command ``u``.

        Collisions along each particle's move, and entries into the goal region, are checked at
        the same probe points as the world uses; :meth:`condition_on_survival` then uses them.
        """
        u = np.asarray(u, dtype=float)
        step = (self._draw_outcomes if self.motion.discrete else self._draw_continuous)(u, goal)
        self.reached = step.goal_first < step.first
        self.collided = (step.first < step.k) & ~self.reached
        self._last_move = (self.positions, step)  # for a recovery's last free probes
        self.positions = step.ends
        self._set_ids(step.ids)

    def _draw_outcomes(self, u: np.ndarray, goal: Goal | None) -> MoveDraw:
        """Discrete motion: each particle draws one outcome; collisions come from the cached
        sweeps of every (distinct position, outcome) pair."""
        sw = self.outcome_sweeps(u)
        m = self.motion.sample_outcomes(sw.probs, self.n, self._rng)
        disp, ends, first, goal_first, cell = kernels.draw_moves(
            self.positions, sw.inverse, m, sw.disp, sw.first_hit, sw.first_goal(goal))
        return MoveDraw(disp=disp, ends=ends, first=first, goal_first=goal_first, k=sw.k,
                        ids=cell)

    def _draw_continuous(self, u: np.ndarray, goal: Goal | None) -> MoveDraw:
        """Continuous motion: every particle its own displacement, swept on its own."""
        disp = self.motion.sample(u, self.n, self._rng)
        probes = self.field.probes(self.positions, disp, self.spacing)
        k = probes.shape[-2]
        max_move = float(np.abs(disp).max(initial=0.0))
        near_goal = goal is not None and goal_in_reach(goal, self.positions, max_move)
        return MoveDraw(disp=disp, ends=self.positions + disp, first=self.field.first_hit(probes),
                        goal_first=(first_goal_probe(probes, goal) if near_goal  # type: ignore[arg-type]
                                    else np.full(self.n, k)),
                        k=k, ids=self._arange)

    def condition_on_survival(self) -> None:
        """The robot is alive and has not yet reached the goal (either would have ended the
        episode), so particles that collided or entered the goal region lose their weight.

        If no particle is left (the models were wrong), the belief recovers by keeping each
        particle at its last collision-free probe with uniform weights, instead of NaN.
        """
        weights = np.where(self.collided | self.reached, 0.0, self.weights)
        total = weights.sum()
        self.recovered = not total > 0
        if self.recovered:
            self.positions = self._last_free()
            self.weights = np.full(self.n, 1.0 / self.n)
            self.collided = np.zeros(self.n, dtype=bool)
            self.reached = self.collided
            self._set_ids(self.ids)
            return
        self.weights = weights / total
        self._invalidate()
        self._maybe_resample()

    def update(self, fix: np.ndarray) -> None:
        """Condition the belief on a surfacing fix.

        The posterior is drawn by sensor resetting: candidates come from the fix likelihood and
        are weighted by the prior belief (particle weights splatted bilinearly on half-cell bins
        around the fix), then resampled. This never degenerates, however much sharper the fix
        is than the dead-reckoning spread; an exact fix collapses the belief onto it.
        """
        fix = np.asarray(fix, dtype=float)[:2]
        self.collided = np.zeros(self.n, dtype=bool)
        self.reached = self.collided
        self.recovered = False
        if self.fix.exact:
            self._collapse(fix)
            return
        cand = self.fix.candidates(fix, self.n, self._rng)
        valid = ~self.field.collides(cand)
        prior = self._prior_density(cand, center=fix)
        weights = np.where(valid, prior, 0.0)
        if not weights.sum() > 0:  # the prior has no mass where the fix points: trust the fix
            self.recovered = True
            weights = valid.astype(float)
        if not weights.sum() > 0:
            self._collapse(fix)
            return
        idx = systematic_resample(weights, self._rng)
        self.positions = cand[idx]
        self.weights = np.full(self.n, 1.0 / self.n)
        self._set_ids(idx)

    # ------------------------------------------------------------------ summaries
    @property
    def mean(self) -> np.ndarray:
        if self._mean is None:  # a collapsed belief's mean is exactly its one position
            self._mean = self.positions[0].copy() if self._collapsed else (
                self.weights @ self.positions)
        return self._mean

    @property
    def ess(self) -> float:
        return effective_sample_size(self.weights)

    # ------------------------------------------------------------------ internals
    def _last_free(self) -> np.ndarray:
        """(N, 2) each particle's last collision-free probe of the last move (its end when
        the move was free). Built only when a recovery needs it (rare), not every move."""
        if self._last_move is None:
            return self.positions
        starts, step = self._last_move
        hit = np.flatnonzero(step.first < step.k)
        if not len(hit):
            return step.ends
        last_free = step.ends.copy()
        last_free[hit] = self.field.probe_before(starts[hit], step.disp[hit], step.first[hit],
                                                 self.spacing)
        return last_free

    def _set_ids(self, ids: np.ndarray, collapsed: bool = False) -> None:
        self.ids = ids
        self._collapsed = collapsed
        self._invalidate()

    def _invalidate(self) -> None:
        self._sweeps = None
        self._mean = None

    def _collapse(self, position: np.ndarray) -> None:
        self.positions = np.repeat(position[None, :], self.n, axis=0)
        self.weights = np.full(self.n, 1.0 / self.n)
        self._set_ids(self._zeros, collapsed=True)

    def _maybe_resample(self) -> None:
        if self.ess < self.config.resample_threshold * self.n:
            idx = systematic_resample(self.weights, self._rng)
            self.positions = self.positions[idx]
            self.weights = np.full(self.n, 1.0 / self.n)
            self._set_ids(self.ids[idx])

    def _prior_density(self, points: np.ndarray, center: np.ndarray) -> np.ndarray:
        """Prior weight near each point: bilinear splat of the particles on a local bin grid."""
        h = self.fix.cell / 2.0
        reach = float(np.abs(points - center).max()) + 2 * h
        nb = int(np.ceil(2 * reach / h)) + 3
        origin = center - (nb // 2) * h

        def coords(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            g = (p - origin) / h
            i = np.floor(g).astype(np.intp)
            return i[:, 0], i[:, 1], g[:, 0] - i[:, 0], g[:, 1] - i[:, 1]

        ix, iy, fx, fy = coords(self.positions)
        keep = (ix >= 0) & (iy >= 0) & (ix < nb - 1) & (iy < nb - 1)
        grid = np.zeros((nb, nb))
        w = self.weights[keep]
        ix, iy, fx, fy = ix[keep], iy[keep], fx[keep], fy[keep]
        np.add.at(grid, (iy, ix), w * (1 - fx) * (1 - fy))
        np.add.at(grid, (iy, ix + 1), w * fx * (1 - fy))
        np.add.at(grid, (iy + 1, ix), w * (1 - fx) * fy)
        np.add.at(grid, (iy + 1, ix + 1), w * fx * fy)
        jx, jy, gx, gy = coords(points)
        inside = (jx >= 0) & (jy >= 0) & (jx < nb - 1) & (jy < nb - 1)
        jx, jy = np.clip(jx, 0, nb - 2), np.clip(jy, 0, nb - 2)
        dens = (
            grid[jy, jx] * (1 - gx) * (1 - gy)
            + grid[jy, jx + 1] * gx * (1 - gy)
            + grid[jy + 1, jx] * (1 - gx) * gy
            + grid[jy + 1, jx + 1] * gx * gy
        )
        return np.where(inside, dens, 0.0)
