"""All of the paper's experiments on one budget, into one folder with one summary page.

``quick`` is a smoke test (minutes on 2 cores); ``full`` is the paper's budget (100 episodes
per cell, 250 heatmap runs, a 20-minute training run per risk level). An experiment that
that cannot run or fails is reported and the others still run.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.eval import experiments as ex
from uwloc.eval.evaluate import EvalReport

# the threshold the heuristics reference uses (train: 7.6 localizations, failure 0.205)
HEURISTICS = ("m2xl", "m3xl", "tp:0.02")
RL = ("riskrl", "baserl")


@dataclass(frozen=True)
class Budget:
    episodes: int  # per cell of the comparisons and sweeps
    heatmap_runs: int
    risk_episodes: int
    train_args: tuple[str, ...]  # passed to `uwloc train` for each risk level


BUDGETS = {
    "quick": Budget(episodes=20, heatmap_runs=30, risk_episodes=20,
                    train_args=("--minutes", "0.3")),
    "full": Budget(episodes=100, heatmap_runs=250, risk_episodes=200,
                   train_args=("--minutes", "20")),
}


def reproduce(budget_name: str, opts: ex.RunOptions, train_args: list[str] | None = None,
              particles: int = 100) -> int:
    """Run every experiment under ``opts.out``; returns the number that failed."""
    budget = BUDGETS[budget_name]
    n = budget.episodes
    env = {"n_particles": particles}
    rl, risk_planners = list(RL), ["riskrl"]  # the RiskRL-only experiments: the paper's Sec. V

    def sub(name: str) -> ex.RunOptions:
        return replace(opts, out=opts.out / name)

    steps: list[tuple[str, Callable[[], EvalReport]]] = [
        ("baselines", lambda: ex.baselines([*rl, *HEURISTICS], sub("baselines"), n, **env)),
        ("heatmaps", lambda: ex.heatmaps(rl, sub("heatmaps"),
                                         budget.heatmap_runs, **env)),
        ("transition_noise", lambda: ex.noise_sweep("transition", risk_planners,
                                                    sub("transition_noise"), n, **env)),
        ("observation_noise", lambda: ex.noise_sweep("observation", risk_planners,
                                                     sub("observation_noise"), n, **env)),
        ("model_mismatch", lambda: ex.model_mismatch(risk_planners, sub("model_mismatch"), n,
                                                     **env)),
        ("risk_sweep", lambda: ex.risk_sweep(
            sub("risk_sweep"), budget.risk_episodes,
            train_args=list(budget.train_args if train_args is None else train_args), **env)),
    ]
    lines = [f"# The paper's experiments ({budget_name} budget)", ""]
    failed = 0
    for name, run in steps:
        print(f"\n== {name}")
        tic = time.perf_counter()
        try:
            report = run()
        except UwlocError as exc:
            failed += 1
            print(f"{name}: not run: {exc}")
            lines += [f"## {name}", "", f"Not run: {exc}", ""]
            continue
        except Exception:  # one broken experiment must not hide the others' results
            failed += 1
            text = traceback.format_exc()
            print(text)
            lines += [f"## {name}", "", "Failed:", "", "```", text.strip(), "```", ""]
            continue
        wall = time.perf_counter() - tic
        print(report.table)
        files = ", ".join(str(p.relative_to(opts.out)) for p in report.files)
        lines += [f"## {name}", "", f"{report.ran} episodes in {wall:.0f} s. Files: {files}", "",
                  report.table, ""]
    atomic_write_text(opts.out / "README.md", "\n".join(lines) + "\n")
    print(f"\nsummary: {opts.out / 'README.md'}; {len(steps) - failed} of {len(steps)} ran")
    return failed


def default_out(budget_name: str) -> Path:
    return Path("results") / f"paper-{budget_name}"
