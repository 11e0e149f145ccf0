"""Run an :class:`EvalPlan` into an output folder: episodes, aggregates, table and plots.

The one entry point behind ``uwloc eval`` and the paper-experiment scripts. Planners and maps are
checked in this process before any work is sent out, so a typo fails in a second with a clear
message instead of in every worker.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uwloc.atomic import atomic_write_text
from uwloc.errors import UwlocError
from uwloc.eval.backends import import_ray, prepare_in_pool, run_chunks
from uwloc.eval.metrics import (
    AGGREGATE_COLUMNS,
    EPISODE_COLUMNS,
    FLOOR_SPEC,
    aggregate,
    aggregate_row,
    episode_row,
    with_floor,
)
from uwloc.eval.plan import Cell, EvalPlan, chunked
from uwloc.eval.store import ResultStore, csv_text
from uwloc.eval.table import TABLE_NOTE, markdown_table
from uwloc.progress import progress as progress_bar


@dataclass
class EvalReport:
    """What an evaluation produced; ``rows`` are sorted by cell, then episode."""

    plan: EvalPlan
    out: Path
    rows: list[dict[str, Any]]
    aggregates: list[dict[str, Any]]
    table: str
    files: list[Path]
    ran: int  # episodes run now (the rest came from a resumed log)
    wall_s: float


def check_plan(plan: EvalPlan, workers: int = 1) -> None:
    """Build every env once and every planner on it, so bad input fails here, not in a worker.
    With ``workers`` > 1 the planners that calibrate are built first in a pool, one map per
    worker (each map's calibration once, cached; the loop below then reads them back)."""
    from uwloc.planners.base import _looks_like_path, make_planner, planner_names
    from uwloc.planners.calibration import calibrates
    from uwloc.sim.env import LocalizeEnv

    names = set(planner_names())
    for spec in plan.planners:
        named = spec.partition(":")[0].strip().lower() in names
        if not named and _looks_like_path(spec) and not Path(spec).exists():
            raise UwlocError(f"planner checkpoint not found: {spec}")
    envs = {}
    for setting in plan.settings:
        try:
            envs[setting.name] = LocalizeEnv(**setting.env)
        except TypeError as exc:
            raise UwlocError(f"setting {setting.name!r}: {exc}") from None
    groups: dict[str, list[tuple[str, float]]] = {}
    for cell in plan.cells:
        if calibrates(cell.planner):
            groups.setdefault(cell.setting.name, []).append((cell.planner, cell.c_hat))
    if workers > 1 and len(groups) > 1:
        by_name = {s.name: s for s in plan.settings}
        prepare_in_pool([(by_name[name], cells) for name, cells in groups.items()], workers)
    for cell in plan.cells:
        env = envs[cell.setting.name]
        make_planner(cell.planner, env_config=env.config, env=env, c_hat=cell.c_hat)


def with_floor_cells(plan: EvalPlan) -> EvalPlan:
    """The plan plus a ``static:1`` cell on every setting that lacks one: each map's floor,
    measured on the same seeds as the planners it bounds."""
    extra = tuple(Cell(s, FLOOR_SPEC, plan.cells[0].c_hat) for s in plan.settings
                  if (s.name, FLOOR_SPEC) not in {c.key for c in plan.cells})
    if not extra:
        return plan
    return EvalPlan(plan.cells + extra, plan.episodes, plan.seed, plan.meta)


def evaluate(plan: EvalPlan, out: str | Path, workers: int = 1, backend: str = "local",
             address: str | None = None, resume: bool = False, overwrite: bool = False,
             progress: bool = True, plots: bool = True, check: bool = True,
             floor: bool = False, batched: bool = True) -> EvalReport:
    """Run what is missing from ``out``, then write results.json, episodes.csv,
    aggregates.csv, results.md and the plots.

    ``batched``: a chunk of episodes whose planner acts on observations alone runs on the
    vector env (the same rows; ``decision_ms`` then holds each env's share of a batched
    call, see :mod:`uwloc.planners.episode`); False: every episode on its own, each decision
    timed alone.

    ``floor``: also run ``static:1`` on every setting (see :func:`with_floor_cells`) and mark
    budgets below it infeasible."""
    tic = time.perf_counter()
    if floor:
        plan = with_floor_cells(plan)
    if backend == "ray":
        import_ray()  # fail before any work if Ray is missing
    if check:
        check_plan(plan, workers if backend == "local" else 1)
    store = ResultStore(out)
    wanted = {t.key for t in plan.tasks()}
    rows = {_key(r): r for r in store.open(plan, resume, overwrite) if _key(r) in wanted}
    todo = [t for t in plan.tasks() if t.key not in rows]
    bar = progress_bar(total=len(wanted), initial=len(rows), desc="eval", unit="ep",
                       disable=not progress or not todo, mininterval=0.5, dynamic_ncols=True)

    def on_rows(new: list[dict[str, Any]]) -> None:
        store.append(new)
        for row in new:
            rows[_key(row)] = row
        bar.update(len(new))
        bar.set_postfix_str(f"{new[-1]['setting']} {new[-1]['spec']}", refresh=False)

    try:
        run_chunks(chunked(todo, workers), on_rows, workers, backend, address, batched)
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted: {len(rows)} of {len(wanted)} episodes kept in {store.episodes_path}; "
              "complete them with --resume", file=sys.stderr)
        raise
    finally:
        bar.close()
        store.close()
    ordered = _ordered(plan, rows)
    aggregates = with_floor([aggregate(cell, ordered[cell.key]) for cell in plan.cells])
    flat = [r for cell in plan.cells for r in ordered[cell.key]]
    table = markdown_table(aggregates)
    files = _write_outputs(plan, Path(out), flat, aggregates, table, plots)
    return EvalReport(plan, Path(out), flat, aggregates, table, files, len(todo),
                      time.perf_counter() - tic)


def _key(row: dict[str, Any]) -> tuple[str, str, int]:
    return (row["setting"], row["spec"], int(row["episode"]))


def _ordered(plan: EvalPlan, rows: dict[tuple[str, str, int], dict[str, Any]]
             ) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for cell in plan.cells:
        out[cell.key] = [rows[(*cell.key, i)] for i in range(plan.episodes)]
    return out


def _write_outputs(plan: EvalPlan, out: Path, flat: list[dict[str, Any]],
                   aggregates: list[dict[str, Any]], table: str, plots: bool) -> list[Path]:
    episodes = [episode_row(r) for r in flat]
    doc = {"plan": plan.describe(), "aggregates": aggregates, "episodes": episodes}
    atomic_write_text(out / "results.json", json.dumps(doc, indent=1, default=str) + "\n")
    atomic_write_text(out / "episodes.csv", csv_text(episodes, list(EPISODE_COLUMNS)))
    atomic_write_text(out / "aggregates.csv", csv_text([aggregate_row(a) for a in aggregates],
                                                       list(AGGREGATE_COLUMNS)))
    atomic_write_text(out / "results.md", f"{table}\n\n{TABLE_NOTE}\n")
    files = [out / name for name in ("results.json", "episodes.csv", "aggregates.csv",
                                     "results.md")]
    if plots:
        from uwloc.eval.plots import comparison_plots

        files += comparison_plots(aggregates, out)
    return files
