"""Configs of the recurrent discrete SAC, its constraint and a training run.

Defaults follow the paper's Table I where it speaks (learning rates, discounts, target entropy
ratio, tau, layer sizes, observation embedding 32) and ``docs/rl.md`` where it does not. Presets
:func:`riskrl_config` and :func:`baserl_config` are what ``uwloc train --algo`` starts from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from uwloc.config import from_dict, to_dict
from uwloc.errors import UwlocError
from uwloc.seeds import check_not_held_out

Algo = Literal["riskrl", "baserl"]
# what a resumed run may change: the budget and the final selection, never the trajectory
RESUMABLE = ("train.steps", "train.minutes", "selection.final_episodes",
             "selection.final_thresholds", "selection.shortlist", "selection.confirm_episodes",
             "selection.margin", "selection.max_timeout_rate", "selection.calibrated_maps",
             "selection.calibrated_tasks")
ConstraintMode = Literal["cost_critic", "shaped", "none"]
ActorKind = Literal["free", "threshold", "paced"]
DualSource = Literal["greedy", "all"]
DualSignal = Literal["failure", "ledger"]
CostKind = Literal["failure", "overspend"]
# the last commit that reads a config saved before the current schema (options measured
# and rejected since, selection fields under train, no features.d_periods)
OLD_SCHEMA_COMMIT = "1fade45"


# the budget-aware inputs, in column order (uwloc.rl.features)
BUDGET_INPUTS = ("p_hat", "d_hat", "moves_since_fix", "risk_since_fix", "c_hat", "budget_left",
                 "floor_ahead", "slack")


def check_not_test_maps(maps: tuple[str, ...] | list[str], where: str) -> None:
    """Refuse the test maps (``uwloc.seeds``) for training or selection."""
    for name in maps:
        check_not_held_out(name, f"training or selection ({where})")


def _check(cond: bool, where: str, value: Any, must: str) -> None:
    """Refuse a field's value, naming the field and what it must be."""
    if not cond:
        raise UwlocError(f"{where} = {value!r}: must be {must}")


Check = tuple[Callable[[Any], bool], str]
POSITIVE: Check = (lambda v: v > 0, "positive")
NON_NEGATIVE: Check = (lambda v: v >= 0, ">= 0")
COUNT: Check = (lambda v: isinstance(v, int) and v >= 1, "an integer >= 1")
COUNT0: Check = (lambda v: isinstance(v, int) and v >= 0, "an integer >= 0")
OPEN_UNIT: Check = (lambda v: 0 < v < 1, "in (0, 1)")
LAYERS: Check = (lambda v: len(v) > 0 and all(isinstance(x, int) and x > 0 for x in v),
                "a non-empty list of positive integers")


def _check_fields(config: Any, section: str, rules: dict[str, Check]) -> None:
    """The per-field checks of a config section, as a table ``field -> (test, must be)``."""
    for name, (ok, must) in rules.items():
        value = getattr(config, name)
        _check(ok(value), f"{section}.{name}", value, must)


@dataclass(frozen=True)
class FeatureConfig:
    """How the observation stream becomes network inputs (the agent's own bookkeeping)."""

    p_scale: float = 10.0  # p_hat of interest is 0.0..0.1: scale it towards unit size
    d_scale: float = 100.0  # d_hat is in steps, up to ~150 on harbours
    history: bool = True  # add moves since the last fix and the risk summed since then
    since_scale: float = 20.0
    # sin/cos of d_hat at these periods (steps): lets the networks resolve where along the
    # route they are, which is where the best fixes are (docs/rl.md); () = d_hat alone
    d_periods: tuple[float, ...] = (4.0, 8.0, 16.0, 32.0, 64.0)
    # the budget-aware input set (docs/rl.md): every input bounded on any map, the episode's
    # c_hat, what is left of it and the route's floor ahead (``info["floor_ahead"]``);
    # replaces the inputs above (p_scale and since_scale still apply, d_hat is squashed)
    budget: bool = False
    d_half: float = 50.0  # budget inputs: d_hat / (d_hat + d_half), in [0, 1) on any route

    def __post_init__(self) -> None:
        _check_fields(self, "features", dict.fromkeys(
            ("p_scale", "d_scale", "since_scale", "d_half"), POSITIVE))
        _check(all(float(x) > 0 for x in self.d_periods), "features.d_periods",
               self.d_periods, "positive periods")
        if self.budget:
            _check(not self.d_periods, "features.d_periods", self.d_periods,
                   "[] with features.budget = true (route-specific; docs/rl.md)")
            _check(self.history, "features.history", self.history,
                   "true with features.budget = true (its counters are budget inputs)")

    @property
    def dim(self) -> int:
        if self.budget:
            return len(BUDGET_INPUTS)
        return (4 if self.history else 2) + 2 * len(self.d_periods)

    @property
    def obs_dim(self) -> int:
        """Columns of the observation the inputs read: ``[p_hat, d_hat]``, plus
        ``floor_ahead`` for the budget inputs."""
        return 3 if self.budget else 2


@dataclass(frozen=True)
class NetConfig:
    """Separate LSTMs for actor and critics (Ni et al. 2022); one-layer MLP embeddings."""

    obs_embed: int = 32
    action_embed: int = 16
    lstm_hidden: int = 64
    actor_layers: tuple[int, ...] = (128, 128)
    critic_layers: tuple[int, ...] = (128, 128)
    # "threshold": the actor localizes the more likely the higher the current p_hat, by
    # construction (a learned threshold on p_hat; uwloc.rl.networks.ThresholdActor);
    # "paced": that threshold relative to budget pacing's, budget left per step to go
    actor: ActorKind = "free"

    def __post_init__(self) -> None:
        _check_fields(self, "net", {"obs_embed": COUNT, "action_embed": COUNT,
                                    "lstm_hidden": COUNT, "actor_layers": LAYERS,
                                    "critic_layers": LAYERS})
        _check(self.actor in ("free", "threshold", "paced"), "net.actor", self.actor,
               '"free", "threshold" or "paced"')


@dataclass(frozen=True)
class SACConfig:
    """Discrete SAC with twin Q, Polyak targets and a tuned temperature."""

    lr: float = 1e-4
    gamma: float = 0.9
    tau: float = 0.005
    target_entropy_ratio: float = 0.5  # Table I "alpha": a ratio of log|A|
    init_alpha: float = 0.1
    init_localize_prob: float = 0.15  # the untrained actor localizes about this often
    batch_episodes: int = 16  # whole episodes per batch, padded and masked
    grad_clip: float = 10.0
    # n-step targets of the undiscounted failure critic (docs/rl.md); the reward critic's
    # targets are one-step
    cost_n_step: int = 8
    # exact fixes: a second LOCALIZE in a row gives the same observation again, so it is
    # masked in acting and in the losses (set by ``uwloc train`` from the env's fix noise)
    mask_repeat_localize: bool = False

    def __post_init__(self) -> None:
        _check_fields(self, "sac", {
            "lr": POSITIVE, "gamma": OPEN_UNIT, "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
            "target_entropy_ratio": OPEN_UNIT, "init_alpha": POSITIVE,
            "init_localize_prob": OPEN_UNIT, "batch_episodes": COUNT, "grad_clip": POSITIVE,
            "cost_n_step": COUNT})

    @property
    def target_entropy(self) -> float:
        return self.target_entropy_ratio * math.log(2.0)


@dataclass(frozen=True)
class ConstraintConfig:
    """P(failure) <= c_hat, by Lagrange multipliers updated by dual ascent.

    Modes, ``c_range`` (one multiplier per budget bin), ``floor_margin`` and ``dual_signal``
    are explained where they act, :mod:`uwloc.rl.lagrange` and :mod:`uwloc.rl.sac`.
    ``cost = "overspend"`` (with the budget inputs) makes the budget hold per episode, as in
    Saute RL: the failure critic learns the risk spent beyond c_hat (``max(0, ledger - c)``),
    and lambda drives its mean towards ``overspend_tolerance`` plus what the route's floor
    makes unavoidable (``max(0, floor0 - c)``); an average constraint would let a policy
    overspend on hard routes and save on easy ones (docs/rl.md).
    """

    mode: ConstraintMode = "cost_critic"
    c_hat: float = 0.4
    margin: float = 0.03  # train towards c_hat - margin (the policy hovers around it)
    lambda_init: float = 10.0
    lambda_lr: float = 0.2  # lambda units per unit of constraint violation, per episode
    lambda_max: float = 200.0
    window: int = 100  # episodes in the smoothed constraint estimate
    source: DualSource = "greedy"  # which training episodes drive lambda
    c_range: tuple[float, float] | None = None  # None: every episode at c_hat
    bins: int = 5  # multipliers over c_range
    floor_margin: float | None = None  # None: the target ignores the route's floor
    dual_signal: DualSignal = "failure"
    cost: CostKind = "failure"
    overspend_tolerance: float = 0.01
    # priced: lambda is no multiplier to learn but each episode's price of failure in
    # localizations, log-linear in its c from prices[0] at c_range's low end to prices[1] at
    # its high end; the policy learns the Lagrangian's answer to every price, and a map's
    # price is set at use time (``riskrl:c=C,calibrate=map``, docs/rl.md)
    prices: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _check_fields(self, "constraint", {
            "c_hat": OPEN_UNIT, "bins": COUNT, "overspend_tolerance": POSITIVE,
            "lambda_init": NON_NEGATIVE, "lambda_lr": NON_NEGATIVE, "window": COUNT,
            "floor_margin": (lambda v: v is None or v >= 0, ">= 0 or null"),
            "dual_signal": (lambda v: v in ("failure", "ledger"), "failure or ledger"),
            "cost": (lambda v: v in ("failure", "overspend"), "failure or overspend")})
        _check(0 <= self.margin < self.c_hat, "constraint.margin", self.margin,
               "in [0, c_hat)")
        if self.c_range is not None:
            object.__setattr__(self, "c_range", tuple(float(c) for c in self.c_range))
            lo, hi = self.c_range if len(self.c_range) == 2 else (0.0, 0.0)
            _check(len(self.c_range) == 2 and 0 < lo < hi < 1, "constraint.c_range",
                   self.c_range, "[low, high] with 0 < low < high < 1")
            _check(self.margin < lo, "constraint.margin", self.margin, "below c_range's low")
            _check(self.mode == "cost_critic", "constraint.mode", self.mode,
                   "cost_critic with constraint.c_range (one multiplier per budget bin)")
        _check(self.dual_signal == "failure" or self.mode == "cost_critic",
               "constraint.dual_signal", self.dual_signal, "failure in shaped mode")
        _check(self.cost == "failure" or self.mode == "cost_critic", "constraint.cost",
               self.cost, "failure in shaped mode")
        _check(self.lambda_max >= self.lambda_init, "constraint.lambda_max", self.lambda_max,
               ">= lambda_init")
        if self.prices is not None:
            object.__setattr__(self, "prices", tuple(float(v) for v in self.prices))
            _check(len(self.prices) == 2 and all(v > 0 for v in self.prices),
                   "constraint.prices", self.prices, "[price at c_range low, at high], > 0")
            _check(self.c_range is not None and self.cost == "failure", "constraint.prices",
                   self.prices, "with constraint.c_range and constraint.cost = 'failure'")

    def price(self, c: np.ndarray) -> np.ndarray:
        """The fixed lambda of budgets ``c`` under ``prices``: log-linear over ``c_range``,
        flat beyond it."""
        assert self.prices is not None and self.c_range is not None
        logs = np.interp(np.asarray(c, dtype=float), self.c_range, np.log(self.prices))
        return np.exp(logs)

    @property
    def target(self) -> float:
        """The failure rate the dual drives towards."""
        return self.c_hat - self.margin

    def episode_target(self, c: float, floor0: float = 0.0) -> float:
        """The failure rate (or overspend) the dual drives an episode of budget ``c``
        towards, on a route whose floor at the start is ``floor0``."""
        if self.cost == "overspend":
            return max(0.0, floor0 - c) + self.overspend_tolerance
        target = c - self.margin
        if self.floor_margin is not None:
            target = max(target, floor0 + self.floor_margin)
        return target

    @property
    def bin_centres(self) -> tuple[float, ...]:
        """The budgets the multipliers sit at: ``bins`` points over ``c_range``, or c_hat."""
        if self.c_range is None:
            return (self.c_hat,)
        lo, hi = self.c_range
        if self.bins == 1:
            return ((lo + hi) / 2,)
        return tuple(lo + (hi - lo) * k / (self.bins - 1) for k in range(self.bins))

    @property
    def enabled(self) -> bool:
        return self.mode != "none"


@dataclass(frozen=True)
class TrainConfig:
    """Budget, collection, screening and checkpointing of one run."""

    seed: int = 0
    steps: int | None = None  # env-step budget (either or both of steps and minutes)
    minutes: float | None = 20.0
    n_envs: int = 8  # envs stepped together so the actor's forward pass is batched
    greedy_envs: int = 2  # of those, how many act greedily (the policy we ship)
    updates_per_round: int = 16  # gradient updates after each round of n_envs episodes
    warmup_episodes: int = 64  # random-ish episodes before the first update
    buffer_episodes: int = 2000
    max_episode_steps: int = 400  # replay row length; longer episodes are an error
    eval_every_steps: int = 12_500  # many cheap screenings feed the final selection
    eval_episodes: int = 100
    eval_seed: int = 100_000  # held-out seeds eval_seed .. eval_seed + eval_episodes - 1
    # last.pt is written at the first round end this many seconds into a session, then at
    # least every checkpoint_every_s: a crash loses minutes, not the run
    checkpoint_first_s: float = 60.0
    checkpoint_every_s: float = 180.0
    torch_threads: int = 1
    # maps of the n_envs training slots, assigned cyclically; () = the env's map
    maps: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_not_test_maps(self.maps, "train.maps")
        _check_fields(self, "train", {
            **dict.fromkeys(("updates_per_round", "warmup_episodes", "buffer_episodes",
                             "max_episode_steps", "eval_every_steps", "eval_episodes",
                             "torch_threads", "n_envs"), COUNT),
            "checkpoint_first_s": POSITIVE, "checkpoint_every_s": POSITIVE})
        _check(self.steps is None or self.steps > 0, "train.steps", self.steps, "positive")
        _check(self.minutes is None or self.minutes > 0, "train.minutes", self.minutes,
               "positive")
        _check(self.steps is not None or self.minutes is not None, "train.steps/minutes",
               None, "given (a budget in env steps or minutes)")
        _check(0 <= self.greedy_envs < self.n_envs, "train.greedy_envs", self.greedy_envs,
               "in [0, n_envs)")


@dataclass(frozen=True)
class SelectionConfig:
    """How the policy to ship is chosen from the run's screenings (:mod:`uwloc.rl.selection`)."""

    pool: int = 8
    screen_margin: float = 0.0  # a screening is within budget at failure <= c_hat - this
    final_episodes: int = 400  # held-out episodes scoring each pool member (not the screening's)
    # decision thresholds on P(localize) at which every member is scored: each places it
    # elsewhere on its own trade-off curve (0.5: the likeliest action; below: safer, which is
    # the way a pool admitted on lucky screenings needs to move; docs/rl.md)
    final_thresholds: tuple[float, ...] = (0.4, 0.45, 0.5)
    shortlist: int = 3  # the best (member, threshold) points, played again
    confirm_episodes: int = 500  # on this many fresh held-out episodes before the choice
    margin: float = 0.02  # the final choice: pooled failure <= c_hat - this (~1 s.e.)
    # a policy that does not arrive is not a solution: above this timeout rate a candidate is
    # never within budget, whatever its failure rate
    max_timeout_rate: float = 0.05
    # a policy for any budget is scored at each of these (episodes split evenly across
    # them); () = at constraint.c_hat alone
    budgets: tuple[float, ...] = ()
    floor_slack: float = 0.03  # within budget at c below a route's floor f: failure <= f + this
    maps: tuple[str, ...] = ()  # the screening and final selection's envs; () = the env's map
    # priced runs (constraint.prices): the final choice among the scored points (each pool
    # member at each threshold) is by calibrated use, scored on the imagined curves of the
    # first this many selection maps (0: by the rule), each knob on this many private tasks
    # (about 23 s a point and map at 100 on gen:1000-1003, 49 at 200); a population's members
    # rank by the same score (uwloc.planners.calibrated_score, handed in by the command line
    # as a FinalChoice)
    calibrated_maps: int = 4
    calibrated_tasks: int = 100

    def __post_init__(self) -> None:
        _check(all(0 < c < 1 for c in self.budgets) and len(set(self.budgets))
               == len(self.budgets), "selection.budgets", self.budgets,
               "distinct values in (0, 1)")
        check_not_test_maps(self.maps, "selection.maps")
        _check_fields(self, "selection", {
            "pool": COUNT, "final_episodes": COUNT, "floor_slack": NON_NEGATIVE,
            "shortlist": COUNT0, "confirm_episodes": COUNT0, "calibrated_maps": COUNT0,
            "calibrated_tasks": COUNT,
            "screen_margin": NON_NEGATIVE, "margin": NON_NEGATIVE,
            "max_timeout_rate": (lambda v: 0 <= v <= 1, "in [0, 1]")})
        _check(len(self.final_thresholds) > 0 and all(0 < t < 1 for t in self.final_thresholds)
               and len(set(self.final_thresholds)) == len(self.final_thresholds),
               "selection.final_thresholds", self.final_thresholds,
               "a non-empty list of distinct values in (0, 1)")

    def final_eval_episodes(self, members: int, chosen_elsewhere: bool = False) -> int:
        """Episodes the final selection plays for a pool of ``members`` (the time a minutes
        budget keeps back); ``chosen_elsewhere``: a final choice made elsewhere, whose one
        pick is played again instead of the shortlist."""
        points = min(members, self.pool) * len(self.final_thresholds)
        again = min(points, self.shortlist)  # the points played again on fresh seeds
        if chosen_elsewhere:
            again = min(again, 1)
        return points * self.final_episodes + again * self.confirm_episodes


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run, saved beside it (``config.json``)."""

    algo: Algo = "riskrl"
    env: dict[str, Any] = field(default_factory=dict)  # env kwargs, opaque to uwloc.rl
    features: FeatureConfig = field(default_factory=FeatureConfig)
    net: NetConfig = field(default_factory=NetConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    constraint: ConstraintConfig = field(default_factory=ConstraintConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    def __post_init__(self) -> None:
        _check(self.algo in ("riskrl", "baserl"), "algo", self.algo, "riskrl or baserl")
        if "map" in self.env:  # train.maps and selection.maps are checked by their configs
            check_not_test_maps([self.env["map"]], "env.map")
        if self.algo == "baserl" and self.constraint.enabled:
            raise UwlocError("algo = 'baserl' takes constraint.mode = 'none' (it has no lambda)")
        if self.algo == "riskrl" and not self.constraint.enabled:
            raise UwlocError("algo = 'riskrl' needs constraint.mode cost_critic or shaped")
        if self.features.budget and not self.constraint.enabled:
            raise UwlocError("features.budget = true needs a failure budget (algo riskrl)")
        if self.constraint.cost == "overspend" and not self.features.budget:
            raise UwlocError("constraint.cost = 'overspend' needs features.budget = true (it "
                             "reads the budget left from the inputs)")


def riskrl_config(**env: Any) -> RunConfig:
    """RiskRL: Table I (lr 1e-4, gamma 0.9, entropy ratio 0.5, layers [128, 128]),
    no failure reward: the constraint handles failure."""
    return RunConfig(algo="riskrl", env={"reward_fail": 0.0, **env})


def baserl_config(**env: Any) -> RunConfig:
    """BaseRL: Table I (lr 1.2e-4, gamma 0.95, entropy ratio 0.25, layers [64, 64]),
    -256 on failure, no lambda."""
    return RunConfig(
        algo="baserl",
        env={"reward_fail": -256.0, **env},
        net=NetConfig(actor_layers=(64, 64), critic_layers=(64, 64)),
        # from a policy that rarely localizes, -256 per failure teaches "localize forever"
        # (20 in discounted localizations) before it teaches where to localize (docs/rl.md)
        sac=SACConfig(lr=1.2e-4, gamma=0.95, target_entropy_ratio=0.25, init_localize_prob=0.3),
        constraint=ConstraintConfig(mode="none"),
    )


ALGOS = {"riskrl": riskrl_config, "baserl": baserl_config}


def preset(algo: str) -> RunConfig:
    if algo not in ALGOS:
        raise UwlocError(f"unknown algo {algo!r}: riskrl or baserl")
    return ALGOS[algo]()


# ``uwloc train --preset NAME``: dotted overrides on top of the algo's config (docs/rl.md).
# budget (the default): the budget-aware learner (RiskRL) for any c_hat in [0.05, 0.5], its
# budget kept per episode (the overspend cost), trained on `train` and the generated training
# maps, selected at four budgets on validation maps; BaseRL takes its budget-free part
# (nothing route-specific, long routes, the same maps). paper: the paper's protocol (inputs
# p_hat, d_hat and the previous action, map train, one c_hat).
FAMILY = {"features.d_periods": [], "train.max_episode_steps": 1000,
          # one slot in eight plays `train`, the others the training family (uwloc.seeds)
          "train.maps": ["train", *["gen:0-63"] * 7], "selection.maps": ["gen:1000-1015"],
          # validation episodes on the family run 2-3 times longer than on `train`: screen
          # half as often and choose from a smaller pool, so that about 80 % of the 25
          # minutes train (the `train` settings spent half of 20 minutes choosing)
          "train.minutes": 25.0, "train.eval_every_steps": 25_000, "train.eval_episodes": 80,
          "selection.pool": 4, "selection.final_thresholds": [0.45, 0.5],
          "selection.final_episodes": 200, "selection.shortlist": 2,
          "selection.confirm_episodes": 200}
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "budget": {"riskrl": {**FAMILY, "features.budget": True,
                          "constraint.c_range": [0.05, 0.5], "constraint.floor_margin": 0.03,
                          "constraint.dual_signal": "ledger", "constraint.cost": "overspend",
                          "constraint.overspend_tolerance": 0.02,
                          # the multipliers start near where a 24-minute run ended (44-56)
                          # and move 2.5x faster: at 10 and 0.2 they were still rising at
                          # the end and the policy overspent every budget (docs/rl.md)
                          "constraint.lambda_init": 40.0, "constraint.lambda_lr": 0.5,
                          "selection.budgets": [0.1, 0.2, 0.3, 0.4]},
               "baserl": dict(FAMILY)},
    # priced: the same learner and maps, each episode at a fixed price of failure (lambda
    # from 1000 at c 0.05 to 10 at c 0.5, log-linear) instead of a budget; selected by the
    # Lagrangian at four prices; a map's price is set at use time by calibrate=map
    "priced": {"riskrl": {**FAMILY, "features.budget": True,
                          "constraint.c_range": [0.05, 0.5], "constraint.prices": [1000.0, 10.0],
                          "selection.budgets": [0.1, 0.2, 0.3, 0.4]},
               "baserl": dict(FAMILY)},
    "paper": {algo: {"features.history": False, "features.d_periods": [],
                     "features.budget": False, "constraint.c_range": None, "train.maps": [],
                     "selection.maps": [], "selection.budgets": []}
              for algo in ("riskrl", "baserl")},
}
DEFAULT_PRESET = "budget"


def preset_overrides(name: str, algo: str) -> dict[str, Any]:
    """The overrides of preset ``name`` for ``algo``."""
    if name not in PRESETS:
        raise UwlocError(f"unknown preset {name!r}: {', '.join(PRESETS)}")
    return dict(PRESETS[name][algo])


def run_config_from_dict(data: dict[str, Any], where: str = "config") -> RunConfig:
    """A saved config. Fields added since it was saved take their defaults (each keeps the
    behaviour from before it); one saved before the current schema (options removed since,
    selection fields under ``train``, no ``features.d_periods``, whose default changed) is
    refused, naming the fields and the commit that still reads it."""
    known = to_dict(RunConfig())
    stale = sorted(f"{section}.{name}" for section, part in data.items()
                   if section != "env" and isinstance(part, dict)
                   and isinstance(known.get(section), dict)
                   for name in set(part) - set(known[section]))
    if isinstance(data.get("features"), dict) and "d_periods" not in data["features"]:
        stale.append("features.d_periods (missing)")
    if stale:
        raise UwlocError(f"{where}: saved before the current config schema "
                         f"({', '.join(stale)}); commit {OLD_SCHEMA_COMMIT} still reads it")
    return from_dict(RunConfig, data, where)
