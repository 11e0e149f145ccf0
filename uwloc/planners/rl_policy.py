"""RL policies (RiskRL, BaseRL, any checkpoint) as planners of the common interface.

``riskrl`` and ``baserl`` load the policies shipped in ``uwloc/assets/policies/<algo>_train``
(``riskrl:NAME`` picks ``<algo>_NAME``); ``rl:PATH`` or a spec that looks like a path loads a
policy or trainer checkpoint, or the folder of one (an exported policy, a run directory).
Planners act greedily (the most likely action), on one CPU thread: a batch-of-one LSTM step is
faster without thread hand-offs, and evaluation runs many workers.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uwloc.errors import UwlocError
from uwloc.planners.base import register
from uwloc.rl.checkpoint import load_policy, resolve
from uwloc.rl.policy import PolicyState, RecurrentPolicy

POLICIES_DIR = Path(__file__).resolve().parent.parent / "assets" / "policies"
POLICY_FILE = "policy.pt"


class RLPlanner:
    """A recurrent policy that keeps its own LSTM state between ``act`` calls.

    ``lagrange_multiplier`` is the lambda the policy was selected at (RiskRL; None for BaseRL
    and for checkpoints that did not record it), so recordings can plot it.
    """

    def __init__(self, policy: RecurrentPolicy, name: str,
                 lagrange_multiplier: float | None = None) -> None:
        self.policy = policy
        self.name = name
        self.lagrange_multiplier = lagrange_multiplier
        self._state: PolicyState | None = None

    def reset(self, seed: int | None = None) -> None:
        self._state = self.policy.initial_state(1)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        actions, self._state = self.policy.predict(obs, self._state, deterministic=True)
        return int(actions[0])


def shipped_policy_path(algo: str, name: str | None = None) -> Path:
    return POLICIES_DIR / f"{algo}_{name or 'train'}" / POLICY_FILE


def planner_from_checkpoint(path: str | Path, name: str | None = None) -> RLPlanner:
    torch.set_num_threads(1)
    file = resolve(path)
    policy, config, meta = load_policy(file)
    lam = _selected_lambda(file, meta) if config.constraint.enabled else None
    return RLPlanner(policy, name or f"{config.algo}:{Path(path).name}", lam)


def _selected_lambda(path: Path, meta: dict[str, Any]) -> float | None:
    """lambda from the checkpoint, else from the training curve (``evals.csv``) beside it, at
    the screening the policy came from (policies selected before lambda was stored)."""
    if meta.get("lambda") is not None:
        return float(meta["lambda"])
    screening = (meta.get("eval") or {}).get("eval")
    curve = path.parent / "evals.csv"
    if screening is None or not curve.is_file():
        return None
    with open(curve, newline="") as fh:
        for row in csv.DictReader(fh):
            if int(float(row["eval"])) == int(screening):
                return float(row["lambda"])
    return None


def _shipped(algo: str, arg: str | None) -> RLPlanner:
    path = shipped_policy_path(algo, arg)
    if not path.is_file():
        have = sorted(p.name for p in POLICIES_DIR.glob(f"{algo}_*") if p.is_dir())
        raise UwlocError(f"no shipped {algo} policy {path.parent.name!r} (have: "
                         f"{', '.join(have) or 'none'}); train one with `uwloc train --algo "
                         f"{algo} --export {path.parent}`")
    return planner_from_checkpoint(path, algo if arg is None else f"{algo}:{arg}")


@register("riskrl")
def _riskrl(arg: str | None, ctx: dict[str, Any]) -> RLPlanner:
    return _shipped("riskrl", arg)


@register("baserl")
def _baserl(arg: str | None, ctx: dict[str, Any]) -> RLPlanner:
    return _shipped("baserl", arg)


@register("rl")
def _rl(arg: str | None, ctx: dict[str, Any]) -> RLPlanner:
    if not arg:
        raise UwlocError("planner 'rl' needs a checkpoint path: rl:runs/NAME/best.pt")
    return planner_from_checkpoint(arg)
