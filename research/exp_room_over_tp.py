"""How much room a policy has over the threshold planner (TP) on held-out seeds, three ways.

RiskRL's candidates lie close to TP's frontier (``research/exp_frontier.py``). This script asks
whether something other than the learned actor would lie further below it:

- ``ensemble``: the mean P(localize) of every pool actor of one or more finished runs;
- ``critics``: acting on a run's final critics, LOCALIZE when the advantage of
  ``Q_r - lambda Q_c`` exceeds delta, next to the final actor at a few thresholds;
- ``rules``: hand-made rules with memory ("``p_hat`` > a, or n moves since the last fix", "or
  the ``p_hat`` summed since the last fix > b") or with the distance to the goal (another
  threshold within a few steps of it).

Each point is printed with its distance to the TP frontier (a quadratic fit of the sweep on the
same seeds, cached by ``tp_frontier.py``; negative: fewer localizations than TP at that risk).
Results and their reading are in ``docs/rl.md``.

    python research/exp_room_over_tp.py ensemble runs/riskrl_v4/seed*/last.pt
    python research/exp_room_over_tp.py critics runs/riskrl_v4/seed1/last.pt
    python research/exp_room_over_tp.py rules
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tp_frontier import add_sweep_args, frontier

from uwloc.eval.rollout import run_episodes, summarize
from uwloc.planners.base import LOCALIZE, MOVE
from uwloc.planners.heuristics import Threshold
from uwloc.rl.checkpoint import load
from uwloc.rl.config import RunConfig, run_config_from_dict
from uwloc.rl.evaluate import evaluate
from uwloc.rl.networks import RecurrentNet
from uwloc.rl.policy import PolicyState, RecurrentPolicy
from uwloc.sim.env import LocalizeEnv


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("mode", choices=("ensemble", "critics", "rules"))
    p.add_argument("checkpoints", nargs="*", type=Path, help="trainer checkpoints (last.pt)")
    add_sweep_args(p)
    p.add_argument("--thresholds", default="0.4,0.45,0.5,0.55",
                   help="decision thresholds of the ensemble and of the final actor")
    p.add_argument("--deltas", default="-0.2,0,0.2", help="advantage offsets of the critics")
    return p.parse_args()


class StackedPolicy(RecurrentPolicy):
    """Several recurrent networks fed the same inputs; ``score`` turns their outputs into
    P(localize). The LSTM states of the k networks are stacked on the first axis."""

    def __init__(self, nets: list[RecurrentNet], config: RunConfig, threshold: float) -> None:
        super().__init__(nets[0], config.features, config.net, threshold)
        self.nets = nets

    def initial_state(self, n: int = 1) -> PolicyState:
        s = super().initial_state(n)
        h = torch.zeros(len(self.nets), n, self.net.lstm_hidden)
        return PolicyState((h, h.clone()), s.prev_actions, s.tracker)

    def score(self, outputs: list[torch.Tensor]) -> torch.Tensor:
        raise NotImplementedError

    def probabilities(self, obs: np.ndarray, state: PolicyState) -> tuple[np.ndarray, PolicyState]:
        feats = torch.from_numpy(state.tracker.features(obs))[:, None, :]
        prev = state.prev_actions[:, None, :]
        h, c = state.hidden
        outs, hs, cs = [], [], []
        with torch.inference_mode():
            for k, net in enumerate(self.nets):
                out, (hk, ck) = net(feats, prev, (h[k:k + 1].contiguous(),
                                                  c[k:k + 1].contiguous()))
                outs.append(out[:, :, 0])  # (heads, n, 2)
                hs.append(hk)
                cs.append(ck)
            p = self.score(outs)
        return p.numpy(), PolicyState((torch.cat(hs), torch.cat(cs)), state.prev_actions,
                                      state.tracker)


class Ensemble(StackedPolicy):
    def score(self, outputs: list[torch.Tensor]) -> torch.Tensor:
        return torch.stack([torch.softmax(o[0], -1)[:, 1] for o in outputs]).mean(0)


class CriticGreedy(StackedPolicy):
    """LOCALIZE when ``[Q_r - lambda Q_c](localize) - [...](move)`` exceeds ``delta``."""

    def __init__(self, critic: RecurrentNet, cost: RecurrentNet, lam: float, config: RunConfig,
                 delta: float) -> None:
        super().__init__([critic, cost], config, 0.5)
        self.lam, self.delta = lam, delta

    def score(self, outputs: list[torch.Tensor]) -> torch.Tensor:
        value = outputs[0].min(0).values - self.lam * outputs[1][0]  # (n, 2)
        return (value[:, 1] - value[:, 0] > self.delta).float()


class MemoryRule:
    """LOCALIZE when ``p_hat`` > ``a``, or after ``k`` moves since the last fix, or when the
    ``p_hat`` summed since then (this move included) exceeds ``b``; never twice in a row."""

    def __init__(self, a: float, k: int | None = None, b: float | None = None) -> None:
        self.a, self.k, self.b = a, k, b
        self.name = f"p>{a:g}" + (f" or {k} moves" if k else "") + (f" or sum>{b:g}" if b else "")
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.since, self.risk, self.last = 0, 0.0, MOVE

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        p = float(obs[0])
        want = (p > self.a or (self.k is not None and self.since >= self.k)
                or (self.b is not None and self.risk + p > self.b))
        action = LOCALIZE if want and self.last != LOCALIZE else MOVE
        if action == LOCALIZE:
            self.since, self.risk = 0, 0.0
        else:
            self.since, self.risk = self.since + 1, self.risk + p
        self.last = action
        return action


def _pool(data: dict[str, Any]) -> list[dict[str, Any]]:
    """The screened pool of a trainer checkpoint (runs before issue 12 kept it at the top)."""
    return data["selection"]["pool"] if "selection" in data else data["pool"]


def networks(path: Path) -> tuple[RunConfig, dict[str, Any]]:
    data = load(path)
    return run_config_from_dict(data["config"], str(path)), data


class GoalRule(Threshold):
    """TP with another threshold ``near`` once ``d_hat`` is within ``steps`` of the goal (a
    fix near the end protects fewer moves)."""

    def __init__(self, far: float, near: float, steps: float) -> None:
        super().__init__(far)
        self.far, self.near, self.steps = far, near, steps
        self.name = f"p>{far:g}, p>{near:g} within {steps:g} steps of the goal"

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        self.threshold = self.near if obs[1] <= self.steps else self.far
        return super().act(obs, info)


def network(config: RunConfig, weights: dict[str, torch.Tensor], actor: bool) -> RecurrentNet:
    """An actor or critic from its weights; the number of output heads is read off them."""
    layers = config.net.actor_layers if actor else config.net.critic_layers
    heads = len({k.split(".")[1] for k in weights if k.startswith("heads.")})
    net = RecurrentNet(config.features.dim, config.net, layers, heads=heads)
    net.load_state_dict(weights)
    return net.eval()


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    fit, low, high = frontier(args)
    first, n = (int(x) for x in args.seeds.split(":"))
    seeds = list(range(first, first + n))

    def show(name: str, failure: float, loc: float) -> None:
        note = "" if low <= failure <= high else "  (outside the sweep: extrapolated)"
        print(f"{name}: failure {failure:.3f}, localizations {loc:.2f}, "
              f"distance {loc - fit(failure):+.2f}{note}", flush=True)

    if args.mode == "rules":
        env = LocalizeEnv(map=args.map)
        rules = [MemoryRule(a, k=k) for a in (0.045, 0.06, 0.08) for k in (10, 13, 16, 20)]
        rules += [MemoryRule(a, b=b) for a in (0.045, 0.06, 0.08) for b in (0.15, 0.25, 0.5)]
        rules += [GoalRule(far, near, d) for far in (0.034, 0.03)
                  for near, d in ((0.06, 5), (0.1, 5), (0.06, 10), (0.1, 10), (0.02, 10))]
        for rule in rules:
            s = summarize(run_episodes(env, rule, seeds, progress=False))
            show(rule.name, s["failure_rate"], s["mean_localizations"])
        return
    if not args.checkpoints:
        raise SystemExit(f"{args.mode} needs trainer checkpoints (a run's last.pt)")
    loaded = [networks(p) for p in args.checkpoints]
    config = loaded[0][0]
    envs = [LocalizeEnv(**config.env) for _ in range(8)]
    thresholds = [float(t) for t in args.thresholds.split(",")]

    def run(name: str, policy: RecurrentPolicy) -> None:
        r = evaluate(envs, policy, seeds, config.train.max_episode_steps)
        show(name, r.failure_rate, r.localizations)

    if args.mode == "ensemble":
        actors = [network(cfg, c["actor"], actor=True) for cfg, d in loaded for c in _pool(d)]
        for t in thresholds:
            run(f"ensemble of {len(actors)} pool actors, t {t:g}",
                Ensemble(actors, config, t))
        return
    for path, (cfg, data) in zip(args.checkpoints, loaded, strict=True):
        mods, lam = data["agent"]["modules"], float(data["dual"]["lam"])
        if "cost" not in mods:
            raise SystemExit(f"{path}: no failure critic (constraint mode is not cost_critic)")
        actor = network(cfg, mods["actor"], actor=True)
        for t in thresholds:
            run(f"{path} final actor, t {t:g}", RecurrentPolicy(actor, cfg.features, cfg.net, t))
        critic, cost = network(cfg, mods["critic"], False), network(cfg, mods["cost"], False)
        for delta in (float(x) for x in args.deltas.split(",")):
            run(f"{path} critics (lambda {lam:.1f}), delta {delta:g}",
                CriticGreedy(critic, cost, lam, cfg, delta))


if __name__ == "__main__":
    main()
