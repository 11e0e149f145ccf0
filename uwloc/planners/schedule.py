"""``sched``: plan where to localize, not when ``p_hat`` is high.

With exact fixes the belief between two fixes depends only on where the last fix was and the
moves since, so the best policy is a schedule: after a fix, move ``k`` times, then localize
(``research/exp_schedule_bound.py`` found one on `train` below the threshold planner's
frontier). This planner finds ``k`` on any map, online, from the robot's own model: after each
fix (and at the start) it predicts, with a fork of its own filter along its planned path (four
times its particles, drawn stratified: :func:`widened`), the ``p_hat`` of each of the next
:data:`HORIZON` moves, and picks the gap that minimises ``fixes + price * P(failure)``
over the rest of the route, the later fixes' costs read from a table over
cells (the same prediction from an exact fix at each cell's centre along the route's tree, a
dynamic programme in which a fix lands in the cell the path nominally reaches; each row
predicted only as far as the price reads it). A fix taken at
the right place, before a narrow passage, serves the whole passage; the threshold takes it once
the drift has made a move risky already, which costs more fixes for the same risk.

``sched:c=C`` sets the map's one price on its imagined episodes, as ``ctp`` sets its threshold
(:mod:`uwloc.planners.calibration`); ``sched:price=P`` plays a price as given. The planner
reads its env (belief, navigator, goal); for many envs its batch is bound to them
(:meth:`Schedule.batch`), the gaps of envs that fix at the same step planned together.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from uwloc.errors import UwlocError
from uwloc.estimation.particle_filter import ParticleBelief, predict_along
from uwloc.planners.base import LOCALIZE, MOVE, kwarg_number, parse_kwargs, register
from uwloc.planners.calibration import (
    CALIBRATION_KEYS,
    calibrated_planner,
    imagined_curve,
    parse_calibration,
    threshold_curve,
)
from uwloc.planners.heuristics import Threshold
from uwloc.planners.shield import check_budget

HORIZON = 80  # the most moves between two fixes a schedule plans
# prices of a failure, in fixes: the calibration's grid, the most cautious first
PRICES = (1000.0, 700.0, 450.0, 300.0, 200.0, 135.0, 90.0, 60.0, 40.0, 27.0, 18.0, 12.0, 8.0,
          5.0, 3.0, 2.0)
# route tables kept (per map and goal: a harbour draws a goal per episode, and calibration
# plays its 200 tasks once per price); each is some 100 kB
GOALS_KEPT = 256
GAP_CHUNK = 8  # moves predicted at a time when planning a gap (most gaps are short)
ROW_CHUNK = 16  # moves a new table row is predicted ahead (then doubled as a price asks)
FORKS_KEPT = 4  # tables (per map and goal) whose unfinished rows keep their forks
VERSION = "1"  # in the calibration cache's key: bump when the schedule's episodes change
# The forks that predict: SPREAD times the belief's particles, their moves drawn stratified
# (where the motion model is discrete). A gap is the argmin of predicted costs, so noise in
# the predictions is a winner's curse: on the belief's own 100 independent particles the
# schedule chose gaps where p_hat happened to read low, and lost to the threshold on routes of
# few fixes (BENCHMARKS.md, "sched's predictions").
SPREAD = 4
STRATIFIED = True
# how far below c_hat the schedule aims where the spec has no margin key: chosen apart from
# ctp's (CALIBRATION_MARGIN) by the same rule on the same validation cells (gen:1000-1015,
# seeds 30000..30199) from 0.03 and 0.045, one knob read or two mixed: 0.03 read tied 0.03
# mixed on both bars and kept more cells (BENCHMARKS.md, issue 16, "sched's own margin")
SCHED_MARGIN = 0.03
SCHED_OVER = 0.01  # where c_hat is infeasible: above the floor, as validated (not ctp's 0.02)


def predicted_moves(beliefs: list[Any], paths: list[np.ndarray], goals: list[Any],
                    out: np.ndarray | None = None, moves: range = range(HORIZON)) -> np.ndarray:
    """(beliefs, :data:`HORIZON`): the predicted ``p_hat`` of each move along each path
    (waypoints), each belief conditioned on surviving each move
    (:func:`~uwloc.estimation.particle_filter.predict_along`: the moves of every belief in one
    compiled call). The beliefs advance (pass forks): a later call with the next ``moves``
    and the same ``out`` goes on from where the last one stopped."""
    p = np.zeros((len(beliefs), HORIZON)) if out is None else out
    predict_along(beliefs, paths, goals, p, moves)
    return p


def widened(belief: Any, rng: np.random.Generator) -> ParticleBelief:
    """A fork of ``belief`` that predicts: :data:`SPREAD` times its particles, drawn
    stratified where the motion model allows (:data:`STRATIFIED`); ``belief`` is untouched."""
    stratify = STRATIFIED and belief.motion.discrete
    return belief.fork(rng, SPREAD, "stratified" if stratify else None)


def recent_table(tables: OrderedDict[tuple[int, Any], dict], env: Any) -> dict:
    """The table of ``env``'s map and current goal in ``tables`` (made empty on first use),
    now the most recent; the least recent dropped beyond :data:`GOALS_KEPT`."""
    key = (id(env.assets), env.navigator.route.goal)
    table = tables.pop(key, None)
    tables[key] = table = {} if table is None else table
    while len(tables) > GOALS_KEPT:
        tables.popitem(last=False)
    return table


class RouteRow:
    """One cell's row of :class:`RouteRisks`: the predicted ``p_hat`` of the ``n`` moves after
    an exact fix at the cell's centre along the path from there (the first ``known`` of them
    predicted so far) and the cells they reach. The fork that predicts is kept until the row
    is complete (a dropped one is rebuilt from the row's seed and played again from the fix:
    the same draws)."""

    __slots__ = ("fork", "known", "lands", "n", "p", "path", "siblings")

    def __init__(self, path: np.ndarray, lands: np.ndarray, fork: ParticleBelief) -> None:
        self.path, self.lands, self.fork = path, lands, fork
        self.n = len(lands)
        self.p = np.zeros(HORIZON)
        self.known = 0
        self.siblings: list[RouteRow] = []  # the rows filled with it (its chain)

    @property
    def complete(self) -> bool:
        return self.known >= self.n


class RouteRisks:
    """Per map and goal, per cell: the :func:`predicted_moves` row of an exact fix at the
    cell's centre along the path the navigator plans from there, and the cells that path
    reaches (:class:`RouteRow`). A row is predicted only as far ahead as a price asks
    (:data:`ROW_CHUNK` moves, then doubled: a dear failure ends every gap early), new rows a
    chain at a time (a cell and the cells its route runs through) in one batched prediction.
    Each row draws from a generator seeded by its goal and cell, so a row is the same however
    far and in whatever company it was predicted, and whatever was played before. Shared by
    every price. ``first``: the moves a new row is predicted at once (:data:`HORIZON`: whole
    rows, for a family of prices that will read them whole, as calibration's does)."""

    def __init__(self, first: int = ROW_CHUNK) -> None:
        self.first = first
        self.tables: OrderedDict[tuple[int, Any], dict[int, RouteRow]] = OrderedDict()
        # the tables whose unfinished rows keep their forks, the most recently grown last
        self._holding: OrderedDict[int, dict[int, RouteRow]] = OrderedDict()

    def row(self, env: Any, cell: int, upto: int) -> RouteRow:
        """``cell``'s row, predicted at least ``upto`` moves ahead (or complete). The
        unfinished rows filled with it and predicted as far grow with it, in the same batched
        prediction (a price that reads one row further reads its neighbours' further too:
        grown one by one, a cheap price's rows cost half as much again)."""
        table = recent_table(self.tables, env)
        if cell not in table:
            chain, c = [], cell
            hops = env.navigator.route.next_hop
            while c >= 0 and c not in table:
                chain.append(c)
                if hops[c] == c:
                    break
                c = hops[c]
            self._fill(env, chain, table)
        row = table[cell]
        if row.known < min(upto, row.n):
            if row.fork is None:  # dropped: the same draws again from the fix
                row.fork, row.known = self._fork(env, cell), 0
            grow = [row]
            if row.known > 0:
                grow += [r for r in row.siblings if r is not row and r.fork is not None
                         and r.known == row.known and not r.complete]
            self._predict(env, grow, upto)
            self._hold(table)
        return row

    @staticmethod
    def _fork(env: Any, cell: int) -> ParticleBelief:
        """The prediction's fork for an exact fix at ``cell``: its generator seeded by the
        goal and the cell."""
        planner, goal = env.navigator.planner, env.navigator.route.goal
        rng = np.random.default_rng((goal[0] * planner.map.shape[1] + goal[1], cell))
        b = widened(env.belief, rng)
        b.reset(planner.centers[cell], rng)
        return b

    def _fill(self, env: Any, cells: list[int], table: dict[int, RouteRow]) -> None:
        nav = env.navigator
        planner = nav.planner
        rows = []
        for c in cells:
            path = planner.path(nav.route, planner.centers[c])
            n = min(HORIZON, len(path) - 1)
            lands = planner.nodes(path[1: n + 1])
            rows.append(RouteRow(path, lands, self._fork(env, c)))
        for r in rows:
            r.siblings = rows
        self._predict(env, rows, self.first)
        table.update(zip(cells, rows, strict=True))
        self._hold(table)

    @staticmethod
    def _predict(env: Any, rows: list[RouteRow], upto: int) -> None:
        """Predict ``rows`` (all ``known`` alike) on to ``upto`` moves, together
        (:func:`predicted_moves`); a row that completes lets its fork go."""
        start = rows[0].known
        out = np.stack([r.p for r in rows])
        predicted_moves([r.fork for r in rows], [r.path for r in rows], [env.goal] * len(rows),
                        out, range(start, min(upto, HORIZON)))
        for r, p in zip(rows, out, strict=True):
            r.p, r.known = p, min(upto, r.n)
            if r.complete:
                r.fork = None

    def _hold(self, table: dict[int, RouteRow]) -> None:
        """``table`` has just grown: its forks are kept, those of all but the
        :data:`FORKS_KEPT` tables grown most recently dropped (a table of many cells keeps
        some MB of them; a row that needs its fork again rebuilds it)."""
        self._holding.pop(id(table), None)
        self._holding[id(table)] = table
        while len(self._holding) > FORKS_KEPT:
            for r in self._holding.popitem(last=False)[1].values():
                r.fork = None


def best_gap(p: np.ndarray, lands: np.ndarray, price: float, values: dict[int, float],
             here: int, ends: bool = True) -> tuple[float, int]:
    """The gap ``k`` (moves before the next fix) that minimises ``price * P(failure within k)
    + P(survive) * (1 + cost after a fix where the k-th move lands)``, and that cost; a gap
    that reaches the path's end (within :data:`HORIZON`; ``ends``: ``p`` runs to it) needs
    no further fix."""
    if len(p) == 0:
        return 0.0, 1
    risk = 1.0 - np.cumprod(1.0 - p)
    after = np.array([values[d] if d != here else 0.0 for d in lands.tolist()]) + 1.0
    if ends and len(p) < HORIZON:
        after[-1] = 0.0  # the path ends: the final approach, no fix
    cost = price * risk + (1.0 - risk) * after
    k = int(np.argmin(cost))
    return float(cost[k]), k + 1


class ScheduleCore:
    """The schedule at one price: the cells' costs (one table per map and goal, filled where
    asked) and the next gap of envs that have just fixed."""

    def __init__(self, price: float, risks: RouteRisks | None = None) -> None:
        if not price > 0:
            raise UwlocError(f"sched: the price of a failure must be positive, got {price}")
        self.price = price
        self.risks = risks or RouteRisks()
        self._values: OrderedDict[tuple[int, Any], dict[int, float]] = OrderedDict()
        self._ahead: OrderedDict[tuple[int, Any], dict[int, int]] = OrderedDict()

    def value(self, env: Any, cell: int) -> float:
        """The expected cost from an exact fix at ``cell`` to the goal (fixes + price *
        failure), solved towards the goal first (an explicit stack: routes run long)."""
        values = recent_table(self._values, env)
        ahead = recent_table(self._ahead, env)  # how far each row is read at this price
        stack = [cell]
        while stack:
            c = stack[-1]
            if c in values:
                stack.pop()
                continue
            row = self.risks.row(env, c, ahead.get(c, ROW_CHUNK))
            p, lands = row.p[:row.known], row.lands[:row.known]
            missing = [d for d in lands.tolist() if d not in values and d != c]
            if missing:
                stack.extend(dict.fromkeys(missing))
                continue
            cost = best_gap(p, lands, self.price, values, c, ends=row.complete)[0]
            if row.complete or self.price * (1.0 - np.cumprod(1.0 - p)[-1]) >= cost:
                # no longer gap can cost less: its failure alone costs more (the floats as
                # best_gap's, which only grow along the row)
                values[c] = cost
                stack.pop()
            else:
                ahead[c] = 2 * row.known  # doubled: a cheap failure reads whole rows
        return values[cell]

    def gaps(self, envs: Sequence[Any]) -> list[int]:
        """Each env's next gap from its belief now (a fork of it along its own path; the
        fork draws from a generator seeded by the env's step), later fixes from the table."""
        beliefs, paths = [], []
        for env in envs:
            beliefs.append(widened(env.belief, np.random.default_rng((env.steps, 7))))
            nav = env.navigator
            paths.append(nav.waypoints[nav.index:])
        goals = [env.goal for env in envs]
        p = np.zeros((len(envs), HORIZON))
        gaps: list[int | None] = [None] * len(envs)
        done = 0
        while any(g is None for g in gaps):  # predict a chunk further where the gap may lie
            todo = [j for j, g in enumerate(gaps) if g is None]
            chunk = range(done, min(HORIZON, done + GAP_CHUNK))
            sub = predicted_moves([beliefs[j] for j in todo], [paths[j] for j in todo],
                                  [goals[j] for j in todo], p[todo], chunk)
            p[todo] = sub
            done = chunk.stop
            for j, row in zip(todo, sub, strict=True):
                gaps[j] = self._gap(envs[j], paths[j], row, done)
        return [int(g) for g in gaps]  # type: ignore[arg-type]

    def _gap(self, env: Any, path: np.ndarray, p: np.ndarray, known: int) -> int | None:
        """The best gap from ``p``'s first ``known`` moves, or None while a longer one could
        still be better (its failure alone, ``price * risk``, has not passed the best
        cost found)."""
        n = min(HORIZON, len(path) - 1)
        seen = min(known, n)
        lands = env.navigator.planner.nodes(path[1: seen + 1])
        values = recent_table(self._values, env)  # every cell's cost solved so far
        for d in dict.fromkeys(lands.tolist()):
            if d not in values:
                self.value(env, d)  # (fills ``values``)
        if seen == n:  # the whole horizon (or the path's end) is known
            return best_gap(p[:n], lands, self.price, values, -1)[1]
        cost, k = best_gap(p[:seen], lands, self.price, values, -1, ends=False)
        risk = 1.0 - float(np.prod(1.0 - p[:seen]))
        return k if self.price * risk >= cost else None


class Schedule:
    """``sched``: after each fix (and at the start) move the planned gap, then localize; a
    :class:`ScheduleBatch` of one env."""

    acts_on_observations = False  # reads its env: evaluation binds its batch to the envs

    def __init__(self, env: Any, price: float, name: str = "",
                 risks: RouteRisks | None = None) -> None:
        if env is None:
            raise UwlocError("sched reads its env (belief, navigator): make_planner(..., env=...)"
                             "; uwloc eval and rollout pass it")
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self._batch = ScheduleBatch(price, 1, risks)
        self._batch.bind([self.env])
        self.core = self._batch.core
        self.name = name or self._batch.name

    def reset(self, seed: int | None = None) -> None:
        self._batch.reset([0], [seed])

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        return int(self._batch.act([0], np.asarray(obs)[None], [info])[0])

    def batch(self, n: int) -> ScheduleBatch:
        """This schedule for ``n`` envs (bound by :func:`~uwloc.planners.episode.run_batched`),
        its route table shared: the gaps of envs that fix at the same step planned in one
        batched prediction, the episodes this planner plays alone (tested)."""
        return ScheduleBatch(self.core.price, n, self.core.risks, self.name)


class ScheduleBatch:
    """``n`` schedules at one price over a vector env's envs (:meth:`bind`), those that have
    just fixed planned in one batched prediction: the calibration's imagined episodes."""

    def __init__(self, price: float, n: int, risks: RouteRisks | None = None,
                 name: str = "") -> None:
        self.core = ScheduleCore(price, risks)
        self.name, self.n = name or f"sched:price={price:g}", n
        self.envs: list[Any] = []
        self._left = np.zeros(n, dtype=np.int64)
        self._plan = np.ones(n, dtype=bool)

    def bind(self, envs: Sequence[Any]) -> None:
        self.envs = list(envs)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        self._plan[list(slots)] = True

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        if not self.envs:
            raise UwlocError("ScheduleBatch.act before bind(envs)")
        index = list(slots)
        planning = [k for k in index if self._plan[k]]
        if planning:
            self._left[planning] = self.core.gaps([self.envs[k] for k in planning])
            self._plan[planning] = False
        actions = np.where(self._left[index] <= 0, LOCALIZE, MOVE).astype(np.int64)
        self._plan[index] |= actions == LOCALIZE
        self._left[index] -= 1
        return actions


def schedule_batches() -> Callable[[float, int], ScheduleBatch]:
    """``(price, n) -> ScheduleBatch``, every price sharing one route table: the family
    :func:`schedule_curve` plays. Its rows are predicted whole at once: the cheap prices read
    them to the end, and grown a chunk at a time they cost half as much again."""
    risks = RouteRisks(first=HORIZON)
    return lambda price, n: ScheduleBatch(price, n, risks)


def schedule_curve(env_config: Any, tasks: int) -> Any:
    """The schedule's curve over :data:`PRICES` on ``env_config``'s map (cached on disk)."""
    return imagined_curve(env_config, f"sched:h={HORIZON}:v{VERSION}:x{SPREAD}"
                         + (":strat" if STRATIFIED else ""), PRICES, schedule_batches(), tasks)


SCHED_KEYS = (*CALIBRATION_KEYS, "price", "vs")


@register("sched")
def _sched(arg: str | None, ctx: dict[str, Any]) -> Any:
    """``sched[:c=C,margin=M,over=O,tasks=K,fit=max|iso,mix=0|1,vs=ctp]``: the schedule at the
    price its own map's imagined episodes give for budget C (the run's ``--c-hat``, else 0.4;
    between two grid prices, one read between them, or the two mixed episode by episode with
    ``mix=1``), aimed :data:`SCHED_MARGIN` below C (:data:`SCHED_OVER` above the floor where
    C is infeasible) unless ``margin`` (``over``) says otherwise; with ``vs=ctp``, the
    calibrated threshold instead (at the same aim) where its imagined curve needs fewer
    localizations at the target (both curves on the same private tasks, no judged episode).
    ``sched:price=P``: at price P."""
    where = f"planner sched:{arg or ''}"
    kwargs = parse_kwargs(arg, where)
    unknown = sorted(set(kwargs) - set(SCHED_KEYS))
    if unknown:
        raise UwlocError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(SCHED_KEYS)})")
    name = "sched" if arg is None else f"sched:{arg}"
    if "price" in kwargs:
        if set(kwargs) != {"price"}:
            raise UwlocError(f"{where}: price plays a price as given; it takes no other key")
        return Schedule(ctx.get("env"), kwarg_number(kwargs, "price", where), name)
    versus = kwargs.pop("vs", None)
    if versus not in (None, "ctp"):
        raise UwlocError(f"{where}: vs takes ctp (the calibrated threshold), got {versus!r}")
    spec = parse_calibration(kwargs, where, SCHED_MARGIN, SCHED_OVER)
    c = spec.c if spec.c is not None else check_budget(float(ctx.get("c_hat") or 0.4), where)
    config = ctx.get("env_config")
    curve = schedule_curve(config, spec.tasks)
    target = curve.target(c, spec.margin, spec.over)
    if versus is not None:
        tp = threshold_curve(config, spec.tasks)
        theirs = tp.target(c, spec.margin, spec.over)
        # where c_hat is infeasible the two aim above their own floors: the lower aim wins
        if (theirs < target if theirs != target
                else at_target(tp, theirs, spec.fit) < at_target(curve, target, spec.fit)):
            return calibrated_planner(tp, theirs, spec, Threshold, name)
    risks = RouteRisks()  # the two prices of a mixture share one route table
    return calibrated_planner(curve, target, spec,
                              lambda price: Schedule(ctx.get("env"), price, name, risks), name)


def at_target(curve: Any, target: float, fit: str) -> float:
    """The localizations of ``curve``'s knob for ``target``: where the curve reaches it, else
    at the end knob :meth:`Curve.knob_for` then returns."""
    reached = curve.localizations_at(target, fit)
    if reached is not None:
        return reached
    below = target < curve.rising(fit)[0]  # the most cautious knob, else the least
    return float(curve.localizations[0 if below else -1])
