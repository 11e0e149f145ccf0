"""Does a threshold on what a fix buys beat the threshold on ``p_hat``, at matched failure?

    python scripts/exp_gain_threshold.py --maps gen:1001,gen:1003,gen:1006
    python scripts/exp_gain_threshold.py --rule lookahead --horizons 1,2,5 --maps gen:1001
    python scripts/exp_gain_threshold.py --rule pacing --budgets 0.2,0.4 --maps gen:1001
    python scripts/exp_gain_threshold.py --rule schedule --maps gen:1006 [--verbose]
                                         [--at-targets [--own-tasks] [--fresh-tasks 400]]

Two rules, each localizing when what a fix would buy exceeds its knob, never twice in a row:

- ``gain`` (default): ``p_hat`` minus the next move's fix risk (the ``p_hat`` a fresh, exact
  fix would leave before it: the route's floor for that move, ``uwloc.estimation.lookahead``).
  It skips the fixes that buy little, where a passage is risky from any start.
- ``lookahead``: the predicted ``p_hat`` of the next H moves, summed, for the belief as it is
  (propagated by the robot's own filter along the planned path, conditioned on surviving each
  move) minus the same for a fix now (the belief collapsed at its mean, the path replanned
  from there). A fix before a long passage then counts for every move of it, one before a
  single narrow move for that move only. H = 1 is the gain rule with the fix taken at the
  belief mean instead of the route's waypoint.

``schedule``: the ``sched`` planner (``uwloc.planners.schedule``) over its prices of failure,
which plans where to fix rather than thresholding anything; its curve is the one ``sched:c=C``
calibrates on (cached).

And, for scale, ``pacing``: the budget-pacing baseline ``bp:K,c=C`` over its share K, one
curve per budget C (the baseline that most often has fewer fixes than the calibrated
threshold in the validation cells, BENCHMARKS.md).

All are played on the calibration's imagined episodes (the same 200 private tasks per knob,
the robot's own noise model: ``uwloc.planners.calibration``; the threshold's curve is that
module's, cached), and their localizations compared where their monotone failure curves reach
the same failure, as ``scripts/bench_frontier.py`` compares learned policies. The rules read
what no planner reads (the env's route floor per move; its belief and navigator), so their
planner batches read the vector env's envs. The lookahead's scratch beliefs draw from
generators of their own (seeded by env and step), never the real ones.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from uwloc.estimation.particle_filter import advance, assess
from uwloc.planners import calibration
from uwloc.planners.base import LOCALIZE, MOVE, PlannerBatch, Replicas
from uwloc.planners.episode import run_batched
from uwloc.planners.heuristics import BudgetPacing
from uwloc.planners.schedule import schedule_batches, schedule_curve
from uwloc.sim.env import LocalizeEnv, make_config
from uwloc.sim.vector_env import LocalizeVectorEnv

GAINS = (0.0, 0.0005, 0.001, 0.002, 0.003, 0.004, 0.006, 0.008, 0.011, 0.015, 0.02, 0.027,
         0.036, 0.05, 0.07, 0.1)
# the lookahead's gains are sums over up to H moves: a grid reaching further
LOOKAHEAD_GAINS = (0.0, 0.001, 0.002, 0.004, 0.006, 0.01, 0.015, 0.02, 0.03, 0.04, 0.06, 0.08,
                   0.11, 0.15, 0.2, 0.3, 0.5)
PACING_SHARES = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)

Gain = Callable[[list[LocalizeEnv], np.ndarray], np.ndarray]  # (envs, their p_hat) -> gain


class GainRule:
    """Localize when ``gain`` exceeds ``knob`` (never twice in a row), as a planner batch
    over ``venv``'s envs (the gain reads them)."""

    def __init__(self, venv: LocalizeVectorEnv, knob: float, gain: Gain, label: str) -> None:
        self.venv, self.knob, self.gain = venv, knob, gain
        self.name, self.n = f"{label}:{knob:g}", venv.num_envs
        self._last = np.zeros(self.n, dtype=np.int64)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        self._last[list(slots)] = MOVE

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        index = list(slots)
        free = [j for j, k in enumerate(index) if self._last[k] != LOCALIZE]
        actions = np.full(len(index), MOVE, dtype=np.int64)
        if free:
            gain = self.gain([self.venv.envs[index[j]] for j in free], obs[free, 0])
            actions[free] = np.where(gain > self.knob, LOCALIZE, MOVE)
        self._last[index] = actions
        return actions


def route_gain(envs: list[LocalizeEnv], p_hat: np.ndarray) -> np.ndarray:
    """``p_hat`` minus the next move's fix risk (its route floor)."""
    return p_hat - np.array([env.next_fix_risk for env in envs])


def predicted_risk(envs: Sequence[LocalizeEnv], fix_now: bool, horizon: int) -> np.ndarray:
    """Summed ``p_hat`` of each env's next ``horizon`` moves along its path, and the final
    approach where the path ends first (the navigator's rule: straight for the goal from the
    belief mean when within a step), for the belief as it is or (``fix_now``) collapsed at
    its mean with the path replanned from there; each belief conditioned on surviving each
    move, all envs' beliefs in one batched call per move."""
    beliefs, paths = [], []
    for e, env in enumerate(envs):
        b, nav = env.belief, env.navigator
        rng = np.random.default_rng((e, env.steps, int(fix_now)))
        s = b.fork(rng)
        if fix_now:
            mean = b.mean.copy()
            s.reset(mean, rng)  # an exact fix at the mean: every particle there
            assert nav.route is not None
            paths.append(np.diff(nav.planner.path(nav.route, mean)[: horizon + 1], axis=0))
        elif env._command[1]:  # on the final approach already
            paths.append(np.zeros((0, 2)))
        else:
            paths.append(np.diff(nav.waypoints[nav.index : nav.index + horizon + 1], axis=0))
        beliefs.append(s)
    goals = [env.goal for env in envs]
    total = np.zeros(len(envs))
    ended = np.zeros(len(envs), dtype=bool)
    step = envs[0].navigator.step
    for k in range(horizon):
        live, us, finals = [], [], []
        for e in range(len(envs)):
            if ended[e]:
                continue
            if k < len(paths[e]):
                live.append(e)
                us.append(paths[e][k])
                finals.append(False)
                continue
            ended[e] = True  # the path is used up: the final approach, if within a step
            to_goal = goals[e].position - beliefs[e].mean
            if np.hypot(*to_goal) <= step:
                live.append(e)
                us.append(to_goal)
                finals.append(True)
        if not live:
            break
        bs, gs = [beliefs[e] for e in live], [goals[e] for e in live]
        total[live] += assess(bs, us, gs, finals)
        if k + 1 < horizon:
            advance(bs, us, gs, [True] * len(live))
    return total


def lookahead_gain(horizon: int) -> Gain:
    def gain(envs: list[LocalizeEnv], p_hat: np.ndarray) -> np.ndarray:
        return predicted_risk(envs, False, horizon) - predicted_risk(envs, True, horizon)
    return gain


def rule_curve(venv: LocalizeVectorEnv, knobs: Sequence[float],
               batch_of: Callable[[float], PlannerBatch], label: str,
               seeds: list[int]) -> calibration.Curve:
    """The rule's mean failure and localizations per knob, one episode per seed."""
    rows = []
    for knob in tqdm(knobs, desc=label, leave=False, disable=not sys.stderr.isatty()):
        results = run_batched(venv, batch_of(knob), seeds)
        rows.append((np.mean([bool(r.failure) for r in results]),
                     np.mean([r.localizations for r in results])))
    return calibration.Curve(np.array(knobs), np.array([f for f, _ in rows]),
                             np.array([n for _, n in rows]), np.zeros(len(knobs)), len(seeds))


def raw_minus_target(curve: calibration.Curve, c_hat: float) -> float:
    """The curve's own failure (linear between knobs) at the knob calibration picks for
    ``c_hat`` (default margin and over), minus the target it aims for: zero where the
    monotone fit reads the curve as it is."""
    target = curve.target(c_hat, calibration.CALIBRATION_MARGIN, calibration.CALIBRATION_OVER)
    knob = curve.knob_for(target)
    order = np.argsort(curve.knobs)
    return float(np.interp(knob, curve.knobs[order], curve.failure[order])) - target


FRESH_SEED = calibration.CALIBRATION_SEED + 100_000  # other private tasks, never judged
BUDGETS = (0.1, 0.2, 0.3, 0.4)  # the c_hat of --at-targets


def replayed_minus_target(config: Any, curve: calibration.Curve,
                          batch_of: Callable[[float, int], PlannerBatch],
                          tasks: int, first_seed: int = FRESH_SEED) -> list[float]:
    """The knobs ``curve`` reads for :data:`BUDGETS` (one knob, linearly between grid knobs:
    ``mix=0``), its family ``batch_of`` replayed at them on ``tasks`` private tasks from
    ``first_seed``: their failure minus the target. On tasks it was not read on, the
    calibration's own sampling error; on its own tasks (``CALIBRATION_SEED``), the reading's
    error alone."""
    margin, over = calibration.CALIBRATION_MARGIN, calibration.CALIBRATION_OVER
    targets = [curve.target(c, margin, over) for c in BUDGETS]
    fresh = calibration.play_knobs(calibration.robot_model(config),
                                   [curve.knob_for(t) for t in targets], batch_of, tasks,
                                   first_seed)
    return [float(f - t) for f, t in zip(fresh.failure, targets, strict=True)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="gen:1001,gen:1003,gen:1006")
    p.add_argument("--rule", choices=("gain", "lookahead", "pacing", "schedule"),
                   default="gain")
    p.add_argument("--horizons", default="1", help="the lookahead's H, comma-separated")
    p.add_argument("--budgets", default="0.2,0.4", help="pacing's budgets C, comma-separated")
    p.add_argument("--failures", default="0.15,0.2,0.25,0.3,0.35,0.4,0.5")
    p.add_argument("--verbose", action="store_true", help="print each knob's point")
    p.add_argument("--fresh-tasks", type=int, default=0,
                   help="with --at-targets: replay each curve's picked knobs on this many "
                        "other private tasks (seeds from 2**41 + 100000) in the robot's model")
    p.add_argument("--own-tasks", action="store_true",
                   help="with --at-targets: replay each curve's read knobs on its own 200 "
                        "tasks (the linear reading's error, no sampling error)")
    p.add_argument("--at-targets", action="store_true",
                   help="per budget 0.1-0.4: each curve's raw failure at the knob its "
                        "calibration picks, minus the target (does the monotone fit err?)")
    args = p.parse_args()
    if (args.fresh_tasks or args.own_tasks) and not (args.at_targets
                                                     and args.rule == "schedule"):
        p.error("--fresh-tasks and --own-tasks replay the threshold's and the schedule's "
                "knobs: they need --at-targets and --rule schedule")
    failures = [float(f) for f in args.failures.split(",")]
    seeds = [calibration.CALIBRATION_SEED + k for k in range(calibration.CALIBRATION_TASKS)]
    n = calibration.CALIBRATION_ENVS

    def gain_rule(venv: LocalizeVectorEnv, gain: Gain,
                  label: str) -> Callable[[float], PlannerBatch]:
        return lambda knob: GainRule(venv, knob, gain, label)

    def rules(venv: LocalizeVectorEnv) -> list[tuple[str, Sequence[float],
                                                     Callable[[float], PlannerBatch]]]:
        if args.rule == "gain":
            return [("gain", GAINS, gain_rule(venv, route_gain, "gain"))]
        if args.rule == "lookahead":
            return [(f"lookahead h={h}", LOOKAHEAD_GAINS,
                     gain_rule(venv, lookahead_gain(int(h)), f"lookahead h={h}"))
                    for h in args.horizons.split(",")]
        return [(f"pacing c={c}", PACING_SHARES,
                 lambda k, c=float(c): Replicas([BudgetPacing(k, c) for _ in range(n)]))
                for c in args.budgets.split(",")]

    ratios: dict[str, list[float]] = {}
    for name in args.maps.split(","):
        config = make_config(map=name)
        tp = calibration.threshold_curve(config)
        model = calibration.robot_model(config)
        venv = LocalizeVectorEnv.of([LocalizeEnv(model) for _ in range(n)])
        curves = ([("schedule", schedule_curve(config, len(seeds)))]  # its own, cached
                  if args.rule == "schedule" else
                  [(label, rule_curve(venv, knobs, batch_of, f"{name} {label}", seeds))
                   for label, knobs, batch_of in rules(venv)])
        if args.at_targets:  # with --rule schedule (--fresh-tasks): both families known
            families = {"threshold": calibration.threshold_batch, "schedule": schedule_batches()}
            for label, curve in (("threshold", tp), *curves):
                print(f"{name:10s} {label} raw failure - target at c_hat 0.1-0.4: "
                      + " ".join(f"{raw_minus_target(curve, c):+.3f}" for c in BUDGETS))
                if args.own_tasks:
                    print(f"{name:10s} {label} on its own {len(seeds)} tasks, failure - "
                          "target at c_hat 0.1-0.4: " + " ".join(
                              f"{f:+.3f}" for f in replayed_minus_target(
                                  config, curve, families[label], len(seeds),
                                  calibration.CALIBRATION_SEED)), flush=True)
                if args.fresh_tasks:
                    print(f"{name:10s} {label} on {args.fresh_tasks} fresh tasks, failure - "
                          "target at c_hat 0.1-0.4: " + " ".join(
                              f"{f:+.3f}" for f in replayed_minus_target(
                                  config, curve, families[label], args.fresh_tasks)),
                          flush=True)
        for label, curve in curves:
            if args.verbose:
                for knob, f, n_loc in zip(curve.knobs, curve.failure, curve.localizations,
                                          strict=True):
                    print(f"  {label} {knob:g}: failure {f:.3f}, localizations {n_loc:.1f} "
                          f"(threshold at that failure: {tp.localizations_at(f)})")
            for f, a, b in tp.matched(curve, failures):
                ratios.setdefault(label, []).append(b / a)
                print(f"{name:10s} {label} failure {f:.2f}: threshold {a:5.1f}  rule {b:5.1f}  "
                      f"ratio {b / a:.3f}", flush=True)
        venv.close()
    for label, r in ratios.items():
        if r:
            print(f"{label}: median ratio {np.median(r):.3f} over {len(r)} points "
                  f"(range {min(r):.3f}-{max(r):.3f})")


if __name__ == "__main__":
    main()
