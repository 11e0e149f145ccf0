"""The Ray back-end on a local instance runs the same episodes as the local pool."""

from __future__ import annotations

from pathlib import Path

import pytest

from uwloc.eval.evaluate import evaluate
from uwloc.eval.plan import Setting, grid_plan

ray = pytest.importorskip("ray")  # in the dev extras, so CI runs this (~15 s on 2 cores)


def test_ray_backend_matches_the_local_pool(tmp_path: Path) -> None:
    plan = grid_plan(["m2xl", "tp:0.05"], [Setting("train", {"map": "train", "n_particles": 50})],
                     4, seed=7)
    local = evaluate(plan, tmp_path / "local", workers=2, progress=False, plots=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = evaluate(plan, tmp_path / "ray", backend="ray", progress=False, plots=False)
    finally:
        ray.shutdown()
    keys = ("setting", "spec", "episode", "seed", "success", "failure", "timeout",
            "localizations", "steps", "episode_return", "sim_time")
    assert [tuple(r[k] for k in keys) for r in remote.rows] == \
        [tuple(r[k] for k in keys) for r in local.rows]
    assert remote.ran == 8
