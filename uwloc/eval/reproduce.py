"""All of the paper's experiments, and a few beyond it, on one budget, with no training.

Every experiment runs the shipped policies (or any planner specs given in :class:`Specs`)
into its own folder under ``opts.out``; the figures are copied small under ``docs/images/``
and a machine-readable summary (``summary.json``) records what each produced, from which
:mod:`uwloc.eval.report` writes ``docs/reproduction.md``. ``quick`` is a smoke test (minutes on
2 cores), ``full`` the reported budget (at most 30 minutes on 2 cores). An experiment that
cannot run or fails is recorded as such and the others still run.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.eval import experiments as ex
from uwloc.eval.evaluate import EvalReport
from uwloc.eval.recording import slug
from uwloc.eval.store import ResultStore
from uwloc.seeds import TEST_MAP_SEEDS

# the threshold the heuristics reference uses (train: 7.6 localizations, failure 0.205)
HEURISTICS = ("m2xl", "m3xl", "tp:0.02")
HARBOURS = ("chesapeake", "st_thomas")
TEST_MAPS = tuple(f"gen:{s}" for s in TEST_MAP_SEEDS[:5])
IMAGE_LIMIT_BYTES = 150_000
SUMMARY = "summary.json"
# what an aggregate keeps in the summary (the report reads nothing else)
KEPT = ("setting", "spec", "episodes", "success_rate", "success_ci95", "failure_rate",
        "failure_ci95", "timeout_rate", "mean_localizations", "std_localizations",
        "mean_steps", "c_hat", "constraint_verdict", "constraint_confidence",
        "failure_ucb95", "predicted_failure_rate", "ledger_gap_ci95", "ledger_flag",
        "decision_ms_median", "decision_ms_p99")


@dataclass(frozen=True)
class Budget:
    episodes: int  # per cell of the baseline comparisons
    test_map_episodes: int  # per cell on each generated test map
    heatmap_runs: int
    sweep_episodes: int  # per level of the noise sweeps
    mismatch_episodes: int
    risk_episodes: int
    ccpomcp_episodes: int
    ccpomcp: str  # the CC-POMCP spec run on the harbours
    train_args: tuple[str, ...]  # `uwloc train` arguments per c_hat, only with ``train_per_c``


BUDGETS = {
    "quick": Budget(episodes=6, test_map_episodes=3, heatmap_runs=6, sweep_episodes=6,
                    mismatch_episodes=4, risk_episodes=6, ccpomcp_episodes=1,
                    ccpomcp="ccpomcp:sims=100",
                    train_args=("--preset", "paper", "--minutes", "0.3")),
    "full": Budget(episodes=100, test_map_episodes=30, heatmap_runs=100, sweep_episodes=100,
                   mismatch_episodes=40, risk_episodes=100, ccpomcp_episodes=6,
                   ccpomcp="ccpomcp", train_args=("--preset", "paper", "--minutes", "20")),
}


@dataclass(frozen=True)
class Specs:
    """Which planners play the paper's roles. ``riskrl_budget`` is a template with ``{c}``:
    one budget-conditioned policy, asked for each c_hat."""

    riskrl_paper: str = "riskrl:paper"
    riskrl_budget: str = "riskrl:c={c}"
    baserl: str = "baserl"

    def __post_init__(self) -> None:
        if "{c}" not in self.riskrl_budget:
            raise UwlocError(f"--riskrl-spec must contain {{c}} (the budget), got "
                             f"{self.riskrl_budget!r}, e.g. 'riskrl:c={{c}}'")

    def budget_aware(self, c_hat: float) -> str:
        return self.riskrl_budget.format(c=f"{c_hat:g}")

    def baseline_planners(self, c_hat: float = ex.DEFAULT_C_HAT) -> list[str]:
        return list(dict.fromkeys([self.riskrl_paper, self.budget_aware(c_hat), self.baserl,
                                   *HEURISTICS]))


def _kept(aggregates: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: a.get(k) for k in KEPT} for a in aggregates]


def _section(report: EvalReport, **extra: Any) -> dict[str, Any]:
    return {"aggregates": _kept(report.aggregates), "episodes_run": report.ran,
            "files": [str(p) for p in report.files if p.suffix == ".png"], **extra}


def heatmap_uniformity(heatmaps_json: Path) -> list[dict[str, Any]]:
    """Per map and planner: the share of visited cells where it ever localized, and the
    share of its localizations in its busiest tenth of cells (the paper's "uniform")."""
    out = []
    for item in json.loads(heatmaps_json.read_text()):
        cells = [c for c in item["cells"] if c[2] > 0]
        locs = sorted((c[3] for c in cells), reverse=True)
        total = sum(locs)
        top = max(1, len(locs) // 10)
        out.append({"setting": item["setting"], "spec": item["spec"],
                    "cells_visited": len(cells),
                    "share_cells_localized": sum(1 for c in cells if c[3] > 0) / max(1, len(cells)),
                    "top_decile_share": sum(locs[:top]) / total if total else 0.0})
    return out


def policy_folder(spec: str) -> Path | None:
    """The folder of a shipped policy (``riskrl:paper`` -> ``riskrl_paper``, ``riskrl`` or a
    budget argument -> ``riskrl_train``) or of a checkpoint path; None for other planners."""
    from uwloc.planners.rl_policy import POLICIES_DIR

    name, _, arg = spec.partition(":")
    if name in ("riskrl", "baserl"):
        tag = arg if arg and "=" not in arg and "," not in arg else "train"
        return POLICIES_DIR / f"{name}_{tag}"
    if spec.endswith(".pt"):
        return Path(spec.removeprefix("rl:")).parent
    return None


def training_record(spec: str) -> dict[str, Any]:
    """What a shipped policy's own training curve says: wall time and env steps of its
    training run, the evaluation the policy was selected at."""
    folder = policy_folder(spec)
    record: dict[str, Any] = {"spec": spec, "folder": folder.name if folder else None}
    curve = folder / "evals.csv" if folder else None
    if curve is None or not curve.is_file():
        return {**record, "error": f"no training curve for {spec!r}"}
    with open(curve, newline="") as fh:
        rows = list(csv.DictReader(fh))
    last = rows[-1]
    record.update(wall_s=float(last["wall_time"]), env_steps=int(float(last["env_steps"])),
                  evals=len(rows))
    selection = folder / "selection.json"
    if selection.is_file():
        chosen = json.loads(selection.read_text())
        record.update(selected_wall_s=chosen.get("wall_time"),
                      selected_env_steps=chosen.get("env_steps"))
    config = folder / "config.json"
    if config.is_file():
        cfg = json.loads(config.read_text())
        record.update(algo=cfg.get("algo"), map=cfg.get("env", {}).get("map"),
                      budget=cfg.get("train", {}).get("minutes"))
    return record


def qualitative_episode(spec: str, png: Path, particles: int, seed: int = 0) -> dict[str, Any]:
    """One episode of ``spec`` on ``train`` drawn top-down (the paper's Fig. 5)."""
    from uwloc.planners.base import make_planner
    from uwloc.record.figures import plot_episode
    from uwloc.sim.env import LocalizeEnv

    env = LocalizeEnv(map="train", n_particles=particles)
    result = plot_episode(env, make_planner(spec, env=env, env_config=env.config), seed, png)
    return {"aggregates": [], "files": [str(png)], "episodes_run": 1,
            "episode": {"spec": spec, "seed": seed, "success": bool(result.success),
                        "failure": result.failure, "localizations": int(result.localizations),
                        "steps": int(result.steps)}}


def copy_images(section: dict[str, Any], name: str, images: Path) -> list[str]:
    """Copy a section's PNGs to ``images`` as ``repro_<name>_<file>``; returns their paths
    and flags any over :data:`IMAGE_LIMIT_BYTES`."""
    images.mkdir(parents=True, exist_ok=True)
    out = []
    for src in map(Path, section["files"]):
        dst = images / f"repro_{name}_{slug(src.stem)}.png"
        shutil.copyfile(src, dst)
        if dst.stat().st_size > IMAGE_LIMIT_BYTES:
            print(f"note: {dst} is {dst.stat().st_size // 1000} KB (> "
                  f"{IMAGE_LIMIT_BYTES // 1000} KB)")
        out.append(str(dst))
    return out


def experiments(budget: Budget, specs: Specs, opts: ex.RunOptions, particles: int,
                train_per_c: bool) -> list[tuple[str, Callable[[], dict[str, Any]]]]:
    """The experiments in the order the report shows them, each a thunk to its section."""
    env = {"n_particles": particles}
    paper = [specs.riskrl_paper]
    levels = ex.RISK_LEVELS

    def sub(name: str) -> ex.RunOptions:
        return replace(opts, out=opts.out / name)

    def heatmaps() -> dict[str, Any]:
        report = ex.heatmaps([specs.riskrl_paper, specs.baserl], sub("heatmaps"),
                             budget.heatmap_runs, **env)
        return _section(report, uniformity=heatmap_uniformity(report.out / "heatmaps.json"))

    def risk() -> dict[str, Any]:
        checkpoints = {c: specs.budget_aware(c) for c in levels}
        return _section(ex.risk_sweep(sub("risk_sweep"), budget.risk_episodes, levels,
                                      checkpoints, **env))

    def risk_per_c() -> dict[str, Any]:  # the paper's protocol: a paper-preset policy per c_hat
        report = ex.risk_sweep(sub("risk_sweep_per_c"), budget.risk_episodes, levels, None,
                               list(budget.train_args), **env)
        return _section(report, per_c_training=True, train_args=list(budget.train_args))

    def baselines() -> dict[str, Any]:
        return _section(ex.baselines(specs.baseline_planners(), sub("baselines"),
                                     budget.episodes, **env))

    def test_maps() -> dict[str, Any]:
        return _section(ex.baselines(specs.baseline_planners(), sub("test_maps"),
                                     budget.test_map_episodes, maps=TEST_MAPS, **env))

    def ccpomcp() -> dict[str, Any]:
        return _section(ex.baselines([budget.ccpomcp, specs.riskrl_paper], sub("ccpomcp"),
                                     budget.ccpomcp_episodes, maps=HARBOURS, **env))

    def training() -> dict[str, Any]:
        return {"aggregates": [], "files": [], "episodes_run": 0,
                "records": [training_record(s) for s in
                            dict.fromkeys([specs.riskrl_paper, specs.budget_aware(0.4),
                                           specs.baserl])]}

    return [
        ("baselines", baselines),
        ("episode", lambda: qualitative_episode(specs.riskrl_paper,
                                                opts.out / "episode" / "episode.png",
                                                particles)),
        ("heatmaps", heatmaps),
        ("transition_noise", lambda: _section(ex.noise_sweep(
            "transition", paper, sub("transition_noise"), budget.sweep_episodes, **env))),
        ("observation_noise", lambda: _section(ex.noise_sweep(
            "observation", paper, sub("observation_noise"), budget.sweep_episodes, **env))),
        ("risk_sweep", risk),
        *([("risk_sweep_per_c", risk_per_c)] if train_per_c else []),
        ("model_mismatch", lambda: _section(ex.model_mismatch(
            paper, sub("model_mismatch"), budget.mismatch_episodes, **env))),
        ("training", training),
        ("test_maps", test_maps),
        ("ccpomcp", ccpomcp),
    ]


def reproduce(budget_name: str, opts: ex.RunOptions, specs: Specs | None = None,
              particles: int = 100, images: Path | None = Path("docs/images"),
              train_per_c: bool = False, only: tuple[str, ...] = (),
              command: str = "", train_minutes: float | None = None) -> dict[str, Any]:
    """Run the experiments (``only``: a subset by name) into ``opts.out``; returns the
    summary, also written to ``opts.out / summary.json``."""
    budget = BUDGETS[budget_name]
    if train_minutes is not None:
        if not train_minutes > 0:
            raise UwlocError(f"--train-minutes must be positive, got {train_minutes:g}")
        budget = replace(budget, train_args=("--preset", "paper", "--minutes",
                                             f"{train_minutes:g}"))
    specs = specs or Specs()
    steps = experiments(budget, specs, opts, particles, train_per_c)
    unknown = sorted(set(only) - {name for name, _ in steps})
    if unknown:
        hint = " (risk_sweep_per_c runs with --train-per-c)" if not train_per_c else ""
        raise UwlocError(f"unknown experiment(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(name for name, _ in steps)}{hint}")
    held = [name for name, _ in steps if (not only or name in only)
            and ResultStore(opts.out / name).holds_rows]
    if held and not (opts.resume or opts.overwrite):  # refused before anything runs
        raise UwlocError(f"{opts.out} already holds results of {', '.join(held)}: pass "
                         "--resume to complete them, --overwrite to start again, or choose "
                         "another --out")
    summary: dict[str, Any] = {
        "budget": budget_name, "budget_values": asdict(budget), "specs": asdict(specs),
        "particles": particles, "workers": opts.workers, "cores": os.cpu_count(),
        "command": command, "started": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "sections": {}}
    tic = time.perf_counter()
    for name, run in steps:
        if only and name not in only:
            continue
        print(f"\n== {name}", flush=True)
        t0 = time.perf_counter()
        try:
            section = run()
        except UwlocError as exc:
            section = {"error": f"not run: {exc}"}
        except Exception:  # one broken experiment must not hide the others' results
            section = {"error": traceback.format_exc().strip()}
        section["wall_s"] = time.perf_counter() - t0
        section["command"] = command
        if "error" in section:
            print(section["error"])
        elif images is not None:
            section["images"] = copy_images(section, name, images)
        summary["sections"][name] = section
        print(f"{name}: {section['wall_s']:.0f} s", flush=True)
    summary["wall_s"] = time.perf_counter() - tic
    atomic_write_text(opts.out / SUMMARY, json.dumps(summary, indent=1, default=str) + "\n")
    failed = [n for n, s in summary["sections"].items() if "error" in s]
    print(f"\nsummary: {opts.out / SUMMARY}; {len(summary['sections']) - len(failed)} of "
          f"{len(summary['sections'])} ran in {summary['wall_s']:.0f} s")
    return summary


def merge_kept(summary: dict[str, Any], kept: dict[str, Any] | None,
               partial: bool) -> dict[str, Any] | None:
    """The summary to keep after a run: a ``partial`` run (``--only``) refreshes its sections
    of the kept summary of the same budget (None: there is none to refresh); a whole run
    replaces it, but keeps its opt-in per-c_hat sweep unless it ran one itself."""
    if kept is not None and kept["budget"] != summary["budget"]:
        kept = None
    if partial:
        if kept is None:
            return None
        kept["sections"].update(summary["sections"])
        return kept
    per_c = kept["sections"].get("risk_sweep_per_c") if kept is not None else None
    if per_c is not None and "risk_sweep_per_c" not in summary["sections"]:
        summary["sections"]["risk_sweep_per_c"] = per_c
    return summary


def default_out(budget_name: str) -> Path:
    return Path("results") / f"paper-{budget_name}"
