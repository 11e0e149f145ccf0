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

The hot steps take lists of beliefs: :func:`assess` (the sweeps and ``p_hat`` of each belief's
next command) and :func:`advance` (predict and condition on survival) run one compiled call
per collision field over (beliefs, particles), each belief in its own sequential loop, so a
belief stepped beside others gets the same bits as one stepped alone (the vector env's
contract). :class:`ParticleBelief`'s methods are those calls with one belief.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from uwloc.bitgen import CompiledDraws, generator_address
from uwloc.errors import UwlocError
from uwloc.estimation import kernels
from uwloc.estimation.field import CollisionField
from uwloc.estimation.goal import Goal, first_goal_probe, goal_in_reach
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


class _DrawnMove:
    """The discrete moves of one ``kernels.move_batch`` call (E beliefs): enough to rebuild a
    belief's :class:`MoveDraw` when a recovery needs it (rare), instead of building it every
    move. A belief keeps ``(this, its row)``."""

    __slots__ = ("batch", "cell", "ends", "rows")

    def __init__(self, batch: SweepBatch, rows: np.ndarray, ends: np.ndarray,
                 cell: np.ndarray) -> None:
        self.batch, self.rows, self.ends, self.cell = batch, rows, ends, cell

    def draw(self, e: int) -> tuple[np.ndarray, MoveDraw]:
        """The starts (N, 2) and the move of every particle of belief ``e``."""
        b, r, cell = self.batch, int(self.rows[e]), self.cell[e]
        m = cell % b.n_out[r]
        inverse = b.inverse[r]
        k = int(b.k[r])
        return b.positions[r], MoveDraw(disp=b.disp[r][m], ends=self.ends[e],
                                        first=b.first_hit[r][inverse, m],
                                        goal_first=b.first_goal[r][inverse, m], k=k, ids=cell)


class SweepBatch:
    """What one :func:`assess` call computed for E beliefs (each on its own map): the state it
    read and the outcome sweeps of each belief's next command (rows of (E, ...) arrays, per-start
    ones padded to the most distinct positions). Executing the commands reads them back."""

    def __init__(self, positions: np.ndarray, weights: np.ndarray, disp: np.ndarray,
                 n_out: np.ndarray, probs: np.ndarray, outputs: tuple[np.ndarray, ...]) -> None:
        self.positions, self.weights = positions, weights  # (E, N, 2), (E, N)
        self.disp, self.n_out, self.probs = disp, n_out, probs  # (E, M, 2), (E,), (E, M)
        self.ints, self.floats, self.clear = outputs  # kernels.sweep_arrays' layout
        self.p_hat = self.floats[len(self.floats) - len(n_out) :]
        self._arrays: tuple[np.ndarray, ...] | None = None

    def _unpacked(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None:
            self._arrays = kernels.sweep_arrays(self.ints, self.floats, len(self.n_out),
                                                self.weights.shape[1], self.disp.shape[1])
        return self._arrays

    @property
    def count(self) -> np.ndarray:
        return self._unpacked()[0]

    @property
    def k(self) -> np.ndarray:
        return self.ints[len(self.n_out) : 2 * len(self.n_out)]

    @property
    def inverse(self) -> np.ndarray:
        return self._unpacked()[2]

    @property
    def first_hit(self) -> np.ndarray:
        return self._unpacked()[3]

    @property
    def first_goal(self) -> np.ndarray:
        return self._unpacked()[4]

    @property
    def starts(self) -> np.ndarray:
        return self._unpacked()[5]

    @property
    def totals(self) -> np.ndarray:
        return self._unpacked()[6]

    def __len__(self) -> int:
        return len(self.n_out)


class OutcomeSweeps:
    """Every motion outcome of one command from every distinct particle position, and the
    ``p_hat`` they give: one belief's row of a :class:`SweepBatch`."""

    __slots__ = ("batch", "command", "final", "goal", "row")  # one per belief and step

    def __init__(self, batch: SweepBatch, row: int, command: tuple[float, float],
                 goal: Goal | None, final: bool) -> None:
        self.batch, self.row = batch, row
        self.command, self.goal, self.final = command, goal, final

    @property
    def p_hat(self) -> float:
        """Probability under the belief that the move fails (read from the batch on demand:
        the env takes every belief's at once from :func:`assess`)."""
        return float(self.batch.p_hat[self.row])

    @property
    def _u(self) -> int:
        return int(self.batch.count[self.row])

    @property
    def _m(self) -> int:
        return int(self.batch.n_out[self.row])

    @property
    def starts(self) -> np.ndarray:
        """(U, 2) distinct particle positions."""
        return self.batch.starts[self.row, : self._u]

    @property
    def inverse(self) -> np.ndarray:
        """(N,) particle -> distinct position."""
        return self.batch.inverse[self.row]

    @property
    def weights(self) -> np.ndarray:
        """(U,) total weight of each distinct position."""
        return self.batch.totals[self.row, : self._u]

    @property
    def disp(self) -> np.ndarray:
        """(M, 2) outcome displacements."""
        return self.batch.disp[self.row, : self._m]

    @property
    def probs(self) -> np.ndarray:
        """(M,) their probabilities."""
        return self.batch.probs[self.row, : self._m]

    @property
    def first_hit(self) -> np.ndarray:
        """(U, M) first colliding probe (k when none)."""
        return self.batch.first_hit[self.row, : self._u, : self._m]

    @property
    def first_goal(self) -> np.ndarray:
        """(U, M) first probe inside the goal region (k when none)."""
        return self.batch.first_goal[self.row, : self._u, : self._m]

    @property
    def k(self) -> int:
        """Probes per move."""
        return int(self.batch.k[self.row])

    @property
    def clear(self) -> bool:
        """No move hits rock."""
        return bool(self.batch.clear[self.row])


PROPAGATIONS = ("independent", "stratified")


@dataclass(frozen=True)
class FilterConfig:
    """Particle filter settings (the noise models are passed separately, bound to the map)."""

    n_particles: int = 100
    resample_threshold: float = 0.5  # resample when ESS < threshold * N
    # how a discrete motion model's outcomes are drawn: "independent" (each particle its own
    # uniform) or "stratified" (one uniform per start point, counts within one particle of
    # the model's: a less noisy p_hat; see kernels.move_batch)
    propagation: str = "independent"

    def __post_init__(self) -> None:
        if not isinstance(self.n_particles, int) or self.n_particles < 1:
            raise UwlocError(f"FilterConfig.n_particles must be a positive integer, got "
                             f"{self.n_particles!r}")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise UwlocError("FilterConfig.resample_threshold must lie in [0, 1]")
        if self.propagation not in PROPAGATIONS:
            raise UwlocError(f"FilterConfig.propagation must be one of {', '.join(PROPAGATIONS)}, "
                             f"got {self.propagation!r}")


# ---------------------------------------------------------------------- batched steps
# The filter's hot steps run on lists of beliefs, one compiled call per collision field:
# the single env passes one belief, the vector env all of its sub-envs' (kernels.py: the same
# arithmetic either way, so both give the same episodes).


def _stack(arrays: list[np.ndarray]) -> np.ndarray:
    """The arrays (of one shape) as rows of one (one array: a view, no copy). ``np.array``
    of the list, not ``np.stack``: the same copy in one C call instead of a Python loop of
    ``expand_dims`` (4 against 11 us for 16 beliefs' positions); unequal shapes still raise."""
    return arrays[0][None] if len(arrays) == 1 else np.array(arrays)


def _groups(beliefs: Sequence[ParticleBelief]) -> list[list[int]]:
    """Indices of the beliefs that batch together, in order of first use: the same filter
    settings (particle count, resampling, propagation). Their maps may differ: each belief's
    sweep reads its own collision field (a training round's envs are on as many maps)."""
    setting = beliefs[0]._setting
    if all(b._setting is setting for b in beliefs):  # one setting: the usual case
        return [list(range(len(beliefs)))]
    groups: dict[int, list[int]] = {}
    for i, b in enumerate(beliefs):
        groups.setdefault(id(b._setting), []).append(i)
    return list(groups.values())


# one FilterConfig object per distinct setting: beliefs group by identity, not by comparison
_SETTINGS: dict[FilterConfig, FilterConfig] = {}


_NO_GOAL = (0.0, 0.0)  # where no goal is: its radius -1 tells the kernel to check none


def assess(beliefs: Sequence[ParticleBelief], commands: Sequence[np.ndarray],
           goals: Sequence[Goal | None], finals: Sequence[bool]) -> np.ndarray:
    """``p_hat`` of each belief's next command, on the final approach or not. The outcome
    sweeps are kept on the belief and reused when the command is executed."""
    if not beliefs:
        return np.zeros(0)
    groups = _groups(beliefs)
    if len(groups) == 1:  # one map: the lists as they come, no regrouping
        return _assess_group(beliefs, commands, goals, finals).p_hat.copy()
    out = np.zeros(len(beliefs))
    for group in groups:
        out[group] = _assess_group([beliefs[i] for i in group], [commands[i] for i in group],
                                   [goals[i] for i in group], [finals[i] for i in group]).p_hat
    return out


def _assess_group(bs: Sequence[ParticleBelief], commands: Sequence[np.ndarray],
                  goals: Sequence[Goal | None], finals: Sequence[bool]) -> SweepBatch:
    """:func:`assess` of beliefs with one filter setting: one compiled call."""
    # every command's two floats in one C call (the outcomes' cache keys)
    keys = [(x, y) for x, y in np.array(commands, dtype=float).reshape(len(bs), 2).tolist()]
    outcomes = [b.motion.outcomes_at(key) for b, key in zip(bs, keys, strict=True)]
    lengths = [len(p) for _, p in outcomes]
    n_out = np.array(lengths, dtype=np.intp)
    if min(lengths) == max(lengths):
        disp = _stack([d for d, _ in outcomes])
        # a copy even for one belief: the shared outcome probabilities are read-only, and
        # a read-only argument would compile the kernel a second time
        probs = np.array([p for _, p in outcomes])
    else:  # a zero-length command has one outcome: pad the others
        disp = np.zeros((len(bs), max(lengths), 2))
        probs = np.zeros(disp.shape[:2])
        for e, (d, p) in enumerate(outcomes):
            disp[e, : len(p)], probs[e, : len(p)] = d, p
    goal_xy = np.array([_NO_GOAL if g is None else g.position for g in goals], dtype=float)
    goal_r = np.array([-1.0 if g is None else g.radius for g in goals])
    final_list = [bool(f) for f in finals]
    positions = _stack([b.positions for b in bs])
    weights = _stack([b.weights for b in bs])
    batch = SweepBatch(positions, weights, disp, n_out, probs, kernels.sweep_batch(
        np.array([b.field.sweep_row[0] for b in bs], dtype=np.intp),
        np.array([b._sweep_floats for b in bs]), positions,
        weights, _stack([b.ids for b in bs]), np.array([b._collapsed for b in bs]), disp,
        n_out, probs, goal_xy, goal_r, np.array(final_list)))
    for e, (b, key, goal, last) in enumerate(zip(bs, keys, goals, final_list, strict=True)):
        b._sweeps = OutcomeSweeps(batch, e, key, goal, last)
    return batch


def advance(beliefs: Sequence[ParticleBelief], commands: Sequence[np.ndarray],
            goals: Sequence[Goal | None], survive: Sequence[bool]) -> None:
    """Predict each belief through its command and, where ``survive`` (the robot neither hit
    nor reached the goal), condition it on that: :meth:`ParticleBelief.predict` followed by
    :meth:`ParticleBelief.condition_on_survival`, for many beliefs in one compiled call."""
    if not beliefs:
        return
    groups = _groups(beliefs)
    continuous = [i for i, b in enumerate(beliefs) if not b.motion.discrete]
    if not continuous and len(groups) == 1:  # the usual case: the lists as they come
        _advance_discrete(beliefs, commands, goals, [bool(s) for s in survive])
        return
    for i in continuous:
        beliefs[i].predict(commands[i], goals[i])
    conditioned = [i for i in continuous if survive[i]]
    for group in groups:
        group = [i for i in group if beliefs[i].motion.discrete]
        if group:
            _advance_discrete([beliefs[i] for i in group], [commands[i] for i in group],
                              [goals[i] for i in group], [bool(survive[i]) for i in group])
    if conditioned:
        _condition([beliefs[i] for i in conditioned])


def _advance_discrete(bs: Sequence[ParticleBelief], commands: Sequence[np.ndarray],
                      goals: Sequence[Goal | None], survive: list[bool]) -> None:
    sweeps = [b.outcome_sweeps(u, goal) for b, u, goal in zip(bs, commands, goals, strict=True)]
    batch = sweeps[0].batch
    if not all(sw.batch is batch for sw in sweeps):  # assessed apart: assess them together
        assess(bs, commands, goals, [sw.final for sw in sweeps])
        sweeps = [b._sweeps for b in bs]  # type: ignore[misc]
        batch = sweeps[0].batch
    rows = np.array([sw.row for sw in sweeps], dtype=np.intp)
    n = bs[0].n
    # each belief's uniforms drawn inside the kernel, from its own generator
    generators = np.array([b._generator for b in bs], dtype=np.intp)
    ends, cell, collided, reached, new_weights, status, mean = kernels.move_views(
        *kernels.move_batch(rows, batch.positions, batch.weights, batch.disp, batch.n_out,
                           batch.probs, batch.ints, batch.floats, generators,
                           np.array(survive), bs[0].config.resample_threshold * n,
                           bs[0].config.propagation == "stratified"),
        len(bs), n)
    moved = _DrawnMove(batch, rows, ends, cell)
    resample: list[ParticleBelief] = []
    # the rows of the kernel's buffers as the beliefs' new arrays (views, iterated in C)
    for e, (b, s, alive, *state) in enumerate(zip(bs, status.tolist(), survive, ends, cell,
                                                  collided, reached, new_weights, mean,
                                                  strict=True)):
        b._moved((moved, e), *state)
        if s == 3:
            b._recover()
        elif s == 2:
            resample.append(b)
        if alive and s != 3:
            b.recovered = False
    if resample:
        _resample(resample)


def predict_along(beliefs: Sequence[ParticleBelief], paths: Sequence[np.ndarray],
                  goals: Sequence[Goal | None], out: np.ndarray, moves: range) -> None:
    """Each belief along its path (waypoints (k, 2)), conditioned on surviving every move:
    for each move ``m`` in ``moves`` that its path has (``m + 1 < len(path)``), the ``p_hat``
    of the command ``path[m + 1] - path[m]`` into ``out[e, m]``, then the move. What
    :func:`assess` then :func:`advance` (survival) give move after move, bit for bit
    (tested): beliefs of one filter setting with discrete motion in one compiled call for
    all the moves (:func:`kernels.predict_batch`), the others a call per move. The beliefs'
    arrays are replaced (their means recomputed when asked)."""
    if moves.step != 1:
        raise UwlocError("predict_along: moves must be a contiguous range")
    n_moves = [max(0, min(moves.stop, len(w) - 1) - moves.start) for w in paths]
    if not beliefs or max(n_moves) == 0:
        return
    setting = beliefs[0]._setting
    if not all(b._setting is setting and b.motion.discrete for b in beliefs):
        _predict_each(beliefs, paths, goals, out, moves)
        return
    # every move's outcomes, as assess reads them (the motion model's cache per command)
    outcomes = []
    for b, w, k in zip(beliefs, paths, n_moves, strict=True):
        seg = w[moves.start + 1 : moves.start + 1 + k] - w[moves.start : moves.start + k]
        outcomes.append([b.motion.outcomes_at((x, y)) for x, y in seg.tolist()])
    e_n, m_n = len(beliefs), max(n_moves)
    width = max(len(p) for row in outcomes for _, p in row)
    disp = np.zeros((e_n, m_n, width, 2))
    probs = np.zeros((e_n, m_n, width))
    n_out = np.ones((e_n, m_n), dtype=np.intp)
    for e, row in enumerate(outcomes):
        for m, (d, p) in enumerate(row):
            disp[e, m, : len(p)], probs[e, m, : len(p)], n_out[e, m] = d, p, len(p)
    first = beliefs[0]
    pos, weights, ids, collided, reached, recovered, collapsed = kernels.predict_batch(
        np.array([b.field.sweep_row[0] for b in beliefs], dtype=np.intp),
        np.array([b._sweep_floats for b in beliefs]), _stack([b.positions for b in beliefs]),
        _stack([b.weights for b in beliefs]), _stack([b.ids for b in beliefs]),
        np.array([b._collapsed for b in beliefs]),
        np.array([b._generator for b in beliefs], dtype=np.intp), disp, n_out, probs,
        np.array(n_moves, dtype=np.intp),
        np.array([_NO_GOAL if g is None else g.position for g in goals], dtype=float),
        np.array([-1.0 if g is None else g.radius for g in goals]),
        first.config.resample_threshold * first.n, first.config.propagation == "stratified",
        out[:, moves.start : moves.start + m_n])
    for e, b in enumerate(beliefs):
        if n_moves[e]:
            b.positions, b.weights, b.collided, b.reached = pos[e], weights[e], collided[e], \
                reached[e]
            b.recovered = bool(recovered[e])
            b._set_ids(ids[e], collapsed=bool(collapsed[e]))
            b._last_move = None  # a recovery follows a move, which sets it again


def _predict_each(beliefs: Sequence[ParticleBelief], paths: Sequence[np.ndarray],
                  goals: Sequence[Goal | None], out: np.ndarray, moves: range) -> None:
    """:func:`predict_along` a batched call per move (continuous motion, mixed settings)."""
    for m in moves:
        live = [j for j, w in enumerate(paths) if m + 1 < len(w)]
        if not live:
            break
        bs = [beliefs[j] for j in live]
        us = [paths[j][m + 1] - paths[j][m] for j in live]
        gs = [goals[j] for j in live]
        out[live, m] = assess(bs, us, gs, [False] * len(live))
        advance(bs, us, gs, [True] * len(live))


def _condition(bs: list[ParticleBelief]) -> None:
    """Condition beliefs whose moves were drawn apart (continuous motion) on survival."""
    weights, status, mean = kernels.condition_batch(
        _stack([b.weights for b in bs]), _stack([b.collided for b in bs]),
        _stack([b.reached for b in bs]), _stack([b.positions for b in bs]),
        bs[0].config.resample_threshold * bs[0].n)
    resample = []
    for e, b in enumerate(bs):
        if status[e] == 3:
            b._recover()
            continue
        b.weights = weights[e]
        b.recovered = False
        b._invalidate()
        if status[e] == 2:
            resample.append(b)
        else:
            b._mean = mean[e]
    if resample:
        _resample(resample)


def _resample(bs: list[ParticleBelief]) -> None:
    """Systematic resampling, one uniform from each belief's own generator."""
    uniforms = kernels.draw_uniforms(np.array([b._generator for b in bs], dtype=np.intp), 1)
    positions, ids, mean = kernels.resample_batch(
        _stack([b.positions for b in bs]), _stack([b.weights for b in bs]),
        _stack([b.ids for b in bs]), uniforms.ravel())
    for e, b in enumerate(bs):
        b.positions = positions[e]
        b.weights = np.full(b.n, 1.0 / b.n)
        b._set_ids(ids[e])
        b._mean = mean[e]


class ParticleBelief(CompiledDraws):
    """Weighted particles; arrays are replaced, never mutated, so callers may keep references."""

    ADDRESSES: ClassVar[dict[str, str]] = {"_generator": "_rng"}  # its kernels draw from it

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
        self._setting = _SETTINGS.setdefault(config, config)  # _groups' key
        self.spacing = field.radius
        # this belief's field and probe spacing as rows of the sweep kernel's field arrays
        # (the samples' address stays the field's: a copy of the field has its own)
        self._sweep_floats = (*field.sweep_row[1], self.spacing)
        n = config.n_particles
        self.positions = np.zeros((n, 2))
        self.weights = np.full(n, 1.0 / n)
        self.collided = np.zeros(n, dtype=bool)
        self.reached = np.zeros(n, dtype=bool)
        self.recovered = False
        self._zeros = np.zeros(n, dtype=np.intp)
        self._arange = np.arange(n)
        self.ids = self._zeros
        self._collapsed = True
        self._rng = np.random.default_rng(0)
        self._generator = generator_address(self._rng)  # _rng's draws, compiled
        self._sweeps: OutcomeSweeps | None = None
        self._mean: np.ndarray | None = None
        self._last_move: tuple[_DrawnMove, int] | tuple[np.ndarray, MoveDraw] | None = None

    @property
    def n(self) -> int:
        return self.config.n_particles

    # ------------------------------------------------------------------ life cycle
    def reset(self, position: np.ndarray, rng: np.random.Generator) -> None:
        """All particles at the known start position (the paper's initial belief)."""
        self._rng = rng
        self._generator = generator_address(rng)
        self.positions = np.repeat(np.asarray(position, dtype=float)[None, :2], self.n, axis=0)
        self.weights = np.full(self.n, 1.0 / self.n)
        self.collided = np.zeros(self.n, dtype=bool)
        self.reached = self.collided
        self.recovered = False
        self._last_move = None
        self._set_ids(self._zeros, collapsed=True)

    def fork(self, rng: np.random.Generator, spread: int = 1,
             propagation: str | None = None) -> ParticleBelief:
        """A belief in this one's state, with its models, drawing from ``rng``: predictions
        (propagating it ahead) that leave this belief and its generator as they were. The
        arrays are shared: beliefs replace theirs, never write them. ``spread`` > 1 gives the
        fork that many times the particles (each repeated, the weights shared out: the same
        distribution, each copy drawing its own moves); ``propagation`` its own draws."""
        if not isinstance(spread, int) or spread < 1:
            raise UwlocError(f"fork: spread must be a positive integer, got {spread!r}")
        config = self.config
        if spread != 1 or propagation not in (None, config.propagation):
            config = replace(config, n_particles=self.n * spread,
                             propagation=propagation or config.propagation)
        other = ParticleBelief(self.field, self.motion, self.fix, config)
        if spread == 1:
            other.positions, other.weights, other.ids = self.positions, self.weights, self.ids
            other.collided, other.reached = self.collided, self.reached
        else:
            other.positions = np.tile(self.positions, (spread, 1))
            other.weights = np.tile(self.weights, spread) / spread
            other.ids = np.tile(self.ids, spread)
            other.collided = np.tile(self.collided, spread)
            other.reached = np.tile(self.reached, spread)
        other.recovered, other._collapsed = self.recovered, self._collapsed
        other._rng = rng
        other._generator = generator_address(rng)
        return other

    def outcome_sweeps(self, u: np.ndarray, goal: Goal | None = None,
                       final: bool | None = None) -> OutcomeSweeps:
        """Sweeps of all outcomes of command ``u`` from the distinct positions, with goal
        probes for ``goal`` (cached: the env's ``p_hat`` computes them, the move reuses them;
        ``final`` None takes the cached ones whatever their ``final``)."""
        sw = self._sweeps
        key = (float(u[0]), float(u[1]))
        if (sw is None or sw.command != key or sw.goal is not goal
                or (final is not None and sw.final != final)):
            assess([self], [u], [goal], [bool(final)])
            sw = self._sweeps
            assert sw is not None
        return sw

    def predict(self, u: np.ndarray, goal: Goal | None = None) -> None:
        """Propagate every particle through its own draw of the motion model for command ``u``.

        Collisions along each particle's move, and entries into the goal region, are checked at
        the same probe points as the world uses; :meth:`condition_on_survival` then uses them.
        """
        u = np.asarray(u, dtype=float)
        if self.motion.discrete:
            advance([self], [u], [goal], [False])
            return
        step = self._draw_continuous(u, goal)
        self.reached = step.goal_first < step.first
        self.collided = (step.first < step.k) & ~self.reached
        self._last_move = (self.positions, step)  # for a recovery's last free probes
        self.positions = step.ends
        self._set_ids(step.ids)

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
        _condition([self])

    def _recover(self) -> None:
        """No weight survived: each particle at its last collision-free probe, uniform."""
        self.recovered = True
        self.positions = self._last_free()
        self.weights = np.full(self.n, 1.0 / self.n)
        self.collided = np.zeros(self.n, dtype=bool)
        self.reached = self.collided
        self._set_ids(self.ids)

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
                kernels.weighted_mean(self.weights, self.positions))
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
        last = self._last_move
        starts, step = last[0].draw(last[1]) if isinstance(last[0], _DrawnMove) else last
        hit = np.flatnonzero(step.first < step.k)
        if not len(hit):
            return step.ends
        last_free = step.ends.copy()
        last_free[hit] = self.field.probe_before(starts[hit], step.disp[hit], step.first[hit],
                                                 self.spacing)
        return last_free

    def _moved(self, last_move: tuple[_DrawnMove, int], positions: np.ndarray,
               ids: np.ndarray, collided: np.ndarray, reached: np.ndarray,
               weights: np.ndarray, mean: np.ndarray) -> None:
        """The state after a batched discrete move (one call, not one per field: the vector
        env pays this per env and step); ``mean`` is ``move_batch``'s, taken unless the
        weights are about to be resampled or recovered."""
        self._last_move = last_move
        self.positions, self.ids, self.collided, self.reached = positions, ids, collided, reached
        self.weights, self._mean = weights, mean
        self._collapsed = False
        self._sweeps = None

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
