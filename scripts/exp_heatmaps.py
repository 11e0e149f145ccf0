"""Localization heatmaps: where each planner localizes, by belief-mean cell, on one predefined
path per map, 250 runs per planner (the paper's heatmap figure, Section V-C).

    python scripts/exp_heatmaps.py --planners riskrl,baserl --episodes 250
"""

from uwloc.commands import script_args as sa
from uwloc.eval import experiments

if __name__ == "__main__":
    parser = sa.experiment_parser(__doc__, "results/paper/heatmaps", 250,
                                  planners="riskrl,baserl,tp:0.02")
    parser.add_argument("--path-seed", type=int, default=0,
                        help="harbours: the seed whose drawn start and goal fix the path")
    args = parser.parse_args()
    sa.script_main(lambda: sa.show(experiments.heatmaps(
        sa.planners(args), sa.options(args), args.episodes, path_seed=args.path_seed,
        seed=args.seed, c_hat=args.c_hat, **sa.env(args))))
