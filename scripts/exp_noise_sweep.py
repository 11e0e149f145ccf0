"""Noise sweeps on train for RiskRL at c_hat 0.4 (the paper's Section V-D), world and filter
alike at each level:

- ``--kind transition``: forward probability 0.9 down to 0.5 (drift split evenly left and
  right), exact fixes;
- ``--kind observation``: a fix lands in the true cell with probability 1.0 down to 0.4,
  otherwise in one of the 8 neighbours, default transition noise.

    python scripts/exp_noise_sweep.py --kind transition --planners riskrl --episodes 100
    python scripts/exp_noise_sweep.py --kind observation --planners riskrl --episodes 100
"""

from uwloc.commands import script_args as sa
from uwloc.eval import experiments

if __name__ == "__main__":
    parser = sa.experiment_parser(__doc__, "results/paper/KIND_noise", 100, planners="riskrl")
    parser.add_argument("--kind", choices=("transition", "observation"), required=True)
    parser.add_argument("--levels", default=None, help="comma-separated levels (default: the "
                        "paper's: 0.9,0.8,0.7,0.6,0.5 or 1.0,0.8,0.68,0.6,0.4)")
    args = parser.parse_args()
    args.out = args.out.replace("KIND", args.kind)
    levels = tuple(float(v) for v in args.levels.split(",")) if args.levels else None
    sa.script_main(lambda: sa.show(experiments.noise_sweep(
        args.kind, sa.planners(args), sa.options(args), args.episodes, levels, seed=args.seed,
        c_hat=args.c_hat, **sa.env(args))))
