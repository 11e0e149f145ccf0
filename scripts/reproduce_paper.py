"""Every experiment of the paper's Section V on one budget, with a summary page.

    python scripts/reproduce_paper.py --quick   # smoke test: a few minutes on 2 cores
    python scripts/reproduce_paper.py --full    # the paper's budget (see docs/evaluation.md)

Results go to results/paper-quick/ or results/paper-full/ (one folder per experiment and a
README.md with every table). Interrupted? Rerun with --resume.
"""

import argparse
import os
import shlex
import sys
from pathlib import Path

from uwloc.commands.script_args import script_main
from uwloc.eval import reproduce
from uwloc.eval.experiments import RunOptions

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    budget = p.add_mutually_exclusive_group(required=True)
    budget.add_argument("--quick", action="store_const", const="quick", dest="budget")
    budget.add_argument("--full", action="store_const", const="full", dest="budget")
    p.add_argument("--out", default=None, help="default: results/paper-quick or -full")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--train-args", default=None, help="override the `uwloc train` budget")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    opts = RunOptions(Path(args.out or reproduce.default_out(args.budget)), args.workers,
                      args.backend, args.address, args.resume, args.overwrite, not args.quiet)
    train = None if args.train_args is None else shlex.split(args.train_args)
    script_main(lambda: sys.exit(1 if reproduce.reproduce(args.budget, opts, train) else 0))
