"""Model mismatch on train: the world's motion or fix noise changes while the filter keeps its
default model (80/10/10 motion, exact fixes), beside the matched filter at each level: the
paper's claim that RiskRL needs no exact noise model.

    python scripts/exp_model_mismatch.py --planners riskrl,m3xl --episodes 100
"""

from uwloc.commands import script_args as sa
from uwloc.eval import experiments

if __name__ == "__main__":
    args = sa.experiment_parser(__doc__, "results/paper/model_mismatch", 100,
                                planners="riskrl,m3xl").parse_args()
    sa.script_main(lambda: sa.show(experiments.model_mismatch(
        sa.planners(args), sa.options(args), args.episodes, seed=args.seed, c_hat=args.c_hat,
        **sa.env(args))))
