"""Risk-threshold sweep: one RiskRL policy trained per c_hat in {0.1, ..., 0.5} with
`uwloc train --algo riskrl --risk C`, each evaluated on fresh seeds against its own c_hat
(the paper's Section V-E). Policies already trained under OUT/runs are reused.

    python scripts/exp_risk_sweep.py --episodes 100 --train-args "--minutes 20"
    python scripts/exp_risk_sweep.py --checkpoints 0.1=runs/a/best.pt,0.2=runs/b/best.pt,...
    python scripts/exp_risk_sweep.py --budget-spec "riskrl:c={c}"   # one policy, no training
"""

import shlex

from uwloc.commands import script_args as sa
from uwloc.errors import UwlocError
from uwloc.eval import experiments


def checkpoints(text: str | None) -> dict[float, str]:
    out = {}
    for item in (text or "").split(","):
        if item.strip():
            c, sep, path = item.partition("=")
            try:
                out[float(c)] = path.strip()
            except ValueError:
                raise UwlocError(f"--checkpoints: {item!r} must read C_HAT=PATH") from None
            if not sep:
                raise UwlocError(f"--checkpoints: {item!r} must read C_HAT=PATH")
    return out


if __name__ == "__main__":
    parser = sa.experiment_parser(__doc__, "results/paper/risk_sweep", 100, planners=None)
    parser.add_argument("--levels", default="0.1,0.2,0.3,0.4,0.5", help="c_hat values")
    parser.add_argument("--train-args", default="", help="extra `uwloc train` arguments")
    parser.add_argument("--checkpoints", default=None, help="C_HAT=PATH,... already trained")
    parser.add_argument("--budget-spec", default=None,
                        help="one budget-conditioned planner for every c_hat, a template with "
                             "{c}, e.g. riskrl:c={c} (no training)")
    args = parser.parse_args()
    levels = tuple(float(v) for v in args.levels.split(","))
    given = checkpoints(args.checkpoints)
    if args.budget_spec:
        given = {c: args.budget_spec.format(c=f"{c:g}") for c in levels} | given
    sa.script_main(lambda: sa.show(experiments.risk_sweep(
        sa.options(args), args.episodes, levels, given, shlex.split(args.train_args),
        seed=args.seed, **sa.env(args))))
