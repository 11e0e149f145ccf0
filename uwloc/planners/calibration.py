"""A planner's knob set on its own map, in its own model: ``ctp:c=0.2`` and ``calibrate=map``.

A map's chance constraint bounds the mean failure over the tasks it poses, and the cheapest way
to meet it with one knob (a threshold on ``p_hat``, the RL policy's threshold on P(localize)) is
the knob whose mean failure over those tasks is the budget: a Lagrangian with one multiplier for
the map, where a budget kept per episode pays for the hard routes fix by fix. The knob is found
without any episode that will be judged: the robot plays its own map in imagination, on
private task seeds (:data:`CALIBRATION_SEED`, far from any seed evaluation or training uses),
with the world's noise replaced by the noise its filter assumes (:func:`robot_model`), so the
failures it counts are the ones its own model predicts. Under a mismatched model the knob is
off by what the model gets wrong, as it should be.

For each knob on a grid the robot plays the same :data:`CALIBRATION_TASKS` tasks and counts
failures; the curve is made monotone (a running maximum: a higher threshold never fails less)
and the knob read off where it crosses the target, linearly between grid points. The target is
``max(c_hat - margin, floor + over)``: ``margin`` absorbs the calibration's own sampling error
and the judge's; ``floor`` is the curve's failure at its most cautious knob (a fix before every
move that risks anything), so where c_hat is infeasible the planner aims ``over`` above the
floor: the closest it gets, taking the fixes that buy no safety (the curve is flat near its
floor on such maps) back. No margin applies there: the judge's floor is measured on the same
episodes as the planner's failure, and the two move together. Curves are cached on disk per
map, model and grid (:func:`uwloc.cache.cache_dir`), so workers and later runs read them
instead of replaying.

This is the split's premise (:mod:`uwloc.planners.budget_split`) taken one step further: a
robot that knows its chart, its mission distribution and its filter's model. One given a single
mission keeps the per-episode budget.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from uwloc.atomic import atomic_write_text
from uwloc.cache import cache_dir, cache_key
from uwloc.errors import UwlocError
from uwloc.planners.base import (
    PlannerBatch,
    Replicas,
    kwarg_fraction,
    kwarg_number,
    parse_kwargs,
    register,
)
from uwloc.planners.heuristics import Threshold
from uwloc.planners.mixture import Mixed
from uwloc.planners.shield import check_budget

CALIBRATION_TASKS = 200  # tasks per knob: a failure rate's standard error about 0.03
CALIBRATION_SEED = 1 << 41  # the private episode seeds: CALIBRATION_SEED + k
# how far below c_hat to aim (default) and how a target between two grid knobs is played:
# chosen together on the validation maps gen:1000-1015 under the judge of the test maps (200
# episodes per cell, seeds 30000..30199: seeds 0..199 are a lucky draw on every map), as the
# pair meeting the most cells on every bar for ctp and the priced policy together, ties to
# the most cells kept (BENCHMARKS.md, issue 16, "The margin and the mixture chosen together")
CALIBRATION_MARGIN = 0.045
# where c_hat is infeasible, how far above the imagined floor to aim (default): chosen again
# on the same validation cells by the same rule from 0, 0.01 and 0.02 (BENCHMARKS.md, issue 16,
# "sched's own margin ..."; 0.01 had been chosen on the lucky seeds 0..199)
CALIBRATION_OVER = 0.02
CALIBRATION_ENVS = 16  # envs played side by side in the imagined episodes
# the threshold planner's grid: 0 (a fix before every move that risks anything) to 0.12
THRESHOLDS = (0.0, 0.001, 0.002, 0.003, 0.004, 0.006, 0.008, 0.011, 0.015, 0.02, 0.027,
              0.036, 0.05, 0.07, 0.1)
FITS = ("max", "iso")  # how a curve is made monotone (Curve.rising)
# a target between two grid knobs: one knob read linearly between them (default), or the
# two mixed episode by episode (mix=1; BENCHMARKS.md, "Two knobs mixed"): chosen with the
# margin above
MIX = False
CURVE_VERSION = "1"  # bump when the env's episodes change: a curve is played episodes


@dataclass(frozen=True)
class Curve:
    """Mean outcomes of the imagined episodes per knob, the knobs ordered from the most
    cautious (fewest failures) to the least."""

    knobs: np.ndarray
    failure: np.ndarray
    localizations: np.ndarray
    ledger: np.ndarray  # mean risk_spent: the filter's own prediction of the failure
    tasks: int

    @property
    def floor(self) -> float:
        """The failure at the most cautious knob."""
        return float(self.failure[0])

    def target(self, c_hat: float, margin: float, over: float) -> float:
        """The mean failure to aim for: ``max(c_hat - margin, floor + over)``."""
        return max(c_hat - margin, self.floor + over)

    def rising(self, fit: str = "max") -> np.ndarray:
        """The failure made monotone in the knob: ``max``, its running maximum (never below
        a knob's own sample: errs towards caution); ``iso``, the least-squares increasing
        fit (isotonic regression: a noisy dip is averaged with its neighbours, not raised)."""
        if fit == "max":
            return np.maximum.accumulate(self.failure)
        if fit == "iso":
            from scipy.optimize import isotonic_regression

            return np.asarray(isotonic_regression(self.failure).x)
        raise UwlocError(f"curve fit must be one of {', '.join(FITS)}, got {fit!r}")

    def knob_for(self, target: float, fit: str = "max") -> float:
        """The knob whose monotone failure (:meth:`rising`) meets ``target``: the least
        cautious grid knob at or below it, and between that and the next one linearly where
        the curve crosses it."""
        cautious, next_knob, t = self.mixture_for(target, fit)
        return float(cautious + t * (next_knob - cautious))

    def mixture_for(self, target: float, fit: str = "max") -> tuple[float, float, float]:
        """The two neighbouring grid knobs whose monotone failure brackets ``target`` (the
        more cautious first) and the share of episodes the second plays so that the mixture
        fails ``target`` on average over the curve's tasks (:mod:`uwloc.planners.mixture`):
        :meth:`knob_for`'s reading, played as it reads. Share 0 where one knob meets the
        target, or where the curve does not reach it (its end knob)."""
        rising = self.rising(fit)
        if target < rising[0]:
            return float(self.knobs[0]), float(self.knobs[0]), 0.0
        j = int(np.searchsorted(rising, target, side="right")) - 1  # rising[j] <= target
        if j >= len(self.knobs) - 1:
            return float(self.knobs[-1]), float(self.knobs[-1]), 0.0
        lo, hi = rising[j], rising[j + 1]
        share = 0.0 if hi <= lo else float((target - lo) / (hi - lo))
        return float(self.knobs[j]), float(self.knobs[j + 1]), share

    def localizations_at(self, failure: float, fit: str = "max") -> float | None:
        """The localizations where the monotone failure (:meth:`rising` by ``fit``) reads
        ``failure`` (None: the curve does not reach it): how curves of different planners are
        compared at matched failure (``scripts/bench_frontier.py``). Where the running maximum
        holds a value over several knobs (a dip of sampling noise), that value is read at the
        first of them."""
        rising = self.rising(fit)
        if not rising[0] <= failure <= rising[-1]:
            return None
        order = rising + np.arange(len(rising)) * 1e-12  # strictly rising, for np.interp
        return float(np.interp(failure, order, self.localizations))

    def matched(self, other: Curve, failures: Sequence[float],
                ) -> list[tuple[float, float, float]]:
        """``(failure, this curve's localizations, other's)`` at each of ``failures`` that
        both curves reach, where this curve's count is positive: the points at which scripts
        compare planners at matched failure (``scripts/bench_frontier.py``)."""
        out = []
        for f in failures:
            a, b = self.localizations_at(f), other.localizations_at(f)
            if a is not None and b is not None and a > 0:
                out.append((float(f), a, b))
        return out

    def to_json(self) -> str:
        return json.dumps({"knobs": self.knobs.tolist(), "failure": self.failure.tolist(),
                           "localizations": self.localizations.tolist(),
                           "ledger": self.ledger.tolist(), "tasks": self.tasks})

    @classmethod
    def from_json(cls, text: str) -> Curve:
        d = json.loads(text)
        return cls(np.array(d["knobs"]), np.array(d["failure"]), np.array(d["localizations"]),
                   np.array(d["ledger"]), int(d["tasks"]))


def robot_model(env_config: Any) -> Any:
    """``env_config`` with the world's noise replaced by the noise its filter assumes: the
    world as the robot imagines it."""
    from uwloc.sim.env import make_config

    return make_config(env_config, world_motion=env_config.assumed_motion,
                       world_fix=env_config.assumed_fix, filter_motion=None, filter_fix=None)


# planner families that calibrate per map when built (minutes a map for sched, then cached)
CALIBRATING = ("ctp", "sched")


def calibrates(spec: str) -> bool:
    """Does ``spec`` read a curve of its map's imagined episodes when it is built (``ctp``,
    ``sched``, an RL spec with ``calibrate=map``)?"""
    return spec.partition(":")[0].strip().lower() in CALIBRATING or "calibrate=" in spec


def imagined_curve(env_config: Any, label: str, knobs: Sequence[float],
                   batch_of: Callable[[float, int], PlannerBatch],
                   tasks: int = CALIBRATION_TASKS) -> Curve:
    """The :class:`Curve` of the planner family ``batch_of(knob, n)`` (``label`` names it in
    the cache key) on ``env_config``'s map in the robot's model, cached on disk. A batch that
    reads its envs has ``bind(envs)``, called with the imagined episodes' envs."""
    from uwloc.config import to_dict

    if env_config is None:
        raise UwlocError("calibration needs the env config of the map it plays (make_planner("
                         "..., env_config=...)); uwloc eval and rollout pass it")
    if tasks < 1:
        raise UwlocError(f"calibration needs at least one task, got {tasks}")
    model = robot_model(env_config)
    key = cache_key(kind="calibration", version=CURVE_VERSION, env=to_dict(model),
                    planner=label, knobs=[float(k) for k in knobs], tasks=tasks,
                    seed=CALIBRATION_SEED)
    path = cache_dir() / "calibration" / f"{key}.json"
    if path.is_file():
        return Curve.from_json(path.read_text())
    # off a terminal (headless runs, logs) the progress bar is off: say what the wait is
    quiet = not sys.stderr.isatty()
    if quiet:
        print(f"calibrating {label.partition(':')[0]} on {model.map}: {len(knobs)} knobs x "
              f"{tasks} private tasks, once per map (cached in {path.parent})",
              file=sys.stderr, flush=True)
    tic = time.perf_counter()
    curve = play_knobs(model, knobs, batch_of, tasks)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, curve.to_json())
    if quiet:
        print(f"calibrated {label.partition(':')[0]} on {model.map} in "
              f"{time.perf_counter() - tic:.0f} s", file=sys.stderr, flush=True)
    return curve


def play_knobs(model: Any, knobs: Sequence[float],
               batch_of: Callable[[float, int], PlannerBatch], tasks: int,
               first_seed: int = CALIBRATION_SEED) -> Curve:
    """The uncached :class:`Curve` of ``batch_of`` over ``knobs`` on ``model``'s map: ``tasks``
    episodes per knob, seeds ``first_seed + k`` (other private seeds check a curve's knobs on
    tasks it was not read on)."""
    from uwloc.planners.episode import run_batched
    from uwloc.sim.env import LocalizeEnv
    from uwloc.sim.vector_env import LocalizeVectorEnv

    n = min(CALIBRATION_ENVS, tasks)
    venv = LocalizeVectorEnv.of([LocalizeEnv(model) for _ in range(n)])
    seeds = [first_seed + k for k in range(tasks)]
    rows = []
    bar = tqdm(knobs, desc=f"calibrating on {model.map}", unit="knob", leave=False,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    try:
        for knob in bar:
            results = run_batched(venv, batch_of(float(knob), n), seeds)  # (binds sched's)
            rows.append((np.mean([bool(r.failure) for r in results]),
                         np.mean([r.localizations for r in results]),
                         np.mean([r.risk_spent for r in results])))
    finally:
        bar.close()
        venv.close()
    failure, locs, ledger = (np.array(col, dtype=np.float64) for col in zip(*rows, strict=True))
    return Curve(np.array(knobs, dtype=np.float64), failure, locs, ledger, tasks)


def threshold_batch(threshold: float, n: int) -> Replicas:
    """``n`` threshold planners at ``threshold``: the family :func:`threshold_curve` plays."""
    return Replicas([Threshold(threshold) for _ in range(n)])


def threshold_curve(env_config: Any, tasks: int = CALIBRATION_TASKS) -> Curve:
    """The threshold planner's curve over :data:`THRESHOLDS` on ``env_config``'s map."""
    return imagined_curve(env_config, "tp", THRESHOLDS, threshold_batch, tasks)


@dataclass(frozen=True)
class CalibrationSpec:
    """The keys every calibrated spec shares."""

    c: float | None
    margin: float
    over: float
    tasks: int
    fit: str = "max"  # how the curve is made monotone (Curve.rising)
    mix: bool = MIX  # the two grid knobs mixed, or one read between them (calibrated_planner)


CALIBRATION_KEYS = ("c", "margin", "over", "tasks", "fit", "mix")


def parse_calibration(kwargs: dict[str, str], where: str, margin: float = CALIBRATION_MARGIN,
                      over: float = CALIBRATION_OVER) -> CalibrationSpec:
    """``c``, ``margin``, ``over``, ``tasks``, ``fit`` and ``mix`` from spec keywords, each
    range-checked; ``margin`` and ``over`` where the spec has none (``sched`` passes its own,
    chosen apart)."""
    def fraction(key: str, default: float) -> float:
        return kwarg_fraction(kwargs, key, where) if key in kwargs else default

    c = None if "c" not in kwargs else check_budget(kwarg_number(kwargs, "c", where), where)
    margin, over = fraction("margin", margin), fraction("over", over)
    tasks = parse_tasks(kwargs, where) if "tasks" in kwargs else CALIBRATION_TASKS
    fit = kwargs.get("fit", "max")
    if fit not in FITS:
        raise UwlocError(f"{where}: fit must be one of {', '.join(FITS)}, got {fit!r}")
    return CalibrationSpec(c, margin, over, tasks, fit, parse_mix(kwargs, where))


def calibrated_planner(curve: Curve, target: float, spec: CalibrationSpec,
                       make: Callable[[float], Any], name: str) -> Any:
    """``make(knob)`` for ``target`` on ``curve``: with ``spec.mix`` the two grid knobs that
    bracket it mixed episode by episode (:class:`~uwloc.planners.mixture.Mixed`: on average
    over the curve's tasks it fails the target and fixes what the curve reads there), else
    the one knob read linearly between them."""
    if spec.mix:
        cautious, bolder, share = curve.mixture_for(target, spec.fit)
        planner = (make(cautious) if share == 0.0
                   else Mixed(make(cautious), make(bolder), share, name))
    else:
        planner = make(curve.knob_for(target, spec.fit))
    planner.name = name
    return planner


def parse_mix(kwargs: dict[str, str], where: str) -> bool:
    """The ``mix`` keyword of a calibrated spec (0 or 1; absent: :data:`MIX`)."""
    mix = kwargs.get("mix", "1" if MIX else "0")
    if mix not in ("0", "1"):
        raise UwlocError(f"{where}: mix must be 0 or 1, got {mix!r}")
    return mix == "1"


def parse_tasks(kwargs: dict[str, str], where: str) -> int:
    """The ``tasks`` keyword of a calibrated spec: a positive integer."""
    tasks = kwarg_number(kwargs, "tasks", where)
    if tasks != int(tasks) or tasks < 1:
        raise UwlocError(f"{where}: tasks must be a positive integer, got {kwargs['tasks']!r}")
    return int(tasks)


@register("ctp")
def _ctp(arg: str | None, ctx: dict[str, Any]) -> Any:
    """``ctp[:c=C,margin=M,over=O,tasks=K,fit=max|iso,mix=0|1]``: the threshold planner at the
    threshold its own map's imagined episodes give for budget C (the run's ``--c-hat``, else
    0.4), the curve made monotone by ``fit`` (:meth:`Curve.rising`); between two grid
    thresholds, one read between them (the default) or the two mixed episode by episode
    (``mix=1``)."""
    where = f"planner ctp:{arg or ''}"
    kwargs = parse_kwargs(arg, where)
    unknown = sorted(set(kwargs) - set(CALIBRATION_KEYS))
    if unknown:
        raise UwlocError(f"{where}: unknown key {unknown[0]!r} (keys: "
                         f"{', '.join(CALIBRATION_KEYS)})")
    spec = parse_calibration(kwargs, where)
    c = spec.c if spec.c is not None else check_budget(float(ctx.get("c_hat") or 0.4), where)
    curve = threshold_curve(ctx.get("env_config"), spec.tasks)
    return calibrated_planner(curve, curve.target(c, spec.margin, spec.over), spec, Threshold,
                              "ctp" if arg is None else f"ctp:{arg}")
