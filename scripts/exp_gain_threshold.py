"""Does a threshold on what a fix buys beat the threshold on ``p_hat``, at matched failure?

    python scripts/exp_gain_threshold.py --maps gen:1001,gen:1003,gen:1006

The gain rule localizes when ``p_hat`` minus the next move's fix risk (the ``p_hat`` a fresh,
exact fix would leave before it: the route's floor for that move,
``uwloc.estimation.lookahead``) exceeds its knob, never twice in a row: it skips the fixes
that buy little, where a passage is risky from any start. Both rules are played on the
calibration's imagined episodes (the same 200 private tasks per knob, the robot's own noise
model: ``uwloc.planners.calibration``; the threshold's curve is that module's, cached), and
their localizations compared where their monotone failure curves reach the same failure, as
``scripts/bench_frontier.py`` compares learned policies. The gain needs the env's route floor
per move, which no planner reads, so its planner batch reads the vector env's envs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from uwloc.planners import calibration
from uwloc.planners.base import LOCALIZE, MOVE
from uwloc.planners.episode import run_batched
from uwloc.sim.env import LocalizeEnv, make_config
from uwloc.sim.vector_env import LocalizeVectorEnv

GAINS = (0.0, 0.0005, 0.001, 0.002, 0.003, 0.004, 0.006, 0.008, 0.011, 0.015, 0.02, 0.027,
         0.036, 0.05, 0.07, 0.1)


class GainRule:
    """The gain rule as a planner batch over ``venv``'s envs (it reads their route floors)."""

    def __init__(self, venv: LocalizeVectorEnv, knob: float) -> None:
        self.venv, self.knob = venv, knob
        self.name, self.n = f"gain:{knob:g}", venv.num_envs
        self._last = np.zeros(self.n, dtype=np.int64)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        self._last[list(slots)] = MOVE

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        index = list(slots)
        gain = obs[:, 0] - np.array([self.venv.envs[k].next_fix_risk for k in index])
        actions = np.where((gain > self.knob) & (self._last[index] != LOCALIZE), LOCALIZE, MOVE)
        self._last[index] = actions
        return actions


def play_gain(venv: LocalizeVectorEnv, knob: float, seeds: list[int]) -> tuple[float, float]:
    """Mean failure and localizations of the gain rule at ``knob`` over one episode per seed."""
    results = run_batched(venv, GainRule(venv, knob), seeds)
    return (float(np.mean([bool(r.failure) for r in results])),
            float(np.mean([r.localizations for r in results])))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="gen:1001,gen:1003,gen:1006")
    p.add_argument("--failures", default="0.15,0.2,0.25,0.3,0.35,0.4,0.5")
    args = p.parse_args()
    failures = [float(f) for f in args.failures.split(",")]
    seeds = [calibration.CALIBRATION_SEED + k for k in range(calibration.CALIBRATION_TASKS)]
    ratios = []
    for name in args.maps.split(","):
        config = make_config(map=name)
        tp = calibration.threshold_curve(config)
        model = calibration.robot_model(config)
        venv = LocalizeVectorEnv.of([LocalizeEnv(model)
                                     for _ in range(calibration.CALIBRATION_ENVS)])
        rows = [play_gain(venv, g, seeds) for g in tqdm(GAINS, desc=name, leave=False,
                                                          disable=not sys.stderr.isatty())]
        venv.close()
        gain = calibration.Curve(np.array(GAINS), np.array([f for f, _ in rows]),
                                 np.array([n for _, n in rows]), np.zeros(len(GAINS)),
                                 len(seeds))
        for f in failures:
            a, b = tp.localizations_at(f), gain.localizations_at(f)
            if a is None or b is None or a <= 0:
                continue
            ratios.append(b / a)
            print(f"{name:10s} failure {f:.2f}: threshold {a:5.1f}  gain {b:5.1f}  "
                  f"ratio {b / a:.3f}")
    if ratios:
        print(f"median ratio {np.median(ratios):.3f} over {len(ratios)} points "
              f"(range {min(ratios):.3f}-{max(ratios):.3f})")


if __name__ == "__main__":
    main()
