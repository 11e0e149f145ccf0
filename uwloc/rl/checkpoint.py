"""Checkpoint files: written atomically, read with ``torch.load(weights_only=True)``.

Two kinds share one envelope ``{"format": FORMAT, "kind": ..., ...}``:

- ``trainer``: everything a run needs to continue exactly (networks, optimisers, temperature,
  lambda and its window, the replay, RNG states, counters), written as ``last.pt``;
- ``policy``: the actor, the config it needs to act, and how it scored; small, shipped.

Anything else (a truncated file, a foreign pickle, another format version, a kind mismatch)
raises :class:`UwlocError` naming the file, in one line that never suggests unsafe loading. A
folder that holds a policy (an exported one: ``policy.pt``; a run: ``best.pt``) stands for it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch

from uwloc.atomic import atomic_path
from uwloc.errors import UwlocError
from uwloc.rl.config import RunConfig, run_config_from_dict
from uwloc.rl.networks import make_actor
from uwloc.rl.policy import RecurrentPolicy

FORMAT = "uwloc-rl/1"
KINDS = ("trainer", "policy")
POLICY_FILES = ("policy.pt", "best.pt")  # what a folder passed as a checkpoint holds


def save(path: str | Path, kind: str, payload: dict[str, Any]) -> Path:
    """Write ``payload`` under the envelope to a temporary name, then rename."""
    if kind not in KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r}")
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, "kind": kind, **payload}, tmp)
    return path


def file_digest(path: str | Path) -> str:
    """A short digest of a checkpoint file's bytes: what names a policy in caches and
    records (its imagined curves, a run's calibrated score)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def resolve(path: str | Path) -> Path:
    """The checkpoint file ``path`` names: itself, or the policy in a folder."""
    path = Path(path)
    if path.is_dir():
        for name in POLICY_FILES:
            if (path / name).is_file():
                return path / name
        raise UwlocError(f"{path}: a folder without a policy (no {' or '.join(POLICY_FILES)})")
    return path


def load(path: str | Path, kind: str | None = None) -> dict[str, Any]:
    """Read a checkpoint; ``kind`` ``"policy"`` also accepts a trainer checkpoint (its
    policy part is extracted by :func:`policy_payload`)."""
    path = resolve(path)
    if not path.is_file():
        raise UwlocError(f"{path}: no such checkpoint file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # truncated, corrupt, or content that is not plain tensors and data;
        # torch's own message advises weights_only=False, which would run arbitrary code
        raise UwlocError(f"{path}: not a readable uwloc checkpoint (truncated, corrupt, or "
                         f"not a file uwloc wrote)") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise UwlocError(f"{path}: checkpoint format {found!r}, expected {FORMAT!r}")
    if kind == "trainer" and data.get("kind") != "trainer":
        raise UwlocError(f"{path}: a {data.get('kind')!r} checkpoint cannot resume training "
                         f"(use the run's last.pt)")
    return data


def policy_payload(data: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """The ``config`` and ``actor`` of a policy or trainer checkpoint."""
    try:
        if data["kind"] == "policy":
            return {"config": data["config"], "actor": data["actor"],
                    "meta": data.get("meta", {})}
        modules = data["agent"]["modules"]
        return {"config": data["config"], "actor": modules["actor"],
                "meta": {"env_steps": data["counters"]["env_steps"]}}
    except (KeyError, TypeError) as exc:
        raise UwlocError(f"{path}: checkpoint lacks {exc}") from None


def load_policy(path: str | Path) -> tuple[RecurrentPolicy, RunConfig, dict[str, Any]]:
    """A ready-to-act policy (greedy by default, at the decision threshold it was selected
    with) from a policy or trainer checkpoint."""
    path = resolve(path)
    part = policy_payload(load(path), path)
    config = run_config_from_dict(part["config"], f"{path}: config")
    actor = make_actor(config.features.dim, config.net, config.features)
    try:
        actor.load_state_dict(part["actor"])
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise UwlocError(f"{path}: actor weights do not match its config "
                         f"({str(exc).splitlines()[0]})") from None
    actor.eval()
    meta = dict(part["meta"])
    threshold = float(meta.get("threshold", 0.5))  # the decision rule it was selected with
    if not 0.0 < threshold < 1.0:
        raise UwlocError(f"{path}: decision threshold {threshold!r} is not in (0, 1)")
    policy = RecurrentPolicy(actor, config.features, config.net, threshold,
                             config.sac.mask_repeat_localize)
    return policy, config, meta
