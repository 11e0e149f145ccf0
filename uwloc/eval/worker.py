"""The code that runs inside every worker (local process, Ray task, or the main process).

A worker keeps one env per configuration and one planner per (spec, env) for its lifetime:
building an env on a harbour takes up to half a second, an episode a few tens of
milliseconds. Reuse is safe because ``env.reset(seed)`` reseeds every noise stream and
``planner.reset(seed)`` forgets the previous episode, so a row depends only on its task.

A chunk of several episodes whose planner acts on observations alone (heuristics, the RL
adapter, shields; :func:`uwloc.planners.base.make_batch`), or has a batch bound to the envs
it reads (``sched``), runs all at once on a vector env
(:func:`uwloc.planners.episode.run_batched`), which gives the same rows, timing aside; the
others (CC-POMCP, which reads the env) and chunks that count cells run episode by episode.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from uwloc.cache import Memo
from uwloc.eval.plan import Setting, Task
from uwloc.planners.base import LOCALIZE, Planner, PlannerBatch, make_batch, make_planner
from uwloc.planners.episode import EpisodeResult, run_batched, run_episode
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv

LATENCY_DECIMALS = 5  # 10 ns: keeps rows small without hiding sub-microsecond planners
_in_pool = False  # set in pool processes, which must not each start a thread per core
PARENT_POLL_S = 0.5  # how often a pool process checks that the process that started it lives


@dataclass
class _Setting:
    """One env configuration and the planners built on it (evicted together): ``env`` for
    single episodes, and ``env`` with ``more`` envs for batched chunks."""

    env: LocalizeEnv
    planners: dict[tuple[str, float], Planner] = field(default_factory=dict)
    batches: dict[tuple[str, float, int], PlannerBatch | None] = field(default_factory=dict)
    more: list[LocalizeEnv] = field(default_factory=list)
    vectors: dict[int, LocalizeVectorEnv] = field(default_factory=dict)

    def planner(self, spec: str, c_hat: float) -> Planner:
        """The planner of ``spec``; a budget-aware one without c in its spec gets ``c_hat``."""
        key = (spec, c_hat)
        if key not in self.planners:
            self.planners[key] = make_planner(spec, env_config=self.env.config, env=self.env,
                                              c_hat=c_hat)
            _one_thread()
        return self.planners[key]

    def batch(self, spec: str, c_hat: float, n: int) -> PlannerBatch | None:
        """``spec`` acting for ``n`` envs, or None where it must run episode by episode."""
        key = (spec, c_hat, n)
        if key not in self.batches:
            self.batches[key] = make_batch(spec, n, env_config=self.env.config, env=self.env,
                                           c_hat=c_hat)
            _one_thread()
        return self.batches[key]

    def vector(self, n: int) -> LocalizeVectorEnv:
        """A vector env of ``n`` envs of this setting: ``env`` and ``n - 1`` of ``more``."""
        if n not in self.vectors:
            while len(self.more) < n - 1:
                self.more.append(LocalizeEnv(self.env.config))
            self.vectors[n] = LocalizeVectorEnv.of([self.env, *self.more[: n - 1]])
        return self.vectors[n]


# a sweep has a handful of settings; more than this are evicted least recently used first
_SETTINGS: Memo[str, _Setting] = Memo(8)


def _setting(setting: Setting) -> _Setting:
    return _SETTINGS.get(setting.env_key, lambda: _Setting(LocalizeEnv(**setting.env)))


def _one_thread() -> None:
    """One torch thread per pool process (a planner may just have imported torch)."""
    if "torch" in sys.modules and _in_pool:
        sys.modules["torch"].set_num_threads(1)


def prepare(setting: Setting, cells: list[tuple[str, float]]) -> None:
    """Build the planners ``(spec, c_hat)`` on ``setting``'s env, for their calibrations
    (``ctp``, ``sched``, ``calibrate=map``): computed here and cached on disk, where the
    parent reads them back (:func:`uwloc.eval.evaluate.check_plan`, one map per worker)."""
    env = _setting(setting).env
    for spec, c_hat in cells:
        make_planner(spec, env_config=env.config, env=env, c_hat=c_hat)


def init_pool_worker(parent: int | None = None) -> None:
    """Initializer of pool processes: each is one core's worth of work, and each exits when
    the process that started it dies. A pool worker waits on a task queue whose write end it
    holds itself, so after a kill -9 of ``uwloc eval`` it would otherwise wait forever.
    ``parent``: the pid of that process, as it passed it (its own ``os.getpid()``): a spawned
    worker imports for seconds before this runs, and a parent that died meanwhile has already
    been replaced by whoever adopted the orphan (None: the parent now)."""
    global _in_pool
    _in_pool = True
    parent = os.getppid() if parent is None else parent
    _killed_with_parent()  # from now on the kernel kills it with its parent ...
    if os.getppid() != parent:  # ... which may have died before
        os._exit(1)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True,
                     name="uwloc-exit-with-parent").start()


def _killed_with_parent() -> None:
    """Linux: ask the kernel to SIGKILL this process when its parent dies (PR_SET_PDEATHSIG).
    The polling thread below cannot run while a long C call (a numba compile, MuJoCo) holds
    the GIL; the kernel needs no GIL. Elsewhere the polling thread is all there is."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _exit_with_parent(parent: int) -> None:
    """Poll the parent pid: an orphan is re-parented (to init or a subreaper), so it changes."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


class CellCounter:
    """Decisions and localizations per grid cell of the belief mean before each decision."""

    def __init__(self, env: LocalizeEnv) -> None:
        self.env = env
        self.counts: dict[tuple[int, int], list[int]] = {}
        self._mean: np.ndarray | None = None

    def on_reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self._mean = np.array(info["belief_mean"], dtype=float)

    def on_step(self, t: int, obs: np.ndarray, action: int, reward: float,
                info: dict[str, Any]) -> None:
        assert self._mean is not None
        row, col = (int(v) for v in self.env.map.cell_of(self._mean))
        entry = self.counts.setdefault((row, col), [0, 0])
        entry[0] += 1
        entry[1] += int(action == LOCALIZE)
        self._mean = np.array(info["belief_mean"], dtype=float)

    def rows(self) -> list[list[int]]:
        return [[r, c, n, k] for (r, c), (n, k) in sorted(self.counts.items())]


def run_task(task: Task) -> dict[str, Any]:
    """One episode as a flat JSON-ready row (``decision_ms`` kept for latency percentiles)."""
    cell = task.cell
    setting = _setting(cell.setting)
    env, planner = setting.env, setting.planner(cell.planner, cell.c_hat)
    counter = CellCounter(env) if cell.collect_cells else None
    result = run_episode(env, planner, task.seed,
                         on_step=counter.on_step if counter else None,
                         on_reset=counter.on_reset if counter else None)
    row = _row(task, result)
    if counter is not None:
        row["cells"] = counter.rows()
    return row


def _row(task: Task, result: EpisodeResult) -> dict[str, Any]:
    row: dict[str, Any] = {"setting": task.cell.setting.name, "spec": task.cell.planner,
                           "episode": task.episode, **asdict(result)}
    row["decision_ms"] = [round(v, LATENCY_DECIMALS) for v in result.decision_ms]
    return row


def run_chunk(tasks: list[Task], batched: bool = True) -> list[dict[str, Any]]:
    """A few consecutive episodes of one cell (the unit every back-end schedules): with
    ``batched``, all at once on a vector env where the planner acts on observations alone;
    else one by one."""
    cell = tasks[0].cell if tasks else None
    if cell is None or len(tasks) == 1 or cell.collect_cells or not batched:
        return [run_task(t) for t in tasks]
    setting = _setting(cell.setting)
    planners = setting.batch(cell.planner, cell.c_hat, len(tasks))
    if planners is None:
        return [run_task(t) for t in tasks]
    results = run_batched(setting.vector(len(tasks)), planners, [t.seed for t in tasks])
    return [_row(t, r) for t, r in zip(tasks, results, strict=True)]

