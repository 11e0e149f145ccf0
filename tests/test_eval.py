"""Evaluation: paired episodes, aggregates that match their rows, worker-count independence,
resuming an interrupted run, and the statistics behind the table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.eval import worker
from uwloc.eval.evaluate import evaluate
from uwloc.eval.plan import EvalPlan, Setting, chunked, grid_plan
from uwloc.stats import check_constraint, upper_bound, wilson_interval

TRAIN = Setting("train", {"map": "train", "n_particles": 50})
OUTCOME = ("seed", "success", "failure", "timeout", "localizations", "steps", "episode_return",
           "sim_time")


def outcomes(rows: list[dict]) -> list[tuple]:
    """What must not depend on planner naming, workers or back-end (latency is wall time)."""
    return [(r["setting"], r["episode"], *(r[k] for k in OUTCOME)) for r in rows]


def small_plan(planners: list[str], episodes: int = 6, settings: list[Setting] | None = None
               ) -> EvalPlan:
    return grid_plan(planners, settings or [TRAIN], episodes, seed=100)


def test_planners_that_act_alike_get_identical_episodes(tmp_path: Path) -> None:
    # tp:1 never localizes (p_hat > 1 is impossible), exactly like `never`; static:3 is m3xl
    report = evaluate(small_plan(["never", "tp:1", "m3xl", "static:3"]), tmp_path,
                      progress=False, plots=False)
    by = {spec: [r for r in report.rows if r["spec"] == spec] for spec in report.plan.planners}
    assert outcomes(by["never"]) == outcomes(by["tp:1"])
    assert outcomes(by["m3xl"]) == outcomes(by["static:3"])
    # and the plan is really paired, not trivially equal: the two pairs differ
    assert outcomes(by["never"]) != outcomes(by["m3xl"])
    assert [r["seed"] for r in by["never"]] == [r["seed"] for r in by["m3xl"]]


def test_aggregates_equal_means_of_episode_rows(tmp_path: Path) -> None:
    evaluate(small_plan(["m2xl", "tp:0.05"], episodes=8), tmp_path, progress=False, plots=False)
    with open(tmp_path / "episodes.csv") as fh:
        episodes = list(csv.DictReader(fh))
    with open(tmp_path / "aggregates.csv") as fh:
        aggregates = list(csv.DictReader(fh))
    assert len(episodes) == 16 and len(aggregates) == 2
    doc = json.loads((tmp_path / "results.json").read_text())
    for agg in aggregates:
        mine = [r for r in episodes if r["spec"] == agg["spec"]]
        for ep_col, agg_col in (("success", "success_rate"), ("failed", "failure_rate"),
                                ("timeout", "timeout_rate"), ("localizations",
                                                              "mean_localizations"),
                                ("steps", "mean_steps")):
            assert float(agg[agg_col]) == pytest.approx(
                np.mean([float(r[ep_col]) for r in mine]))
        locs = [float(r["localizations"]) for r in mine]
        assert float(agg["std_localizations"]) == pytest.approx(np.std(locs))
        full = next(a for a in doc["aggregates"] if a["spec"] == agg["spec"])
        assert full["success_rate"] == pytest.approx(float(agg["success_rate"]))
        assert [float(agg["success_lo"]), float(agg["success_hi"])] == pytest.approx(
            full["success_ci95"])
        lo, hi = full["success_ci95"]
        assert lo <= full["success_rate"] <= hi


def test_results_do_not_depend_on_the_number_of_workers(tmp_path: Path) -> None:
    plan = small_plan(["m2xl", "tp:0.05"], episodes=5)
    one = evaluate(plan, tmp_path / "one", workers=1, progress=False, plots=False)
    two = evaluate(plan, tmp_path / "two", workers=2, progress=False, plots=False)
    assert outcomes(one.rows) == outcomes(two.rows)
    strip = [{k: v for k, v in a.items() if not k.startswith("decision_ms")}
             for a in one.aggregates]
    assert strip == [{k: v for k, v in a.items() if not k.startswith("decision_ms")}
                     for a in two.aggregates]


def test_calibrations_run_in_the_workers_one_map_each(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With two workers, a new map's calibration runs in the pool, not in the process that
    checks the plan (it only reads the curves back), each map's curve once."""
    from uwloc.eval.evaluate import check_plan
    from uwloc.planners import calibration

    monkeypatch.setenv("UWLOC_CACHE_DIR", str(tmp_path))  # the spawned workers inherit it

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("calibrated in the parent")

    monkeypatch.setattr(calibration, "play_knobs", refuse)
    settings = [TRAIN, Setting("gen0", {"map": "gen:0", "n_particles": 50})]
    plan = small_plan(["ctp:c=0.3,tasks=4", "ctp:c=0.2,tasks=4"], 2, settings)
    check_plan(plan, workers=2)
    assert len(list((tmp_path / "calibration").glob("*.json"))) == 2
    with pytest.raises(AssertionError, match="in the parent"):  # one worker: here, as before
        check_plan(small_plan(["ctp:c=0.3,tasks=5"], 2, settings), workers=1)


def test_a_reused_env_gives_the_same_episode_as_a_fresh_one() -> None:
    # workers keep envs across tasks: episode order must not matter
    tasks = small_plan(["m2xl"], episodes=3).tasks()
    forward = worker.run_chunk(tasks)
    worker._SETTINGS.clear()
    backward = worker.run_chunk(tasks[::-1])[::-1]
    assert outcomes(forward) == outcomes(backward)


def test_resume_completes_an_interrupted_run_without_redoing_episodes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    plan = small_plan(["m2xl", "never"], episodes=6)
    reference = evaluate(plan, tmp_path / "ref", progress=False, plots=False)

    calls = {"n": 0}
    real = worker.run_chunk

    def dies_after_two(tasks: list, batched: bool = True) -> list:
        calls["n"] += 1
        if calls["n"] > 2:
            raise KeyboardInterrupt
        return real(tasks, batched)

    monkeypatch.setattr("uwloc.eval.backends.run_chunk", dies_after_two)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        evaluate(plan, out, progress=False, plots=False)
    kept = (out / "episodes.jsonl").read_text().splitlines()
    assert 0 < len(kept) < 12
    with open(out / "episodes.jsonl", "a") as fh:
        fh.write('{"setting": "train", "spe')  # a write torn by the crash
    monkeypatch.setattr("uwloc.eval.backends.run_chunk", real)

    with pytest.raises(UwlocError, match="--resume"):
        evaluate(plan, out, progress=False, plots=False)
    done = evaluate(plan, out, resume=True, progress=False, plots=False)
    assert done.ran == 12 - len(kept)
    assert outcomes(done.rows) == outcomes(reference.rows)
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 12

    more = evaluate(small_plan(["m2xl", "never"], episodes=8), out, resume=True,
                    progress=False, plots=False)
    assert more.ran == 4  # only the new episodes
    with pytest.raises(UwlocError, match="other planners"):
        evaluate(small_plan(["m3xl"]), out, resume=True, progress=False, plots=False)


def test_cell_counts_add_up_to_the_episode() -> None:
    plan = grid_plan(["m2xl"], [TRAIN], 2, seed=3, collect_cells=True)
    for row in worker.run_chunk(plan.tasks()):
        counts = np.array(row["cells"])
        assert counts[:, 2].sum() == row["steps"]
        assert counts[:, 3].sum() == row["localizations"]


def test_chunks_never_mix_cells_and_cover_every_task() -> None:
    tasks = small_plan(["m2xl", "never"], episodes=7).tasks()
    chunks = chunked(tasks, workers=2)
    assert [t for c in chunks for t in c] == tasks
    assert all(len({t.cell.key for t in c}) == 1 for c in chunks)


def test_plan_rejects_bad_input() -> None:
    with pytest.raises(UwlocError, match="episodes"):
        grid_plan(["m2xl"], [TRAIN], 0)
    with pytest.raises(UwlocError, match="twice"):
        grid_plan(["m2xl", "m2xl"], [TRAIN], 1)
    with pytest.raises(UwlocError, match="c_hat"):
        grid_plan(["m2xl"], [TRAIN], 1, c_hat=1.5)


def test_wilson_interval_matches_known_values() -> None:
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(100, 100)[1] == 1.0


def test_constraint_verdict_follows_the_evidence() -> None:
    assert check_constraint(20, 100, 0.4).verdict == "holds"
    assert check_constraint(20, 100, 0.4).confidence > 0.999
    assert check_constraint(38, 100, 0.4).verdict == "unclear"  # within budget, not proven
    assert check_constraint(38, 100, 0.4).met
    assert check_constraint(60, 100, 0.4).verdict == "violated"
    assert check_constraint(60, 100, 0.4).confidence < 0.001
    # exact bound: 0 failures in 10 still allows 25.9 % at 95 % (the "rule of three" regime)
    assert upper_bound(0, 10) == pytest.approx(1 - 0.05 ** 0.1)
    assert check_constraint(0, 10, 0.2).verdict == "unclear"


def _children(pid: int) -> set[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return {int(c) for c in path.read_text().split()} if path.exists() else set()


def _alive(pid: int) -> bool:
    """Running, not a zombie (an orphan's exit is reaped by whoever adopts it, or not at all)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc (Linux)")
def test_pool_workers_exit_when_eval_is_killed(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = [sys.executable, "-m", "uwloc.cli", "eval", "--planners", "m3xl,m2xl", "--maps",
            "train", "--episodes", "400", "--workers", "2", "--quiet", "--no-plots",
            "--record-episodes", "none", "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "run" / "episodes.jsonl").exists():  # workers are running
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        children = _children(proc.pid)
        assert len(children) >= 2  # the two workers (and the resource tracker)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # a worker still importing (seconds on a loaded machine) exits when its initializer runs
        deadline = time.monotonic() + 30
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [c for c in children if _alive(c)], "orphaned workers still running"
    finally:
        if proc.poll() is None:
            proc.kill()
        for child in children:  # never leave orphans behind, even when the test fails
            if _alive(child):
                os.kill(child, signal.SIGKILL)


def test_a_planner_that_stalls_is_flagged_in_the_table(tmp_path: Path) -> None:
    stall = Setting("train", {"map": "train", "n_particles": 20, "max_steps": 120})
    report = evaluate(small_plan(["always", "m3xl"], episodes=3, settings=[stall]), tmp_path,
                      progress=False, plots=False)
    by = {a["spec"]: a for a in report.aggregates}
    assert by["always"]["stalls"] and not by["m3xl"]["stalls"]
    table = (tmp_path / "results.md").read_text()
    line = next(row for row in table.splitlines() if "| always" in row)
    assert "1.00 !" in line


def test_the_run_budget_reaches_budget_aware_planners(tmp_path: Path) -> None:
    """``uwloc eval --c-hat`` judges every planner against c_hat and hands it to those that
    pace a budget and name none themselves; a budget in the spec wins."""
    plan = grid_plan(["bp:2", "bp:2,c=0.3"], [TRAIN], 2, seed=100, c_hat=0.2)
    report = evaluate(plan, tmp_path, progress=False, plots=False)
    names = {a["spec"]: a["planner"] for a in report.aggregates}
    assert names == {"bp:2": "bp:2,c=0.2", "bp:2,c=0.3": "bp:2,c=0.3"}


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc (Linux)")
def test_a_pool_worker_busy_in_c_code_dies_with_its_parent() -> None:
    """A worker inside a long C call holds the GIL, so its polling thread cannot run; the
    kernel's parent-death signal kills it anyway."""
    import os
    import signal
    import subprocess
    import sys
    import time

    child = ("from uwloc.eval.worker import init_pool_worker; init_pool_worker(); "
             "print(flush=True); sum(range(10**13))")  # one C loop: the GIL is never released
    parent = ("import subprocess, sys, time; "
              f"p = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=sys.stdout); "
              "print(p.pid, flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    pid = 0
    try:
        assert proc.stdout is not None
        pid = int(proc.stdout.readline())
        assert proc.stdout.readline() == "\n"  # the worker is initialised and now spinning
        time.sleep(0.5)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(pid), "a worker holding the GIL outlived its parent"
    finally:
        if proc.poll() is None:
            proc.kill()
        if pid and _alive(pid):
            os.kill(pid, signal.SIGKILL)


def _untimed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("decision_ms")} for r in rows]


@pytest.mark.parametrize("setting", [TRAIN, Setting("fam", {"map": "gen:0-3", "n_particles": 50,
                                                            "max_steps": 60})])
def test_batched_chunks_give_the_per_episode_rows(setting: Setting) -> None:
    """A chunk run on the vector env (heuristics as replicas, the RL adapter with one LSTM
    pass, shields) gives the rows of its episodes run one by one, timing aside; episodes
    ending at different steps included (the chunk's envs take no further seeds)."""
    plan = grid_plan(["tp:0.02", "m2xl", "bp:2", "riskrl", "baserl:shield=1,c=0.3",
                      "riskrl:shield=floor,c=0.2"], [setting], 7, seed=40, c_hat=0.3)
    for cell in plan.cells:
        tasks = [t for t in plan.tasks() if t.cell == cell]
        batched = worker.run_chunk(tasks)
        alone = worker.run_chunk(tasks, batched=False)
        assert _untimed(batched) == _untimed(alone), cell.planner
        assert all(r["decision_ms_shared"] > 1 for r in batched)
        assert all(r["decision_ms_shared"] == 1 for r in alone)
        assert len({r["steps"] for r in batched}) > 1


def test_the_schedule_batched_on_its_envs_gives_the_per_episode_rows() -> None:
    """``sched`` reads its env, yet batches: bound to the chunk's envs, the gaps of envs that
    fix at the same step planned in one call, the rows those of its episodes one by one."""
    plan = grid_plan(["sched:price=40"], [TRAIN], 6, seed=11)
    batched = worker.run_chunk(plan.tasks())
    alone = worker.run_chunk(plan.tasks(), batched=False)
    assert _untimed(batched) == _untimed(alone)
    assert all(r["decision_ms_shared"] > 1 for r in batched)
    assert {r["planner"] for r in batched} == {"sched:price=40"}


def test_planners_that_read_the_env_keep_the_per_episode_path() -> None:
    from uwloc.planners.base import Replicas, make_batch
    from uwloc.sim.env import LocalizeEnv

    env = LocalizeEnv(**TRAIN.env)
    assert make_batch("ccpomcp:sims=10", 3, env_config=env.config, env=env) is None
    assert isinstance(make_batch("m3xl", 3), Replicas)
    plan = grid_plan(["ccpomcp:sims=10"], [TRAIN], 2, seed=5)
    rows = worker.run_chunk(plan.tasks())
    assert [r["decision_ms_shared"] for r in rows] == [1.0, 1.0]


def test_a_pool_worker_orphaned_before_its_initializer_exits() -> None:
    """A spawned worker imports for seconds before its initializer runs; a parent killed in
    that window has already been replaced by the orphan's adopter, so the worker must judge by
    the pid its parent passed, not by the parent it finds (it would wait on its queue
    forever)."""
    import subprocess
    import sys

    gone = ("import os; from uwloc.eval.worker import init_pool_worker; "
            "init_pool_worker(os.getppid() + 10**7); print('still here')")  # no such parent
    done = subprocess.run([sys.executable, "-c", gone], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1 and "still here" not in done.stdout
    assert "Traceback" not in done.stderr  # it exited on purpose
