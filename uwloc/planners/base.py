"""The one interface of every high-level planner, and the registry that builds them by name.

A planner chooses MOVE (0) or LOCALIZE (1) from the observation ``[p_hat, d_hat]`` and, if it
is model-based, from ``info`` (particles, path, ...). It carries its own memory (counters,
recurrent state) and is reset at the start of every episode. Evaluation, recording and
benchmarks treat all planners alike; a new planner is one file that calls :func:`register`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from uwloc.errors import UwlocError

MOVE, LOCALIZE = 0, 1


@runtime_checkable
class Planner(Protocol):
    """What evaluation needs from a planner."""

    name: str

    def reset(self, seed: int | None = None) -> None:
        """Forget the last episode; ``seed`` seeds any randomness of the planner itself."""

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        """MOVE (0) or LOCALIZE (1) for the current step."""


class PlannerBatch(Protocol):
    """One planner spec acting for ``n`` envs at once; env ``k``'s episode is the one the
    planner alone would play in it. ``slots`` name the envs of a call (distinct, < ``n``).
    A batch of a planner that reads its env (``sched``) also has ``bind(envs)``: the
    vector env's envs, slot ``k`` acting for ``envs[k]`` (:func:`run_batched` binds it)."""

    name: str
    n: int

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        """New episodes in ``slots``, as :meth:`Planner.reset` with each seed."""

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        """Actions (k,) for the observations (k, 2) and infos of envs ``slots``."""


class Replicas:
    """The generic :class:`PlannerBatch`: one planner per env, each acting on its own."""

    def __init__(self, planners: Sequence[Planner]) -> None:
        if not planners:
            raise UwlocError("a planner batch needs at least one planner")
        self.planners = list(planners)
        self.name = self.planners[0].name
        self.n = len(self.planners)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        for k, seed in zip(slots, seeds, strict=True):
            self.planners[k].reset(seed)

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        return np.array([int(self.planners[k].act(o, info))
                         for k, o, info in zip(slots, obs, infos, strict=True)], dtype=np.int64)


def make_batch(spec: str, n: int, **context: Any) -> PlannerBatch | None:
    """A :class:`PlannerBatch` of ``spec`` for ``n`` envs, or None where the planner does not
    act on ``(obs, info)`` alone and offers no batch that reads the envs it is bound to
    (CC-POMCP: run it episode by episode)."""
    return batch_of(make_planner(spec, **context), n, lambda: make_planner(spec, **context))


def batch_of(planner: Planner, n: int, another: Callable[[], Planner]) -> PlannerBatch | None:
    """``planner`` for ``n`` envs: its own ``batch(n)`` where it has one, else
    :class:`Replicas` of it and ``n - 1`` planners from ``another()`` where it acts on
    observations alone, else None."""
    batch = getattr(planner, "batch", None)
    if batch is not None:
        return batch(n)  # type: ignore[no-any-return]
    if not getattr(planner, "acts_on_observations", False):
        return None
    return Replicas([planner, *(another() for _ in range(n - 1))])


Factory = Callable[[str | None, dict[str, Any]], Planner]
_REGISTRY: dict[str, Factory] = {}
# planners living in modules with heavy imports (torch) are registered on first use
_LAZY: dict[str, str] = {
    "riskrl": "uwloc.planners.rl_policy",
    "baserl": "uwloc.planners.rl_policy",
    "rl": "uwloc.planners.rl_policy",
    "ccpomcp": "uwloc.planners.ccpomcp",
    "ctp": "uwloc.planners.calibration",
    "sched": "uwloc.planners.schedule",
}


def register(name: str) -> Callable[[Factory], Factory]:
    """Decorator: ``@register("m2xl")`` on ``factory(arg, context) -> Planner``."""

    def deco(factory: Factory) -> Factory:
        _REGISTRY[name] = factory
        return factory

    return deco


def planner_names() -> list[str]:
    _load_builtin()
    return sorted(set(_REGISTRY) | set(_LAZY))


def make_planner(spec: str, **context: Any) -> Planner:
    """Build a planner from a spec: ``m3xl``, ``tp:0.2``, ``bp:2,c=0.2``, ``ccpomcp:sims=2000``,
    ``riskrl``, or a path to an RL checkpoint. ``context`` carries things like the env config."""
    _load_builtin()
    spec = spec.strip()
    if not spec:
        raise UwlocError("empty planner name")
    name, _, arg = spec.partition(":")
    key = name.lower()
    if key not in _REGISTRY and key in _LAZY:
        _import_lazy(key, name)
    if key in _REGISTRY:
        return _REGISTRY[key](arg or None, context)
    if _looks_like_path(spec):
        _import_lazy("rl", spec)
        return _REGISTRY["rl"](spec, context)
    raise UwlocError(
        f"unknown planner {spec!r}; known: {', '.join(planner_names())}, or a checkpoint path"
    )


def parse_args(arg: str | None, where: str) -> tuple[list[str], dict[str, str]]:
    """``v,v,k=v,k=v`` planner arguments: positional values first, then keywords (strings; a
    planner converts its own). ``bp:2,c=0.2`` gives ``(["2"], {"c": "0.2"})``."""
    if not arg:
        return [], {}
    positional: list[str] = []
    keywords: dict[str, str] = {}
    for part in (p.strip() for p in arg.split(",")):
        if "=" in part:
            k, v = part.split("=", 1)
            keywords[k.strip()] = v.strip()
        elif keywords:
            raise UwlocError(f"{where}: positional argument {part!r} after keyword arguments "
                             "(each must read key=value)")
        elif part:
            positional.append(part)
        else:
            raise UwlocError(f"{where}: empty argument in {arg!r}")
    return positional, keywords


def parse_kwargs(arg: str | None, where: str) -> dict[str, str]:
    """``k=v,k=v`` planner arguments as strings (a planner converts its own)."""
    positional, keywords = parse_args(arg, where)
    if positional:
        raise UwlocError(f"{where}: argument {positional[0]!r} must read key=value")
    return keywords


def kwarg_number(kwargs: dict[str, str], key: str, where: str) -> float:
    """Keyword ``key`` of a spec as a float, or one clear error naming ``where``."""
    try:
        return float(kwargs[key])
    except ValueError:
        raise UwlocError(f"{where}: {key} must be a number, got {kwargs[key]!r}") from None


def kwarg_fraction(kwargs: dict[str, str], key: str, where: str) -> float:
    """Keyword ``key`` of a spec as a number in [0, 1) (a margin, a skip, an aim), or one
    clear error naming ``where``."""
    value = kwarg_number(kwargs, key, where)
    if not 0.0 <= value < 1.0:
        raise UwlocError(f"{where}: {key} must lie in [0, 1), got {value:g}")
    return value


def _import_lazy(key: str, what: str) -> None:
    try:
        importlib.import_module(_LAZY[key])
    except ImportError as exc:
        raise UwlocError(f"planner {what!r} is not available: {exc}") from None
    if key not in _REGISTRY:
        raise UwlocError(f"planner {what!r} is not available: {_LAZY[key]} did not register it")


def _looks_like_path(spec: str) -> bool:
    return "/" in spec or spec.endswith((".pt", ".ckpt")) or spec.startswith(".")


def _load_builtin() -> None:
    importlib.import_module("uwloc.planners.heuristics")
