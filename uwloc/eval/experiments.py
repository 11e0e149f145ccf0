"""The paper's Section V experiments as functions; ``scripts/exp_*.py`` are thin wrappers.

Each experiment builds an :class:`EvalPlan`, runs it with :func:`evaluate` (so it is parallel,
resumable and written as it goes) and adds its own figure. Planners are parameters: the shipped
RiskRL and BaseRL policies, a trained checkpoint, or any heuristic.
"""

from __future__ import annotations

import json
import shlex
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.eval.evaluate import EvalReport, evaluate
from uwloc.eval.plan import DEFAULT_C_HAT, Cell, EvalPlan, Setting, grid_plan
from uwloc.eval.plots import heatmap_plot, sweep_plot
from uwloc.eval.recording import slug

MAPS = ("train", "chesapeake", "st_thomas")
TRANSITION_LEVELS = (0.9, 0.8, 0.7, 0.6, 0.5)  # forward probability (paper: 0.9 down to 0.5)
OBSERVATION_LEVELS = (1.0, 0.8, 0.68, 0.6, 0.4)  # true-cell probability (paper: 1.0 to 0.4)
RISK_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5)
TRAINED_MARKER = "eval-trained.json"  # written once `uwloc train` has finished in a run folder
# The paper's headline (Section V-B), printed beside our baseline table for comparison.
PAPER_HEADLINE = ("paper (Minigrid, 100 runs): RiskRL success 57 % on chesapeake and 61 % on "
                  "st_thomas, next best 31 % and 29 %; BaseRL 4.8 and 2.6 localizations")


@dataclass(frozen=True)
class RunOptions:
    """How to run (not what): output folder, parallelism, resume."""

    out: Path
    workers: int = 1
    backend: str = "local"
    address: str | None = None
    resume: bool = False
    overwrite: bool = False
    progress: bool = True

    def run(self, plan: EvalPlan, sub: str | None = None, plots: bool = True,
            batched: bool = True) -> EvalReport:
        """``batched=False`` where the run's decision latency is read (each decision timed
        alone, as one robot makes it; batched rows hold a share of a batched call)."""
        out = self.out / sub if sub else self.out
        return evaluate(plan, out, self.workers, self.backend, self.address, self.resume,
                        self.overwrite, self.progress, plots, batched=batched)


def map_setting(name: str, **env: Any) -> Setting:
    return Setting(Path(name).stem, {"map": name, **env})


def _write_table(report: EvalReport, title: str, note: str = "") -> Path:
    from uwloc.eval.table import TABLE_NOTE

    text = f"# {title}\n\n{report.table}\n\n{TABLE_NOTE}\n"
    if note:
        text += f"\n{note}\n"
    path = report.out / "results.md"
    atomic_write_text(path, text)
    return path


# ---------------------------------------------------------------------------- baselines
def baselines(planners: list[str], opts: RunOptions, episodes: int = 100,
              maps: tuple[str, ...] = MAPS, seed: int = 0, c_hat: float = DEFAULT_C_HAT,
              **env: Any) -> EvalReport:
    """Every planner on every map: the paper's bar charts of localizations and success."""
    plan = grid_plan(planners, [map_setting(m, **env) for m in maps], episodes, seed, c_hat,
                     meta={"experiment": "baselines"})
    report = opts.run(plan, batched=False)  # the inference-time claim reads its latency
    _write_table(report, "Baseline comparison", PAPER_HEADLINE)
    return report


# ---------------------------------------------------------------------------- heatmaps
def predefined_path(name: str, path_seed: int = 0, **env: Any) -> Setting:
    """The map's fixed path (``train``), or the task a harbour draws for ``path_seed``."""
    from uwloc.sim.env import LocalizeEnv

    probe = LocalizeEnv(map=name, **env)
    probe.reset(seed=path_seed)
    return map_setting(name, start=list(probe.start_cell), goal=list(probe.goal_cell), **env)


def cell_grids(rows: list[dict[str, Any]], shape: tuple[int, int]
               ) -> tuple[np.ndarray, np.ndarray]:
    """Decisions and localizations per grid cell over episodes (cells off the grid dropped)."""
    visits = np.zeros(shape, dtype=np.int64)
    locs = np.zeros(shape, dtype=np.int64)
    for row in rows:
        for r, c, n, k in row["cells"]:
            if 0 <= r < shape[0] and 0 <= c < shape[1]:
                visits[r, c] += n
                locs[r, c] += k
    return visits, locs


def heatmaps(planners: list[str], opts: RunOptions, runs: int = 250,
             maps: tuple[str, ...] = MAPS, path_seed: int = 0, seed: int = 0,
             c_hat: float = DEFAULT_C_HAT, **env: Any) -> EvalReport:
    """P(localize | belief mean in a cell) along one predefined path per map (paper: 250 runs)."""
    from uwloc.sim.maps import load_map

    settings = [predefined_path(m, path_seed, **env) for m in maps]
    plan = grid_plan(planners, settings, runs, seed, c_hat, collect_cells=True,
                     meta={"experiment": "heatmaps", "path_seed": path_seed})
    report = opts.run(plan, plots=False)
    summary = []
    for setting in settings:
        gmap = load_map(setting.env["map"])
        for spec in planners:
            rows = [r for r in report.rows if r["setting"] == setting.name and r["spec"] == spec]
            visits, locs = cell_grids(rows, gmap.shape)
            prob = np.divide(locs, visits, out=np.zeros(visits.shape), where=visits > 0)
            title = f"{spec} on {setting.name}: P(localize) by belief mean, {runs} runs"
            png = report.out / f"heatmap_{slug(setting.name)}_{slug(spec)}.png"
            heatmap_plot(gmap.rock, prob, visits, setting.env["start"], setting.env["goal"],
                         title, png)
            report.files.append(png)
            summary.append({"setting": setting.name, "spec": spec, "start": setting.env["start"],
                            "goal": setting.env["goal"],
                            "cells": [[int(r), int(c), int(visits[r, c]), int(locs[r, c])]
                                      for r, c in zip(*np.nonzero(visits), strict=True)]})
    atomic_write_text(report.out / "heatmaps.json", json.dumps(summary) + "\n")
    report.files.append(report.out / "heatmaps.json")
    _write_table(report, f"Localization heatmaps: one predefined path per map, {runs} runs")
    return report


# ---------------------------------------------------------------------------- noise sweeps
def noise_setting(kind: str, level: float, map_name: str = "train", mismatch: bool = False,
                  **env: Any) -> Setting:
    """The world's transition (forward probability) or observation (true-cell probability)
    noise at ``level``; the filter assumes the same, or with ``mismatch`` keeps its default
    model (paper 80/10/10 motion, exact fixes)."""
    if kind == "transition":
        noise = {"world_motion": {"kind": "paper", "forward_prob": level}}
        if mismatch:
            noise["filter_motion"] = {"kind": "paper"}
        name = f"forward={level:g}"
    elif kind == "observation":
        noise = {"world_fix": {"kind": "pattern", "true_prob": level}}
        if mismatch:
            noise["filter_fix"] = {"kind": "exact"}
        name = f"true_cell={level:g}"
    else:
        raise UwlocError(f"noise kind must be transition or observation, got {kind!r}")
    clash = sorted(set(env) & set(noise))
    if clash:
        raise UwlocError(f"--env {clash[0]}.* clashes with the {kind} noise this sweep sets")
    suffix = ",filter=default" if mismatch else ""
    return Setting(f"{Path(map_name).stem}:{name}{suffix}", {"map": map_name, **env, **noise})


def _series(report: EvalReport, label: Any) -> list[dict[str, Any]]:
    return [{**a, "series": label(a)} for a in report.aggregates]


def noise_sweep(kind: str, planners: list[str], opts: RunOptions, episodes: int = 100,
                levels: tuple[float, ...] | None = None, map_name: str = "train",
                seed: int = 0, c_hat: float = DEFAULT_C_HAT, **env: Any) -> EvalReport:
    """Localizations, success and the constraint as the world's noise grows (paper Figs.)."""
    levels = levels or (TRANSITION_LEVELS if kind == "transition" else OBSERVATION_LEVELS)
    settings = [noise_setting(kind, lv, map_name, **env) for lv in levels]
    plan = grid_plan(planners, settings, episodes, seed, c_hat,
                     meta={"experiment": f"{kind}_noise", "levels": list(levels)})
    report = opts.run(plan, plots=False)
    xs = {s.name: lv for s, lv in zip(settings, levels, strict=True)}
    xlabel = ("forward probability (world and filter)" if kind == "transition"
              else "true-cell probability of a fix (world and filter)")
    report.files.append(sweep_plot(_series(report, lambda a: a["spec"]), xs, xlabel,
                                   report.out / f"{kind}_noise.png"))
    _write_table(report, f"{kind.capitalize()}-noise sweep on {map_name}")
    return report


def model_mismatch(planners: list[str], opts: RunOptions, episodes: int = 100,
                   transition: tuple[float, ...] = (0.8, 0.7, 0.6, 0.5),
                   observation: tuple[float, ...] = (1.0, 0.68, 0.4), map_name: str = "train",
                   seed: int = 0, c_hat: float = DEFAULT_C_HAT, **env: Any) -> EvalReport:
    """The world's noise changes while the filter keeps its default model, beside the matched
    case at each level: what not knowing the noise model costs (the paper's robustness claim).
    """
    groups: dict[str, tuple[list[Setting], dict[str, float]]] = {}
    for kind, levels in (("transition", transition), ("observation", observation)):
        settings, xs = [], {}
        for lv in levels:
            for mismatch in (False, True):
                s = noise_setting(kind, lv, map_name, mismatch, **env)
                settings.append(s)
                xs[s.name] = lv
        groups[kind] = (settings, xs)
    all_settings = [s for settings, _ in groups.values() for s in settings]
    # the default level appears twice (mismatch equals match there): keep both, it is cheap
    plan = grid_plan(planners, all_settings, episodes, seed, c_hat,
                     meta={"experiment": "model_mismatch"})
    report = opts.run(plan, plots=False)

    def label(a: dict[str, Any]) -> str:
        return f"{a['spec']} ({'filter default' if 'filter=' in a['setting'] else 'matched'})"

    for kind, (_, xs) in groups.items():
        aggs = [a for a in _series(report, label) if a["setting"] in xs]
        xlabel = ("world forward probability" if kind == "transition"
                  else "world true-cell probability of a fix")
        report.files.append(sweep_plot(aggs, xs, xlabel, report.out / f"mismatch_{kind}.png",
                                       group_key="series"))
    _write_table(report, f"Model mismatch on {map_name}",
                 "filter=default: the filter keeps the paper's 80/10/10 motion model and "
                 "exact fixes whatever the world does.")
    return report


# ---------------------------------------------------------------------------- risk sweep
def train_policy(c_hat: float, run_dir: Path, train_args: list[str], map_name: str = "train",
                 seed: int = 0, particles: int | None = None) -> Path:
    """Train one RiskRL policy with ``uwloc train``; its best.pt."""
    from uwloc.cli import main

    best, final = run_dir / "best.pt", run_dir / "final.pt"
    marker = run_dir / TRAINED_MARKER
    if marker.exists():
        done = Path(json.loads(marker.read_text())["policy"])
        print(f"c_hat {c_hat:g}: using the policy trained before: {done}")
        return done
    argv = ["train", "--algo", "riskrl", "--map", map_name, "--risk", f"{c_hat:g}",
            "--seed", str(seed), "--out", str(run_dir), *train_args]
    if particles is not None:
        argv += ["--particles", str(particles)]
    if (run_dir / "config.json").exists():
        argv.append("--resume")  # an interrupted training run: finish it
    code = main(argv)
    if code == 130:
        raise KeyboardInterrupt  # Ctrl-C in training stops the whole experiment
    if code != 0:
        raise UwlocError(f"`uwloc {shlex.join(argv)}` failed with exit status {code}")
    policy = _trained_policy(c_hat, best, final)
    marker_doc = {"c_hat": c_hat, "policy": str(policy), "argv": argv}
    atomic_write_text(marker, json.dumps(marker_doc) + "\n")
    return policy


def _trained_policy(c_hat: float, best: Path, final: Path) -> Path:
    if best.exists():
        return best
    if final.exists():  # a budget too short for any evaluation (a smoke test)
        print(f"note: c_hat {c_hat:g}: no best.pt (no evaluation within the budget); "
              f"using {final}")
        return final
    have = ", ".join(sorted(p.name for p in best.parent.glob("*"))) or "nothing"
    raise UwlocError(f"training for c_hat {c_hat:g} wrote no {best} (found: {have})")


def risk_sweep(opts: RunOptions, episodes: int = 100, levels: tuple[float, ...] = RISK_LEVELS,
               checkpoints: dict[float, str] | None = None, train_args: list[str] | None = None,
               runs_dir: Path | None = None, map_name: str = "train", seed: int = 0,
               **env: Any) -> EvalReport:
    """A RiskRL planner per c_hat, each judged against its own c_hat (paper: Fig. Risk): the
    ``checkpoints`` given (any planner spec, e.g. one budget-conditioned policy asked for each
    c_hat), else one policy trained per value."""
    checkpoints = dict(checkpoints or {})
    trained = [c for c in levels if c not in checkpoints]
    runs_dir = runs_dir or opts.out / "runs"
    for c in levels:
        if c not in checkpoints:
            args = [*(train_args or []), *([] if opts.progress else ["--quiet"])]
            checkpoints[c] = str(train_policy(c, runs_dir / f"riskrl-c{c:g}", args, map_name,
                                              seed, env.get("n_particles")))
    base = map_setting(map_name, **env)
    cells = tuple(Cell(replace(base, name=f"c_hat={c:g}"), checkpoints[c], c) for c in levels)
    plan = EvalPlan(cells, episodes, seed + 10_000,  # fresh seeds, not the training ones
                    {"experiment": "risk_sweep", "checkpoints": {str(k): v for k, v in
                                                                 checkpoints.items()}})
    report = opts.run(plan, plots=False)
    xs = {f"c_hat={c:g}": c for c in levels}
    report.files.append(sweep_plot(_series(report, lambda a: "riskrl"), xs,
                                   "risk budget c_hat" + (" (one policy trained per value)"
                                                          if trained else ""),
                                   report.out / "risk_sweep.png", group_key="series"))
    _write_table(report, f"Risk-threshold sweep on {map_name}",
                 "Each policy is judged against the c_hat it was trained for.")
    return report
