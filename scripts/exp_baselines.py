"""Baseline comparison on train, chesapeake and st_thomas: the paper's bar charts of
localizations and success rates per map and planner (Section V-B).

    python scripts/exp_baselines.py --episodes 100 --out results/paper/baselines
"""

from uwloc.commands import script_args as sa
from uwloc.eval import experiments

if __name__ == "__main__":
    args = sa.experiment_parser(__doc__, "results/paper/baselines", 100).parse_args()
    sa.script_main(lambda: sa.show(experiments.baselines(
        sa.planners(args), sa.options(args), args.episodes, seed=args.seed, c_hat=args.c_hat,
        **sa.env(args))))
