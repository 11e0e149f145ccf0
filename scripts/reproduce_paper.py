"""Every experiment of the paper (and a few beyond it) with the shipped policies, no training,
then docs/reproduction.md written from the results.

    python scripts/reproduce_paper.py --full    # the report's budget: <= 30 min on 2 cores
    python scripts/reproduce_paper.py --quick   # smoke test: a few minutes on 2 cores
    python scripts/reproduce_paper.py --report-only   # rebuild the page from its summary

Results go to results/paper-full/ (one folder per experiment, summary.json); the figures are
copied to docs/images/repro_*.png, the summary to docs/reproduction.json and the page to
docs/reproduction.md. A --quick run's page is marked as a draft. --only NAME,... reruns some
experiments and updates their sections of the kept summary (same budget only). The planners
that play RiskRL are options: --riskrl-spec is a template with {c}, one budget-conditioned
policy asked for each c_hat; --train-per-c also trains one paper-preset policy per c_hat (the
paper's protocol) for its own section, which later runs without it keep.
"""

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from uwloc.atomic import atomic_write_text
from uwloc.commands.script_args import script_main
from uwloc.errors import UwlocError
from uwloc.eval import reproduce
from uwloc.eval.experiments import RunOptions
from uwloc.eval.report import write_report


def main(args: argparse.Namespace) -> int:
    report, summary_copy = Path(args.report), Path(args.summary)
    draft = args.draft
    if args.report_only:
        if not summary_copy.is_file():
            raise UwlocError(f"--report-only: no summary at {summary_copy}; run --full first")
        summary = json.loads(summary_copy.read_text())
        draft = draft or summary["budget"] != "full"
    else:
        if args.budget is None:
            raise UwlocError("choose --quick, --full or --report-only")
        opts = RunOptions(Path(args.out or reproduce.default_out(args.budget)), args.workers,
                          args.backend, args.address, args.resume, args.overwrite,
                          not args.quiet)
        specs = reproduce.Specs(args.paper_spec, args.riskrl_spec, args.baserl_spec)
        command = shlex.join(["python", "scripts/reproduce_paper.py", *sys.argv[1:]])
        summary = reproduce.reproduce(
            args.budget, opts, specs, args.particles, Path(args.images), args.train_per_c,
            tuple(s for s in args.only.split(",") if s), command, args.train_minutes)
        draft = draft or args.budget != "full"
        kept = json.loads(summary_copy.read_text()) if summary_copy.is_file() else None
        merged = reproduce.merge_kept(summary, kept, partial=bool(args.only))
        if merged is None:
            print(f"--only: {summary_copy} holds no {args.budget} run to update; the "
                  "report is left as it is")
            return 0
        summary = merged
        atomic_write_text(summary_copy, json.dumps(summary, indent=1, default=str) + "\n")
    print(f"report: {write_report(summary, report, draft)}")
    return 0


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--quick", action="store_const", const="quick", dest="budget")
    budget.add_argument("--full", action="store_const", const="full", dest="budget")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild --report from --summary, run nothing")
    p.add_argument("--riskrl-spec", default="riskrl:c={c}",
                   help="budget-aware RiskRL, a template with {c} (default riskrl:c={c})")
    p.add_argument("--paper-spec", default="riskrl:paper",
                   help="RiskRL trained by the paper's protocol (default riskrl:paper)")
    p.add_argument("--baserl-spec", default="baserl")
    p.add_argument("--train-per-c", action="store_true",
                   help="also run risk_sweep_per_c: one paper-preset policy trained per c_hat "
                   "(the paper's protocol; slow: five trainings)")
    p.add_argument("--train-minutes", type=float, default=None,
                   help="minutes per policy with --train-per-c (default: 20 with --full, "
                   "0.3 with --quick)")
    p.add_argument("--only", default="", help="comma-separated experiments to run")
    p.add_argument("--particles", type=int, default=100)
    p.add_argument("--out", default=None, help="default: results/paper-quick or -full")
    p.add_argument("--images", default="docs/images")
    p.add_argument("--report", default="docs/reproduction.md")
    p.add_argument("--summary", default="docs/reproduction.json",
                   help="where the summary the report is built from is kept")
    p.add_argument("--draft", action="store_true", help="mark the page as a draft")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--quiet", action="store_true")
    script_main(lambda: sys.exit(main(p.parse_args())))
