"""Recurrent discrete Soft Actor-Critic with an optional failure critic.

Read top to bottom: :meth:`DiscreteSAC.update` takes one padded batch of whole episodes, runs
every network once over the whole sequences (no Python loop over time), and returns scalars to
log. With two actions every expectation over the policy is exact (a sum over both actions).

- Reward critic: twin Q heads on one LSTM, Polyak target, clipped double-Q targets.
- Failure critic (constraint mode ``cost_critic``): ``Q_c(h, a)``, the undiscounted probability
  of failing from here, its own LSTM and target; the actor minimises ``-Q_r + lambda Q_c``.
- Shaped mode: the reward critic learns ``r + lambda (I(alive) - c (1 - gamma))`` with the
  current lambda, absorbing success and failure states valued in closed form.
- Temperature: ``log alpha`` tuned so the mean policy entropy tracks ratio * log 2.
- A non-finite loss or gradient raises :class:`NonFiniteError` before any parameter changes.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from uwloc.rl.config import ConstraintConfig, FeatureConfig, NetConfig, SACConfig
from uwloc.rl.networks import RecurrentNet
from uwloc.rl.policy import RecurrentPolicy, init_actor_bias
from uwloc.rl.replay import Batch


class NonFiniteError(RuntimeError):
    """A loss or gradient was NaN or infinite; the update was not applied."""


@dataclass(frozen=True)
class Multiplier:
    """What the update needs to know about the constraint at this moment."""

    lam: float = 0.0
    threshold: float = 0.0  # survival threshold c of the shaped reward


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


def n_step_targets(rewards: torch.Tensor, values: torch.Tensor, terminal_values: torch.Tensor,
                   lengths: torch.Tensor, terminated: torch.Tensor, gamma: float,
                   n: int, cap: torch.Tensor | None = None) -> torch.Tensor:
    """Targets ``sum_k gamma^k r_{t+k} + gamma^j V(h_{t+j})`` with ``j = min(n, L - t, cap_t)``.

    ``rewards`` (B, T); ``values`` (B, T + 1) at every history h_0..h_T; ``terminal_values``
    (B,) replaces ``V(h_L)`` in episodes that ended in an absorbing state; ``cap`` (B, T), when
    given, limits the bootstrap distance per step (see :func:`steps_to_deviation`). Loops over
    the n shifts, never over time.
    """
    t = rewards.shape[1]
    steps = torch.arange(t)[None, :]
    remaining = lengths[:, None] - steps  # steps left from t, <= 0 on padding
    if cap is not None:
        remaining = torch.minimum(remaining, cap)
    acc = torch.zeros_like(rewards)
    for k in range(min(n, t)):
        shifted = F.pad(rewards[:, k:], (0, k))
        acc = acc + (gamma**k) * shifted * (k < remaining).float()
    j = remaining.clamp(min=1, max=n)  # bootstrap distance
    boot_index = (steps + j).clamp(max=t)
    boot = values.gather(1, boot_index)
    at_end = (boot_index == lengths[:, None]) & terminated[:, None]
    boot = torch.where(at_end, terminal_values[:, None].expand_as(boot), boot)
    return acc + gamma ** j.float() * boot


def steps_to_deviation(deviates: torch.Tensor) -> torch.Tensor:
    """For each step t (B, T): the distance to the first later step s > t where ``deviates``
    is true (more than T - t when there is none). Reverse running minimum, no loop over time."""
    b, t = deviates.shape
    steps = torch.arange(t).expand(b, t)
    never = torch.full((b, 1), 2 * t + 1, dtype=torch.long)
    at = torch.where(deviates, steps, never.expand(b, t))
    later = torch.cat([at[:, 1:], never], dim=1)  # the deviation index at s = t + 1 onwards
    first = later.flip(1).cummin(1).values.flip(1)
    return first - steps


def policy_or_greedy_targets(kind: str, rewards: torch.Tensor, soft_values: torch.Tensor,
                            q_next: torch.Tensor, greedy: torch.Tensor | None,
                            cap: torch.Tensor | None, terminal_values: torch.Tensor,
                            lengths: torch.Tensor, terminated: torch.Tensor, gamma: float,
                            n: int) -> torch.Tensor:
    """Targets for the value of the sampling policy (``"policy"``: bootstrap ``soft_values``
    (B, T + 1)), of the greedy policy that ships (``"greedy"``: bootstrap ``q_next`` (B, T + 1,
    2) at the ``greedy`` actions, n-step sums cut at ``cap``), or the mean of the two
    (``"mixed"``)."""
    targets = []
    if kind in ("policy", "mixed"):
        targets.append(n_step_targets(rewards, soft_values, terminal_values, lengths,
                                      terminated, gamma, n))
    if kind in ("greedy", "mixed"):
        assert greedy is not None and cap is not None
        values = q_next.gather(-1, greedy[..., None]).squeeze(-1)
        targets.append(n_step_targets(rewards, values, terminal_values, lengths, terminated,
                                      gamma, n, cap))
    return sum(targets) / len(targets)


@dataclass
class Losses:
    critic: torch.Tensor
    actor: torch.Tensor
    alpha: torch.Tensor
    cost: torch.Tensor | None
    metrics: dict[str, float]

    def named(self) -> dict[str, torch.Tensor]:
        out = {"critic": self.critic, "actor": self.actor, "alpha": self.alpha}
        if self.cost is not None:
            out["cost"] = self.cost
        return out


class DiscreteSAC:
    """Actor, critics, their targets, optimisers and the temperature."""

    def __init__(self, feature_dim: int, net: NetConfig, sac: SACConfig,
                 constraint: ConstraintConfig, init_localize_prob: float | None = None) -> None:
        self.net, self.sac, self.constraint = net, sac, constraint
        self.actor = RecurrentNet(feature_dim, net, net.actor_layers, heads=1)
        init_actor_bias(self.actor, init_localize_prob or sac.init_localize_prob)
        # the averaged actor acts greedily (evaluation, shipped policies) when policy_tau is set
        self.actor_avg = _frozen_copy(self.actor) if sac.policy_tau else None
        self.critic = RecurrentNet(feature_dim, net, net.critic_layers, heads=2)
        self.critic_target = _frozen_copy(self.critic)
        self.uses_cost_critic = constraint.mode == "cost_critic"
        self.cost: RecurrentNet | None = None
        self.cost_target: RecurrentNet | None = None
        if self.uses_cost_critic:
            self.cost = RecurrentNet(feature_dim, net, net.critic_layers, heads=1)
            self.cost_target = _frozen_copy(self.cost)
        self.log_alpha = torch.tensor(math.log(sac.init_alpha), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.lr)
        self.cost_opt = (torch.optim.Adam(self.cost.parameters(), lr=sac.cost_lr or sac.lr)
                         if self.cost is not None else None)

    @property
    def alpha(self) -> float:
        return self.log_alpha.detach().exp().item()

    def policy(self, features: FeatureConfig) -> RecurrentPolicy:
        """The actor that explores (samples) during training."""
        return RecurrentPolicy(self.actor, features, self.net)

    @property
    def greedy_actor(self) -> RecurrentNet:
        return self.actor_avg if self.actor_avg is not None else self.actor

    def greedy_policy(self, features: FeatureConfig) -> RecurrentPolicy:
        """The actor that acts greedily: evaluated, selected and shipped."""
        return RecurrentPolicy(self.greedy_actor, features, self.net)

    # ------------------------------------------------------------------ the update
    def losses(self, batch: Batch, mult: Multiplier) -> Losses:
        """Every loss of one update, from one pass of each network over the whole batch."""
        sac = self.sac
        mask = batch.mask
        lengths = mask.sum(1).long()
        terminated = batch.terminal.sum(1) > 0
        failed = (batch.costs * mask).sum(1) > 0
        feats, prev = batch.features, batch.prev_actions
        alpha = self.log_alpha.exp().detach()

        logits = self.actor(feats, prev)[0][0]  # (B, T + 1, 2)
        logp = F.log_softmax(logits, dim=-1)
        pi = logp.exp()
        greedy = cap = None
        targets = {sac.reward_target, *([sac.cost_target] if self.cost is not None else [])}
        if targets != {"policy"}:  # some critic learns the greedy policy's values
            greedy = logits.detach().argmax(-1)  # (B, T + 1): the actions of the shipped policy
            cap = steps_to_deviation((batch.actions != greedy[:, :-1]) & (mask > 0))
        with torch.no_grad():
            q_next = self.critic_target(feats, prev)[0].min(0).values
            v_all = (pi * (q_next - alpha * logp)).sum(-1)  # (B, T + 1)
            rewards, v_term = self._reward_terms(batch, failed, mult)
            y = policy_or_greedy_targets(sac.reward_target, rewards, v_all, q_next, greedy, cap,
                                         v_term, lengths, terminated, sac.gamma, sac.n_step)

        q = self.critic(feats[:, :-1], prev[:, :-1])[0]  # (2, B, T, 2)
        a = batch.actions[None, :, :, None].expand(2, -1, -1, 1)
        q_taken = q.gather(-1, a).squeeze(-1)
        critic_loss = masked_mean(((q_taken - y[None]) ** 2).sum(0), mask)
        metrics = {"q": masked_mean(q_taken.detach()[0], mask).item(),
                   "q_target": masked_mean(y, mask).item()}

        q_eval = q.detach().min(0).values  # (B, T, 2)
        cost_loss = None
        if self.cost is not None:
            assert self.cost_target is not None
            with torch.no_grad():
                qc_next = self.cost_target(feats, prev)[0][0]
                zero = torch.zeros_like(qc_next[:, 0, 0])
                yc = policy_or_greedy_targets(
                    sac.cost_target, batch.costs, (pi * qc_next).sum(-1), qc_next, greedy, cap,
                    zero, lengths, terminated, 1.0, sac.cost_n_step).clamp(0.0, 1.0)
            qc = self.cost(feats[:, :-1], prev[:, :-1])[0][0]
            qc_taken = qc.gather(-1, batch.actions[..., None]).squeeze(-1)
            cost_loss = masked_mean((qc_taken - yc) ** 2, mask)
            q_eval = q_eval - mult.lam * qc.detach()
            qc_d = qc_taken.detach()
            metrics.update(q_cost=masked_mean(qc_d, mask).item(),
                           q_cost_start=qc_d[:, 0].mean().item())

        pi_t, logp_t = pi[:, :-1], logp[:, :-1]
        actor_loss = masked_mean((pi_t * (alpha * logp_t - q_eval)).sum(-1), mask)
        entropy = masked_mean(-(pi_t * logp_t).sum(-1), mask).detach()
        alpha_loss = self.log_alpha * (entropy - sac.target_entropy)
        metrics.update(entropy=entropy.item(), lambda_=mult.lam,
                       p_localize=masked_mean(pi_t[..., 1].detach(), mask).item())
        return Losses(critic_loss, actor_loss, alpha_loss, cost_loss, metrics)

    def update(self, batch: Batch, mult: Multiplier) -> dict[str, float]:
        """One gradient step on every network; nothing changes if anything is non-finite."""
        losses = self.losses(batch, mult)
        named = losses.named()
        bad = {k: v.item() for k, v in named.items() if not torch.isfinite(v)}
        if bad:
            raise NonFiniteError(f"non-finite loss {bad}")
        steps: list[tuple[torch.optim.Optimizer, nn.Module, torch.Tensor]] = [
            (self.critic_opt, self.critic, losses.critic), (self.actor_opt, self.actor,
                                                            losses.actor)]
        if losses.cost is not None:
            assert self.cost_opt is not None and self.cost is not None
            steps.append((self.cost_opt, self.cost, losses.cost))
        for opt, _, _ in steps:
            opt.zero_grad(set_to_none=True)
        self.alpha_opt.zero_grad(set_to_none=True)
        torch.autograd.backward([loss for _, _, loss in steps] + [losses.alpha])
        for _, module, _ in steps:
            norm = nn.utils.clip_grad_norm_(module.parameters(), self.sac.grad_clip)
            if not torch.isfinite(norm):
                raise NonFiniteError(f"non-finite gradient norm in {type(module).__name__}")
        for opt, _, _ in steps:
            opt.step()
        self.alpha_opt.step()
        self._polyak()
        return {**losses.metrics, **{f"{k}_loss": v.item() for k, v in named.items()},
                "alpha": self.alpha}

    def _reward_terms(self, batch: Batch, failed: torch.Tensor,
                      mult: Multiplier) -> tuple[torch.Tensor, torch.Tensor]:
        """Rewards the reward critic learns and the value of the absorbing end states."""
        if self.constraint.mode != "shaped":
            return batch.rewards, torch.zeros(batch.rewards.shape[0])
        g, lam = self.sac.gamma, mult.lam
        offset = mult.threshold * (1.0 - g)
        alive = 1.0 - batch.costs
        shaped = batch.rewards + lam * (alive - offset) * batch.mask
        # after success the vehicle survives forever, after failure it never does
        v_term = lam * ((~failed).float() - offset) / (1.0 - g)
        return shaped, v_term

    @torch.no_grad()
    def _polyak(self) -> None:
        pairs = [(self.critic, self.critic_target, self.sac.tau)]
        if self.cost is not None and self.cost_target is not None:
            pairs.append((self.cost, self.cost_target, self.sac.tau))
        if self.actor_avg is not None and self.sac.policy_tau:
            pairs.append((self.actor, self.actor_avg, self.sac.policy_tau))
        for online, target, tau in pairs:
            torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)

    # ------------------------------------------------------------------ state
    def modules(self) -> dict[str, nn.Module]:
        mods: dict[str, nn.Module] = {"actor": self.actor, "critic": self.critic,
                                      "critic_target": self.critic_target}
        if self.cost is not None and self.cost_target is not None:
            mods.update(cost=self.cost, cost_target=self.cost_target)
        if self.actor_avg is not None:
            mods["actor_avg"] = self.actor_avg
        return mods

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"actor": self.actor_opt, "critic": self.critic_opt, "alpha": self.alpha_opt}
        if self.cost_opt is not None:
            opts["cost"] = self.cost_opt
        return opts

    def state_dict(self) -> dict[str, object]:
        return {
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "log_alpha": self.log_alpha.detach().clone(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        modules = state["modules"]
        optimizers = state["optimizers"]
        assert isinstance(modules, dict) and isinstance(optimizers, dict)
        for k, m in self.modules().items():
            m.load_state_dict(modules[k])
        for k, o in self.optimizers().items():
            o.load_state_dict(optimizers[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])  # type: ignore[arg-type]

    def all_finite(self) -> bool:
        tensors = [p for m in self.modules().values() for p in m.parameters()]
        return all(bool(torch.isfinite(t).all()) for t in [*tensors, self.log_alpha])


def _frozen_copy(module: RecurrentNet) -> RecurrentNet:
    target = copy.deepcopy(module)
    for p in target.parameters():
        p.requires_grad_(False)
    return target
