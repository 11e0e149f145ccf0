"""Do learned policies fix more wisely than a threshold? Localizations at matched failure.

    python scripts/bench_frontier.py --policy riskrl:name=priced --skip 0.002 \\
        --maps gen:1000,gen:1001 [--failures 0.15,0.2,0.3,0.4]

Both planners' imagined curves (``uwloc.planners.calibration``: the same 200 private tasks per
knob, the robot's own noise model) are played or read from the calibration cache: the
threshold planner over its grid, the RL policy over its budget or price inputs. Each curve's
localizations are interpolated at the given failure rates where both curves reach them
(their monotone failure), so the policies are compared without the judge's noise; the script
prints, per map, both counts at each failure and the median ratio over every point.
"""

from __future__ import annotations

import argparse

import numpy as np

from uwloc.planners import calibration
from uwloc.planners.rl_policy import parse_spec, policy_curve, shipped_policy_path
from uwloc.sim.env import make_config


def rl_curve(spec: str, config: object) -> calibration.Curve:
    """The curve of a shipped RL policy's spec (``riskrl:name=priced,skip=0.002``), computed
    (or read) as ``calibrate=map`` does it."""
    algo, _, arg = spec.partition(":")
    s = parse_spec(algo, arg or None)
    return policy_curve(shipped_policy_path(algo, s.name), spec, s.shield, s.skip, s.threshold,
                        config, s.tasks)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="riskrl:name=priced",
                   help="a shipped RL policy's spec, without c (riskrl, riskrl:name=priced)")
    p.add_argument("--skip", type=float, default=None, help="the policy's skip=S")
    p.add_argument("--maps", default=",".join(f"gen:{k}" for k in range(1000, 1008)))
    p.add_argument("--failures", default="0.15,0.2,0.3,0.4")
    args = p.parse_args()
    sep = "," if "=" in args.policy else ":"
    spec = args.policy + ("" if args.skip is None else f"{sep}skip={args.skip:g}")
    failures = [float(f) for f in args.failures.split(",")]
    ratios = []
    for name in args.maps.split(","):
        config = make_config(map=name)
        tp, rl = calibration.threshold_curve(config), rl_curve(spec, config)
        points = {f: (a, b) for f, a, b in tp.matched(rl, failures)}
        cells = [f"{f:g}: " + (f"{points[f][0]:.1f} / {points[f][1]:.1f}" if f in points
                              else "-") for f in failures]
        ratios += [b / a for a, b in points.values() if b]
        print(f"{name}: floor {tp.floor:.3f} / {rl.floor:.3f}; threshold / policy "
              f"localizations at failure " + ", ".join(cells))
    if ratios:
        print(f"{spec}: median localizations against the threshold's at matched failure "
              f"{np.median(ratios):.2f} over {len(ratios)} points")


if __name__ == "__main__":
    main()
