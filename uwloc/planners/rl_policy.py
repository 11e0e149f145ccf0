"""RL policies (RiskRL, BaseRL, any checkpoint) as planners of the common interface.

``riskrl`` and ``baserl`` load the policies shipped in ``uwloc/assets/policies/<algo>_train``
(``riskrl:NAME`` picks ``<algo>_NAME``); ``rl:PATH`` or a spec that looks like a path loads a
policy or trainer checkpoint, or the folder of one (an exported policy, a run directory).
Planners act greedily (the most likely action), on one CPU thread: a batch-of-one LSTM step is
faster without thread hand-offs, and evaluation runs many workers.

Keyword specs: ``riskrl:c=0.2`` runs a budget-aware policy at c_hat 0.2 (plain ``riskrl``:
0.4, or the ``c_hat`` of ``make_planner``'s context, which ``uwloc eval --c-hat`` sets);
``shield=1`` applies :func:`~uwloc.planners.shield.shielded` before the action is committed to
the policy's memory; ``split=map`` gives each episode its share of the map's budget
(:mod:`uwloc.planners.budget_split`: the easy routes pay for the hard ones, so the map's mean
keeps c_hat); ``name=paper`` picks ``riskrl_paper``. A budget-blind policy takes ``c`` only with
the shield (which is what uses it).

:meth:`RLPlanner.batch` acts for many envs with one LSTM pass (:class:`RLBatch`, evaluation's
batched path). Its probabilities may differ from the one-env pass in the last float32 bit
(the matrix kernels block a batch differently), so an action could in principle differ where
P(localize) lies within about 1e-7 of the decision threshold; the evaluation tests and the
capture compare rows of both paths and find them equal.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch

from uwloc.errors import UwlocError
from uwloc.planners import calibration
from uwloc.planners.base import (
    LOCALIZE,
    MOVE,
    kwarg_fraction,
    kwarg_number,
    parse_kwargs,
    register,
)
from uwloc.planners.budget_split import BudgetSplit, budget_split
from uwloc.planners.shield import (
    SHIELDS,
    check_budget,
    check_env_gives,
    check_floor_lm,
    info_value,
    reserve,
    shielded,
)
from uwloc.rl.checkpoint import file_digest, load_policy
from uwloc.rl.features import observation
from uwloc.rl.policy import PolicyState, RecurrentPolicy, choose

POLICIES_DIR = Path(__file__).resolve().parent.parent / "assets" / "policies"
POLICY_FILE = "policy.pt"
DEFAULT_C = 0.4  # plain ``riskrl``: the paper's c_hat
SPEC_KEYS = ("name", "c", "shield", "split", "margin", "threshold", "skip", "calibrate", "over",
             "tasks", "mix")
SPLITS = ("0", "map")


class RLPlanner:
    """A recurrent policy that keeps its own LSTM state between ``act`` calls.

    ``lagrange_multiplier`` is the lambda the policy was selected at (RiskRL; None for BaseRL
    and for checkpoints that did not record it), so recordings can plot it. ``c_hat``: the
    budget a budget-aware policy is given and the shield keeps (None: neither applies).
    ``split``: the map's budget split over its routes; each episode then plays at its own
    share of it (``episode_c``), read from the first ``info["floor_lm"]`` of the episode; a
    route whose share is no more than its floor plays the floor's own play (a fix before
    every move, as ``static:1``): nothing is left to spend on it. ``skip``: no LOCALIZE
    before a move whose ``p_hat`` is at most this, whoever asks for it (the policy, the shield,
    the floor play; None: any may): with exact fixes a fix taken later, once the risk shows,
    leaves the same belief, so one taken where the next move risks next to nothing buys next
    to nothing.
    """

    acts_on_observations: ClassVar[bool] = True  # batches as RLBatch

    def __init__(self, policy: RecurrentPolicy, name: str,
                 lagrange_multiplier: float | None = None, c_hat: float | None = None,
                 shield: str = "", split: BudgetSplit | None = None,
                 skip: float | None = None) -> None:
        if (policy.features.budget or shield) and c_hat is None:
            raise UwlocError(f"{name}: a budget-aware or shielded policy needs a c_hat")
        if split is not None and split.c_hat != c_hat:
            raise UwlocError(f"{name}: the budget split is of c={split.c_hat:g}, not {c_hat}")
        self.policy = policy
        self.name = name
        self.lagrange_multiplier = lagrange_multiplier
        self.c_hat = c_hat
        self.shield = shield
        self.split = split
        self.skip = skip
        self.episode_c = c_hat  # this episode's budget: c_hat, or its share of the split
        self._state: PolicyState | None = None
        self._last = MOVE
        self._fresh = True
        self._strict = False  # this episode localizes before every move

    def reset(self, seed: int | None = None) -> None:
        self._state = self.policy.initial_state(1, self.c_hat)
        self._last = MOVE
        self._fresh = True
        self._strict = False

    def share(self, info: dict[str, Any]) -> tuple[float | None, bool]:
        """The budget of the episode that ``info`` (its first) starts, c_hat or the split's
        share for the route's floor, and whether that share leaves nothing above the floor."""
        if self.split is None:
            return self.c_hat, False
        floor = info_value(info, "floor_lm", f"{self.name}: split=map")
        return self.split.episode_budget(floor), not self.split.spares(floor)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        if self._state is None:
            self.reset()
        assert self._state is not None
        if self._fresh:
            self.episode_c, self._strict = self.share(info)
            if self.episode_c is not None:
                self._state.tracker.set_budget(0, self.episode_c)
            if self._strict:
                self._last = LOCALIZE  # the start is known exactly: move first
            self._fresh = False
        x = observation(obs, info, self.policy.features)[None]  # (1, obs_dim)
        p, state = self.policy.probabilities(x, self._state)
        action = int(choose(p, np.ones(1, dtype=bool), None, self.policy.threshold)[0])
        if self.overrules:
            action = self._overruled(action, float(x[0, 0]), info,
                                     float(state.tracker.spent[0]), self._last, self.episode_c,
                                     self._strict)
        # the action really taken is what the policy's memory records
        self._state = RecurrentPolicy.commit(x, np.array([action]), state)
        self._last = action
        return action

    @property
    def overrules(self) -> bool:
        """Does anything overrule the policy's action (the shield, the split, ``skip``)?"""
        return bool(self.shield) or self.split is not None or self.skip is not None

    def _overruled(self, action: int, p_hat: float, info: dict[str, Any], tracked: float,
                   last: int, c: float | None, strict: bool) -> int:
        """The action taken: MOVE where ``p_hat`` is at most ``skip``; else the floor's play
        where the episode is ``strict`` (a MOVE only right after a LOCALIZE, the start
        counting as one, as for ``static:1``), else the shield's verdict on ``action`` at the
        episode's budget ``c`` (the ledger from ``info``, else the tracker's), else
        ``action``."""
        if self.skip is not None and p_hat <= self.skip:
            return MOVE
        if strict:
            return MOVE if last == LOCALIZE else LOCALIZE
        if not self.shield:
            return action
        assert c is not None
        spent = float(info.get("risk_spent", tracked))
        return shielded(action, p_hat, spent, c, last, reserve(self.shield, info))

    def batch(self, n: int) -> RLBatch:
        """This policy acting for ``n`` envs at once (its own state is left alone)."""
        return RLBatch(self, n)


class RLBatch:
    """An :class:`RLPlanner` for ``n`` envs: one LSTM pass over all ``n`` rows per call (idle
    rows blank, as in training's collection), the shield applied env by env."""

    def __init__(self, planner: RLPlanner, n: int) -> None:
        if n < 1:
            raise UwlocError(f"{planner.name}: a batch needs at least one env, got {n}")
        self.planner, self.name, self.n = planner, planner.name, n
        self._state = planner.policy.initial_state(n, planner.c_hat)
        self._last = np.full(n, MOVE, dtype=np.int64)
        self._fresh = np.ones(n, dtype=bool)
        self._strict = np.zeros(n, dtype=bool)
        self._c = np.full(n, np.nan if planner.c_hat is None else planner.c_hat)
        self._blank = np.zeros((n, planner.policy.features.obs_dim), dtype=np.float32)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        starts = np.zeros(self.n, dtype=bool)
        starts[list(slots)] = True
        self._state = RecurrentPolicy.reset_state(self._state, starts)
        self._last[starts] = MOVE
        self._fresh[starts] = True
        self._strict[starts] = False

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        planner, features = self.planner, self.planner.policy.features
        slots = list(slots)
        x = self._blank.copy()
        for k, o, info in zip(slots, obs, infos, strict=True):
            if self._fresh[k] and planner.split is not None:
                self._c[k], self._strict[k] = planner.share(info)
                self._state.tracker.set_budget(k, self._c[k])
                if self._strict[k]:
                    self._last[k] = LOCALIZE  # the start is known exactly: move first
            self._fresh[k] = False
            x[k] = observation(o, info, features)
        p, state = planner.policy.probabilities(x, self._state)
        actions = choose(p, np.ones(self.n, dtype=bool), None, planner.policy.threshold)
        if planner.overrules:
            spent = state.tracker.spent
            for k, info in zip(slots, infos, strict=True):
                actions[k] = planner._overruled(int(actions[k]), float(x[k, 0]), info,
                                                float(spent[k]), int(self._last[k]),
                                                float(self._c[k]), bool(self._strict[k]))
        idle = np.ones(self.n, dtype=bool)
        idle[slots] = False
        actions[idle] = MOVE  # an idle row's memory is reset before its next episode
        self._state = RecurrentPolicy.commit(x, actions, state)
        self._last[slots] = actions[slots]
        return actions[slots]


def shipped_policy_path(algo: str, name: str | None = None) -> Path:
    return POLICIES_DIR / f"{algo}_{name or 'train'}" / POLICY_FILE


def planner_from_checkpoint(path: str | Path, name: str | None = None,
                            c_hat: float | None = None, shield: str = "",
                            context_c_hat: float | None = None, split: bool = False,
                            env_config: Any = None, margin: float | None = None,
                            skip: float | None = None) -> RLPlanner:
    """The policy in ``path`` as a planner. ``c_hat`` (the spec's) is refused for a
    budget-blind policy without the shield; ``context_c_hat`` (``uwloc eval --c-hat``) goes
    to budget-aware policies and the shield, and is ignored by the others. ``split``: the
    map's budget split over the routes of ``env_config`` (``margin`` below c_hat); ``skip``:
    see :class:`RLPlanner`."""
    torch.set_num_threads(1)
    policy, config, meta = load_policy(path)
    name = name or f"{config.algo}:{Path(path).name}"
    if c_hat is not None and not (policy.features.budget or shield):
        raise UwlocError(f"planner {name!r}: c={c_hat:g} given to a budget-blind policy "
                         f"(trained at c_hat {config.constraint.c_hat:g}, features.budget "
                         f"false): it cannot take a budget; add shield=1 to keep c with the "
                         f"shield, or drop c")
    if policy.features.budget or shield:
        c_hat = c_hat if c_hat is not None else (
            context_c_hat if context_c_hat is not None else DEFAULT_C)
    else:
        c_hat = None
    if split and c_hat is None:
        raise UwlocError(f"planner {name!r}: split=map splits a budget, and this policy has "
                         "none (budget-blind, no shield): add shield=lm")
    lam = meta.get("lambda") if config.constraint.enabled else None  # when it was selected
    return RLPlanner(policy, name, None if lam is None else float(lam), c_hat, shield,
                     budget_split(env_config, c_hat, margin) if split and c_hat is not None
                     else None, skip)


class Spec(NamedTuple):
    """The keys of an RL planner spec."""

    name: str | None
    c: float | None
    shield: str  # its mode: "" none, "budget", "floor", "lm" (uwloc.planners.shield)
    split: bool
    margin: float | None  # the split's margin below c_hat (None: its default)
    threshold: float | None = None  # LOCALIZE when P(localize) exceeds it (None: the policy's)
    skip: float | None = None  # no LOCALIZE before a move with p_hat at most it (None: any)
    calibrate: bool = False  # the budget input set on the map's imagined episodes
    over: float | None = None  # calibrate's aim above an infeasible map's floor (None: default)
    tasks: int | None = None  # calibrate's private tasks per knob (None: the default)
    mix: bool = calibration.MIX  # calibrate's two grid inputs mixed, or one read between


def parse_spec(algo: str, arg: str | None) -> Spec:
    """The :class:`Spec` of ``NAME`` or
    ``name=NAME,c=C,shield=0|1|floor|lm,split=0|map,calibrate=0|map,margin=M,over=O,tasks=K,
    mix=0|1,threshold=T,skip=S``; one clear error for an unknown key or a value out of
    range."""
    where = f"planner {algo}:{arg}"
    if not arg or "=" not in arg:
        return Spec(arg or None, None, "", False, None)
    kwargs = parse_kwargs(arg, where)
    unknown = sorted(set(kwargs) - set(SPEC_KEYS))
    if unknown:
        raise UwlocError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(SPEC_KEYS)})")
    c = None if "c" not in kwargs else check_budget(kwarg_number(kwargs, "c", where), where)
    shield = kwargs.get("shield", "0")
    if shield not in SHIELDS:
        raise UwlocError(f"{where}: shield must be 0, 1, floor or lm, got {shield!r}")
    split = kwargs.get("split", "0")
    if split not in SPLITS:
        raise UwlocError(f"{where}: split must be 0 or map, got {split!r}")
    calibrate = kwargs.get("calibrate", "0")
    if calibrate not in SPLITS:
        raise UwlocError(f"{where}: calibrate must be 0 or map, got {calibrate!r}")
    if split == "map" and calibrate == "map":
        raise UwlocError(f"{where}: split=map and calibrate=map both spread the map's budget; "
                         "pick one")
    margin = None
    if "margin" in kwargs:
        if "map" not in (split, calibrate):
            raise UwlocError(f"{where}: margin is the budget split's or the calibration's; add "
                             "split=map or calibrate=map")
        margin = kwarg_fraction(kwargs, "margin", where)
    over = None
    if "over" in kwargs:
        if calibrate != "map":
            raise UwlocError(f"{where}: over is the calibration's; add calibrate=map")
        over = kwarg_fraction(kwargs, "over", where)
    tasks = None
    if "tasks" in kwargs:
        if calibrate != "map":
            raise UwlocError(f"{where}: tasks is the calibration's; add calibrate=map")
        tasks = calibration.parse_tasks(kwargs, where)
    if "mix" in kwargs and calibrate != "map":
        raise UwlocError(f"{where}: mix is the calibration's; add calibrate=map")
    mix = calibration.parse_mix(kwargs, where)
    threshold = None
    if "threshold" in kwargs:
        threshold = kwarg_number(kwargs, "threshold", where)
        if not 0.0 < threshold < 1.0:
            raise UwlocError(f"{where}: threshold must lie in (0, 1), got {threshold:g}")
    skip = None
    if "skip" in kwargs:
        skip = kwarg_fraction(kwargs, "skip", where)
    return Spec(kwargs.get("name") or None, c, SHIELDS[shield], split == "map", margin,
                threshold, skip, calibrate == "map", over, tasks, mix)


def _context_c_hat(ctx: dict[str, Any]) -> float | None:
    c = ctx.get("c_hat")
    return None if c is None else check_budget(float(c), "c_hat")


def _shipped(algo: str, arg: str | None, ctx: dict[str, Any]) -> Any:
    """The shipped policy of ``algo:arg``. With ``calibrate=map`` its budget (or price) input
    is set where its map's imagined curve fails c_hat less the margin
    (:mod:`uwloc.planners.calibration`): one knob for the whole map in place of a budget kept
    episode by episode; between the two grid inputs around it, one input read between them
    (``mix=1``: the two mixed episode by episode)."""
    name, c, shield, split, margin, threshold, skip, calibrate, over, tasks, mix = parse_spec(
        algo, arg)
    config = ctx.get("env_config")
    check_env_gives(shield, config, f"planner {algo}:{arg}")
    if split:
        check_floor_lm("split=map reads each episode's", config, f"planner {algo}:{arg}")
    path = shipped_policy_path(algo, name)
    if not path.is_file():
        have = sorted(p.name for p in POLICIES_DIR.glob(f"{algo}_*") if p.is_dir())
        raise UwlocError(f"no shipped {algo} policy {path.parent.name!r} (have: "
                         f"{', '.join(have) or 'none'}); train one with `uwloc train --algo "
                         f"{algo} --export {path.parent}`")
    label = algo if arg is None else f"{algo}:{arg}"
    run_config = load_policy(path)[1]
    if calibrate and not run_config.features.budget:
        raise UwlocError(f"planner {label!r}: calibrate=map sets a budget-aware policy's "
                         "budget input; this policy is budget-blind")
    if run_config.constraint.prices is not None:  # its c input names a price
        if not calibrate:
            raise UwlocError(f"planner {label!r}: this policy was trained at prices of failure "
                             "(--preset priced), so its c input names a price, not a budget; "
                             "add calibrate=map to keep c on the map it plays")
        if shield:
            raise UwlocError(f"planner {label!r}: a shield keeps a budget per episode, and this "
                             "policy's input is a price (--preset priced); drop the shield")

    def make(budget: float | None) -> RLPlanner:
        planner = planner_from_checkpoint(path, label, budget, shield, _context_c_hat(ctx),
                                          split, config, margin, skip)
        if threshold is not None:  # the policy's trade-off moved: more (lower) or fewer fixes
            planner.policy.threshold = threshold
        return planner

    if not calibrate:
        return make(c)
    curve = policy_curve(path, label, shield, skip, threshold, config, tasks)
    c_hat = c if c is not None else _context_c_hat(ctx)
    spec = calibration.CalibrationSpec(
        DEFAULT_C if c_hat is None else c_hat,
        calibration.CALIBRATION_MARGIN if margin is None else margin,
        calibration.CALIBRATION_OVER if over is None else over,
        calibration.CALIBRATION_TASKS if tasks is None else tasks, mix=mix)
    return calibration.calibrated_planner(curve, curve.target(spec.c, spec.margin, spec.over),
                                          spec, make, label)


# the budget inputs the calibration plays: the budget-aware preset's training range
CALIBRATION_BUDGETS = (0.05, 0.08, 0.11, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)


def policy_curve(path: Path, label: str, shield: str, skip: float | None,
                 threshold: float | None, env_config: Any,
                 tasks: int | None = None) -> calibration.Curve:
    """The imagined curve of the budget-aware policy in ``path`` over its inputs
    :data:`CALIBRATION_BUDGETS` on ``tasks`` private tasks (None: the calibration's
    default; cached per policy file, shield, skip, threshold and task count)."""
    digest = file_digest(path)

    def batch_of(knob: float, n: int) -> RLBatch:
        planner = planner_from_checkpoint(path, label, knob, shield, skip=skip)
        if threshold is not None:
            planner.policy.threshold = threshold
        return planner.batch(n)

    return calibration.imagined_curve(
        env_config, f"rl:{digest}:shield={shield}:skip={skip}:threshold={threshold}",
        CALIBRATION_BUDGETS, batch_of, calibration.CALIBRATION_TASKS if tasks is None else tasks)


@register("riskrl")
def _riskrl(arg: str | None, ctx: dict[str, Any]) -> Any:
    return _shipped("riskrl", arg, ctx)


@register("baserl")
def _baserl(arg: str | None, ctx: dict[str, Any]) -> Any:
    return _shipped("baserl", arg, ctx)


@register("rl")
def _rl(arg: str | None, ctx: dict[str, Any]) -> RLPlanner:
    if not arg:
        raise UwlocError("planner 'rl' needs a checkpoint path: rl:runs/NAME/best.pt")
    return planner_from_checkpoint(arg, context_c_hat=_context_c_hat(ctx))
