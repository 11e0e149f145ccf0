"""Where chunks of episodes run: this process, a local process pool, or a Ray cluster.

Every back-end runs the same :func:`uwloc.eval.worker.run_chunk` on the same chunks and hands
each chunk's rows to ``on_rows`` as soon as it finishes (in completion order; the caller
sorts). Results therefore cannot depend on the back-end or the number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from uwloc.errors import UwlocError
from uwloc.eval.plan import Setting, Task
from uwloc.eval.worker import init_pool_worker, prepare, run_chunk

OnRows = Callable[[list[dict[str, Any]]], None]
BACKENDS = ("local", "ray")


def run_inline(chunks: list[list[Task]], on_rows: OnRows, batched: bool = True) -> None:
    for chunk in chunks:
        on_rows(run_chunk(chunk, batched))


def _pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` fresh processes (spawned: no inherited MuJoCo or torch state), each ending
    with this one."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(
        "spawn"), initializer=init_pool_worker, initargs=(os.getpid(),))


def prepare_in_pool(groups: list[tuple[Setting, list[tuple[str, float]]]],
                    workers: int) -> None:
    """:func:`~uwloc.eval.worker.prepare` of each setting's planners, the settings spread
    over a pool of ``workers``: a calibration per map, the maps in parallel. The first error
    is raised as it was (a bad spec fails as it would in this process)."""
    pool = _pool(min(workers, len(groups)))
    try:
        for future in [pool.submit(prepare, setting, cells) for setting, cells in groups]:
            future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_pool(chunks: list[list[Task]], workers: int, on_rows: OnRows,
             batched: bool = True) -> None:
    """A pool of ``workers`` fresh processes (:func:`_pool`) running the chunks."""
    pool = _pool(workers)
    try:
        pending = {pool.submit(run_chunk, chunk, batched) for chunk in chunks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                on_rows(future.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UwlocError("--backend ray needs Ray: pip install 'uwloc[ray]' "
                         "(or pip install ray)") from None
    return ray


def run_ray(chunks: list[list[Task]], on_rows: OnRows, address: str | None = None,
            num_cpus: int | None = None, batched: bool = True) -> None:
    """Chunks as Ray tasks (one CPU each). Joins ``address`` (a running cluster, ``auto``), or
    starts a local instance when none is given and none is running; a Ray session that was
    already initialised is used as it is and left running."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        try:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=num_cpus, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise UwlocError(f"--backend ray: could not connect to Ray at "
                             f"{address or 'a new local instance'}: {exc}") from None
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=2)(run_chunk)
        pending = [remote.remote(chunk, batched) for chunk in chunks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    rows = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, UwlocError):  # a user error, not a cluster failure
                        raise UwlocError(str(cause)) from None
                    raise
                on_rows(rows)
    finally:
        if started:
            ray.shutdown()


def run_chunks(chunks: list[list[Task]], on_rows: OnRows, workers: int = 1,
               backend: str = "local", address: str | None = None,
               batched: bool = True) -> None:
    """``batched``: chunks may run on the vector env (:func:`uwloc.eval.worker.run_chunk`)."""
    if backend not in BACKENDS:
        raise UwlocError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if workers < 1:
        raise UwlocError(f"--workers must be at least 1, got {workers}")
    if backend == "ray":
        run_ray(chunks, on_rows, address, num_cpus=workers, batched=batched)
    elif workers == 1 or len(chunks) <= 1:
        run_inline(chunks, on_rows, batched)
    else:
        run_pool(chunks, min(workers, len(chunks)), on_rows, batched)
