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
from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from uwloc.rl.config import ConstraintConfig, FeatureConfig, NetConfig, SACConfig
from uwloc.rl.features import overspend
from uwloc.rl.networks import RecurrentNet, make_actor
from uwloc.rl.policy import RecurrentPolicy, init_actor_bias
from uwloc.rl.replay import Batch


class NonFiniteError(RuntimeError):
    """A loss or gradient was NaN or infinite; the update was not applied."""


@dataclass(frozen=True)
class Multiplier:
    """What the update needs to know about the constraint at this moment: lambda, one for
    the batch or one per episode (B,) (a policy trained for a range of budgets)."""

    lam: float | torch.Tensor = 0.0
    threshold: float = 0.0  # survival threshold c of the shaped reward

    def per_episode(self, b: int) -> torch.Tensor:
        """lambda as a (B, 1) tensor."""
        lam = torch.as_tensor(self.lam, dtype=torch.float32).reshape(-1, 1)
        return lam.expand(b, 1)


def policy_terms(logits: torch.Tensor, prev: torch.Tensor, mask_repeat: bool
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``pi``, ``log pi`` and the allowed actions (all ``(..., 2)``) from actor logits and the
    previous actions (one-hot). With ``mask_repeat`` a LOCALIZE right after a LOCALIZE is not
    allowed: probability 0 and log-probability 0 (so ``pi log pi`` and ``pi Q`` ignore it)."""
    allowed = torch.ones_like(logits, dtype=torch.bool)
    if mask_repeat:
        allowed = torch.stack([allowed[..., 0], prev[..., 1] == 0], dim=-1)
        logits = logits.masked_fill(~allowed, -1e9)
    logp = F.log_softmax(logits, dim=-1)
    pi = logp.exp()
    return pi, torch.where(allowed, logp, torch.zeros_like(logp)), allowed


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


def mixed_targets(costs: torch.Tensor, q_next: torch.Tensor, pi_next: torch.Tensor,
                  greedy: torch.Tensor, cap: torch.Tensor, lengths: torch.Tensor,
                  terminated: torch.Tensor, n: int) -> torch.Tensor:
    """The failure critic's undiscounted n-step targets: the mean of the sampling policy's
    (bootstrap ``E_pi Q_c``) and the greedy policy's (bootstrap ``Q_c`` at the ``greedy``
    actions, sums cut at ``cap``), clipped to [0, 1]. ``q_next`` (B, T + 1, 2), ``pi_next``
    (B, T + 1, 2), ``greedy`` (B, T + 1), ``cap`` (B, T). Why the mean: ``docs/rl.md``."""
    zero = torch.zeros_like(q_next[:, 0, 0])  # no further failure after an absorbing end
    sampling = n_step_targets(costs, (pi_next * q_next).sum(-1), zero, lengths, terminated,
                              1.0, n)
    at_greedy = q_next.gather(-1, greedy[..., None]).squeeze(-1)
    greedy_y = n_step_targets(costs, at_greedy, zero, lengths, terminated, 1.0, n, cap)
    return ((sampling + greedy_y) / 2).clamp(0.0, 1.0)


class DiscreteSAC:
    """Actor, critics, their targets, optimisers and the temperature."""

    def __init__(self, feature_dim: int, net: NetConfig, sac: SACConfig,
                 constraint: ConstraintConfig, features: FeatureConfig | None = None) -> None:
        self.net, self.sac, self.constraint = net, sac, constraint
        self.features = features  # the overspend cost reads the budget inputs
        self.actor = make_actor(feature_dim, net, features)
        init_actor_bias(self.actor, sac.init_localize_prob)
        self.critic = RecurrentNet(feature_dim, net, net.critic_layers, heads=2)
        self.critic_target = _frozen_copy(self.critic)
        self.cost: RecurrentNet | None = None
        self.cost_target: RecurrentNet | None = None
        if constraint.mode == "cost_critic":
            self.cost = RecurrentNet(feature_dim, net, net.critic_layers, heads=1)
            self.cost_target = _frozen_copy(self.cost)
        self.log_alpha = torch.tensor(math.log(sac.init_alpha), requires_grad=True)
        self.actor_opt = _adam(self.actor.parameters(), sac.lr)
        self.critic_opt = _adam(self.critic.parameters(), sac.lr)
        self.alpha_opt = _adam([self.log_alpha], sac.lr)
        self.cost_opt = _adam(self.cost.parameters(), sac.lr) if self.cost is not None else None

    @property
    def alpha(self) -> float:
        return self.log_alpha.detach().exp().item()

    def policy(self, features: FeatureConfig) -> RecurrentPolicy:
        """The actor as a policy: it samples while training and acts greedily when evaluated,
        selected and shipped."""
        return RecurrentPolicy(self.actor, features, self.net,
                               mask_repeat_localize=self.sac.mask_repeat_localize)

    # ------------------------------------------------------------------ the update
    def update(self, batch: Batch, mult: Multiplier) -> dict[str, float]:
        """One gradient step on every network, from one pass of each over the whole batch.

        Sections 1-4 each compute one loss and run its own zero_grad, backward and clip (their
        parameters are disjoint: what a loss takes from another network is detached); section
        5 steps every optimiser only once all of them were finite, so a non-finite loss or
        gradient changes no parameter.
        Shapes: B episodes, T decisions (``features`` has T + 1 steps), 2 actions.
        """
        sac, mask = self.sac, batch.mask  # mask (B, T)
        lengths = mask.sum(1).long()  # (B,)
        seen = lengths + 1  # the histories h_0..h_L of each episode (features' real steps)
        terminated = batch.terminal.sum(1) > 0  # (B,) ended in success or failure
        feats, prev = batch.features, batch.prev_actions  # (B, T + 1, F), (B, T + 1, 2)
        alpha = self.log_alpha.exp().detach()
        logits = self.actor(feats, prev, lengths=seen)[0][0]  # (B, T + 1, 2)
        # pi, log pi (B, T + 1, 2) over the allowed actions only (sac.mask_repeat_localize)
        pi, logp, allowed = policy_terms(logits, prev, sac.mask_repeat_localize)
        lam = mult.per_episode(feats.shape[0])  # (B, 1)
        metrics: dict[str, float] = {"lambda_": lam.mean().item()}
        losses: dict[str, torch.Tensor] = {}

        # 1. reward critic: twin Q, one-step soft targets from the Polyak target (clipped double Q)
        with torch.no_grad():
            q_next = self.critic_target(feats, prev, lengths=seen)[0].min(0).values  # (B, T + 1, 2)
            v_next = (pi * (q_next - alpha * logp)).sum(-1)  # (B, T + 1)
            rewards, v_end = self._reward_terms(batch, mult)  # (B, T), (B,)
            y = n_step_targets(rewards, v_next, v_end, lengths, terminated, sac.gamma, 1)
        q = self.critic(feats[:, :-1], prev[:, :-1], lengths=lengths)[0]  # (2, B, T, 2)
        taken = batch.actions[None, :, :, None].expand(2, -1, -1, 1)  # (2, B, T, 1)
        q_taken = q.gather(-1, taken).squeeze(-1)  # (2, B, T)
        critic_loss = masked_mean(((q_taken - y[None]) ** 2).sum(0), mask)
        losses["critic"] = self._backward("critic", critic_loss, self.critic_opt, self.critic)
        metrics.update(q=masked_mean(q_taken.detach()[0], mask).item(),
                       q_target=masked_mean(y, mask).item())
        q_actor = q.detach().min(0).values  # (B, T, 2): what the actor maximises

        # 2. failure critic: undiscounted P(fail from here), n-step targets (cost_critic mode)
        if self.cost is not None and self.cost_target is not None:
            with torch.no_grad():
                greedy = pi.argmax(-1)  # (B, T + 1): the actions of the shipped policy
                deviates = (batch.actions != greedy[:, :-1]) & (mask > 0)  # (B, T)
                qc_next = self.cost_target(feats, prev, lengths=seen)[0][0]  # (B, T + 1, 2)
                costs = self._costs(batch)  # (B, T)
                yc = mixed_targets(costs, qc_next, pi, greedy, steps_to_deviation(deviates),
                                   lengths, terminated, sac.cost_n_step)  # (B, T)
            qc = self.cost(feats[:, :-1], prev[:, :-1], lengths=lengths)[0][0]  # (B, T, 2)
            qc_taken = qc.gather(-1, batch.actions[..., None]).squeeze(-1)  # (B, T)
            cost_loss = masked_mean((qc_taken - yc) ** 2, mask)
            assert self.cost_opt is not None
            losses["cost"] = self._backward("cost", cost_loss, self.cost_opt, self.cost)
            # the Lagrangian -Q_r + lambda Q_c, each episode at its own budget's lambda
            q_actor = q_actor - lam[..., None] * qc.detach()  # (B, T, 2)
            if self.constraint.prices is not None:
                # prices span two decades: in units of (1 + lambda) the entropy term weighs
                # alike at every price (the best action of each state is unchanged)
                q_actor = q_actor / (1.0 + lam[..., None])
            metrics.update(q_cost=masked_mean(qc_taken.detach(), mask).item(),
                           q_cost_start=qc_taken.detach()[:, 0].mean().item())

        # 3. actor: minimise E_pi[alpha log pi - Q], exact over both actions
        pi_t, logp_t = pi[:, :-1], logp[:, :-1]  # (B, T, 2)
        actor_loss = masked_mean((pi_t * (alpha * logp_t - q_actor)).sum(-1), mask)
        losses["actor"] = self._backward("actor", actor_loss, self.actor_opt, self.actor)

        # 4. temperature: log alpha moves the mean policy entropy towards its target, on the
        # steps with a choice (a masked step has entropy 0 by construction)
        free = mask * allowed[:, :-1].all(-1).float()  # (B, T)
        entropy = masked_mean(-(pi_t * logp_t).sum(-1), free).detach()  # scalar
        alpha_loss = self.log_alpha * (entropy - sac.target_entropy)
        losses["alpha"] = self._backward("alpha", alpha_loss, self.alpha_opt, None)
        metrics.update(entropy=entropy.item(),
                       p_localize=masked_mean(pi_t[..., 1].detach(), mask).item())

        # 5. every loss and gradient was finite: step, then move the targets
        for opt in self.optimizers().values():
            opt.step()
        self._polyak()
        return {**metrics, **{f"{name}_loss": loss.item() for name, loss in losses.items()},
                "alpha": self.alpha}

    def _backward(self, name: str, loss: torch.Tensor, opt: torch.optim.Optimizer,
                  module: nn.Module | None) -> torch.Tensor:
        """zero_grad, backward and clip one loss; raise before any step if it is not finite."""
        if not torch.isfinite(loss):
            raise NonFiniteError(f"non-finite loss {{{name!r}: {loss.item()}}}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if module is not None:
            norm = nn.utils.clip_grad_norm_(module.parameters(), self.sac.grad_clip)
            if not torch.isfinite(norm):
                raise NonFiniteError(f"non-finite gradient norm in the {name} network")
        return loss

    def _costs(self, batch: Batch) -> torch.Tensor:
        """What the failure critic counts per decision (B, T): the failure indicator, or the
        risk spent beyond the budget (``constraint.cost = "overspend"``)."""
        if self.constraint.cost == "failure":
            return batch.costs
        assert self.features is not None and self.features.budget
        return overspend(batch.features[:, :-1], batch.actions, self.features) * batch.mask

    def _reward_terms(self, batch: Batch, mult: Multiplier) -> tuple[torch.Tensor, torch.Tensor]:
        """Rewards the reward critic learns and the value of the absorbing end states."""
        if self.constraint.mode != "shaped":
            return batch.rewards, torch.zeros(batch.rewards.shape[0])
        g, lam = self.sac.gamma, mult.lam
        failed = (batch.costs * batch.mask).sum(1) > 0  # (B,)
        offset = mult.threshold * (1.0 - g)
        alive = 1.0 - batch.costs
        shaped = batch.rewards + lam * (alive - offset) * batch.mask
        # after success the vehicle survives forever, after failure it never does
        v_term = lam * ((~failed).float() - offset) / (1.0 - g)
        return shaped, v_term

    @torch.no_grad()
    def _polyak(self) -> None:
        mods = self.modules()
        for name in ("critic", "cost"):
            if name in mods:
                torch._foreach_lerp_(list(mods[f"{name}_target"].parameters()),
                                     list(mods[name].parameters()), self.sac.tau)

    # ------------------------------------------------------------------ state
    def modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "cost": self.cost, "cost_target": self.cost_target}
        return {k: m for k, m in mods.items() if m is not None}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"actor": self.actor_opt, "critic": self.critic_opt, "alpha": self.alpha_opt,
                "cost": self.cost_opt}
        return {k: o for k, o in opts.items() if o is not None}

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


def _adam(params: Iterable[torch.Tensor], lr: float) -> torch.optim.Adam:
    """Adam in one fused kernel per step (5 % of an update saved against the per-tensor
    loops, BENCHMARKS.md issue 16)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def _frozen_copy(module: RecurrentNet) -> RecurrentNet:
    target = copy.deepcopy(module)
    for p in target.parameters():
        p.requires_grad_(False)
    return target
