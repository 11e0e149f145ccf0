"""Headless training: rounds of batched episodes, SAC updates, lambda, evaluation, checkpoints.

One *round* runs ``n_envs`` episodes together (``greedy_envs`` of them greedy, the policy we
ship; the rest sample) and then ``updates_per_round`` gradient updates. Everything that happens
is a function of the config, the seed and the round boundary state, and checkpoints are written
only at round boundaries, so a run resumed from ``last.pt`` repeats the uninterrupted run.

A run directory holds ``config.json``, ``episodes.csv``, ``updates.csv``, ``evals.csv``,
``last.pt`` (trainer checkpoint), ``best.pt`` (policy chosen feasibility first on held-out
greedy evaluations) and ``final.pt`` (the policy at the end).
"""

from __future__ import annotations

import copy
import csv
import json
import math
import signal
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from uwloc.config import to_dict
from uwloc.errors import UwlocError
from uwloc.rl import checkpoint
from uwloc.rl.collect import EnvLike, collect
from uwloc.rl.config import RESUMABLE, RunConfig
from uwloc.rl.evaluate import EvalResult, evaluate
from uwloc.rl.lagrange import DualVariable
from uwloc.rl.metrics import CsvSink, MetricsSink
from uwloc.rl.policy import RecurrentPolicy
from uwloc.rl.replay import Episode, EpisodeReplay
from uwloc.rl.sac import DiscreteSAC, Multiplier, NonFiniteError
from uwloc.rl.selection import Candidate, CandidatePool, choose, ranked

SEED_LOW, SEED_HIGH = 1_000_000, 2**31 - 1  # training episode seeds: never 0..999_999
MAX_NONFINITE = 5  # consecutive skipped updates before the run stops


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    rounds: int = 0
    evals: int = 0
    wall_time: float = 0.0
    nonfinite: int = 0
    eval_seconds: float = 0.0  # wall time of the last evaluation per episode (the reserve)
    last_eval_steps: int = -1  # env steps at the last evaluation


@dataclass
class Best:
    """The selected policy's evaluation (feasibility first, then fewest localizations)."""

    eval: int = -1
    feasible: bool = False
    failure_rate: float = math.inf
    localizations: float = math.inf
    score: float = -math.inf  # BaseRL: mean evaluation return
    env_steps: int = 0


@dataclass
class TrainResult:
    run_dir: Path
    counters: Counters
    best: Best
    interrupted: bool = False
    evals: list[dict[str, float]] = field(default_factory=list)


class Trainer:
    """Builds or restores everything a run needs from ``config`` (or ``run_dir/last.pt``)."""

    def __init__(self, config: RunConfig, env_factory: Callable[[], EnvLike], run_dir: Path,
                 sinks: Sequence[MetricsSink] = (), resume: bool = False,
                 progress: bool = True) -> None:
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        tc = config.train
        torch.manual_seed(tc.seed)
        self.features = config.features
        self.agent = DiscreteSAC(self.features.dim, config.net, config.sac, config.constraint)
        self.policy = self.agent.policy(self.features)
        self.greedy_policy = self.agent.greedy_policy(self.features)
        self.dual = DualVariable(config.constraint, config.sac.gamma)
        self.replay = EpisodeReplay(tc.buffer_episodes, tc.max_episode_steps, self.features.dim)
        self.rng = np.random.default_rng(tc.seed)
        self.counters = Counters()
        self.best = Best()
        self.window: deque[tuple[float, float, float]] = deque(maxlen=100)
        self.envs = [env_factory() for _ in range(tc.n_envs)]
        self.eval_seeds = list(range(tc.eval_seed, tc.eval_seed + tc.eval_episodes))
        first = tc.eval_seed + tc.eval_episodes
        self.final_seeds = list(range(first, first + tc.final_episodes))
        first += tc.final_episodes
        self.confirm_seeds = list(range(first, first + tc.confirm_episodes))
        self.pool = CandidatePool(tc.final_candidates if config.constraint.enabled else 0,
                                  config.constraint.c_hat)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        offsets = None
        if resume:
            offsets = self._restore(self.run_dir / "last.pt")
            (self.run_dir / "config.json").write_text(json.dumps(to_dict(config), indent=2))
        else:
            if (self.run_dir / "last.pt").exists():
                raise UwlocError(f"{self.run_dir} already holds a run (last.pt); pass --resume "
                                 f"to continue it or choose another --out")
            (self.run_dir / "config.json").write_text(json.dumps(to_dict(config), indent=2))
        self.csv = CsvSink(self.run_dir, offsets)
        self.sinks: list[MetricsSink] = [self.csv, *sinks]
        self._stop_requested = False
        self._evals: list[dict[str, float]] = []

    # ------------------------------------------------------------------ the loop
    def train(self) -> TrainResult:
        torch.set_num_threads(self.config.train.torch_threads)
        previous = self._install_sigint()
        start = time.perf_counter() - self.counters.wall_time
        bar = self._bar()
        interrupted = False
        try:
            while not self._budget_spent(start):
                self._round(start)
                bar.update(self._bar_position(start) - bar.n)
                bar.set_postfix(self._postfix(), refresh=False)
                if self._stop_requested:
                    interrupted = True
                    break
            self.counters.wall_time = time.perf_counter() - start
            if not interrupted and self.counters.last_eval_steps != self.counters.env_steps:
                self._evaluate()
            self._save_trainer()
            self._save_policy(self.run_dir / "final.pt", self._last_eval())
            if not interrupted and self.pool.items:
                self._final_selection()
        finally:
            bar.close()
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            for sink in self.sinks:
                sink.close()
        return TrainResult(self.run_dir, self.counters, self.best, interrupted, self._evals)

    def _round(self, start: float) -> None:
        tc = self.config.train
        c = self.counters
        seeds = self.rng.integers(SEED_LOW, SEED_HIGH, size=tc.n_envs)
        greedy = np.arange(tc.n_envs) < tc.greedy_envs
        torch.set_num_threads(1)  # batch-of-8 forward passes: threads only add overhead
        episodes = collect(self.envs, seeds, self.policy, greedy, self.rng,
                           max_steps=tc.max_episode_steps, greedy_policy=self.greedy_policy)
        torch.set_num_threads(tc.torch_threads)
        for ep in episodes:
            self._record_episode(ep, start)
        if c.episodes >= tc.warmup_episodes:
            self._updates(start)
        c.rounds += 1
        c.wall_time = time.perf_counter() - start
        before = c.env_steps - sum(e.length for e in episodes)
        if _crossed(before, c.env_steps, tc.eval_every_steps):
            self._evaluate()
        if _crossed(before, c.env_steps, tc.checkpoint_every_steps):
            self._save_trainer()

    def _record_episode(self, ep: Episode, start: float) -> None:
        c = self.counters
        c.episodes += 1
        c.env_steps += ep.length
        self.replay.add(ep)
        source = self.config.constraint.source
        if source == "all" or ep.greedy:
            self.dual.observe(ep.failed, ep.length)
        self.window.append((float(ep.success), float(ep.failed), float(ep.localizations)))
        w = np.asarray(self.window)
        row = {"return": float(ep.rewards.sum()), "success": ep.success, "failure": ep.failed,
               "timeout": not ep.terminated, "localizations": ep.localizations,
               "steps": ep.length, "env_steps": c.env_steps,
               "wall_time": time.perf_counter() - start, "lambda": self.dual.lam,
               "success_rate": float(w[:, 0].mean()), "failure_rate": float(w[:, 1].mean()),
               "localizations_mean": float(w[:, 2].mean()), "greedy": ep.greedy}
        for sink in self.sinks:
            sink.log_episode(c.episodes, row)

    def _updates(self, start: float) -> None:
        tc, c = self.config.train, self.counters
        sums: dict[str, float] = {}
        tic = time.perf_counter()
        done = 0
        for _ in range(tc.updates_per_round):
            batch = self.replay.sample(self.config.sac.batch_episodes, self.rng)
            mult = Multiplier(self.dual.lam, self.dual.threshold)
            try:
                m = self.agent.update(batch, mult)
            except NonFiniteError as exc:
                c.nonfinite += 1
                tqdm.write(f"uwloc train: skipped an update: {exc}")
                if c.nonfinite >= MAX_NONFINITE:
                    raise UwlocError(f"{MAX_NONFINITE} consecutive non-finite updates; the "
                                     f"last good checkpoint is {self.run_dir / 'last.pt'}; "
                                     f"lower sac.lr or sac.grad_clip") from None
                continue
            c.nonfinite = 0
            c.updates += 1
            done += 1
            for k, v in m.items():
                sums[k] = sums.get(k, 0.0) + v
        if done:
            row: dict[str, float] = {k.rstrip("_"): v / done for k, v in sums.items()}
            row.update(env_steps=c.env_steps, wall_time=time.perf_counter() - start,
                       update_ms=(time.perf_counter() - tic) * 1e3 / done)
            for sink in self.sinks:
                sink.log_update(c.updates, row)

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self) -> EvalResult:
        tc, c = self.config.train, self.counters
        tic = time.perf_counter()
        result = evaluate(self.envs, self.greedy_policy, self.eval_seeds, tc.max_episode_steps)
        c.eval_seconds = (time.perf_counter() - tic) / len(self.eval_seeds)
        c.last_eval_steps = c.env_steps
        c.evals += 1
        is_best = self._consider(result)
        self.pool.offer(Candidate(
            c.evals, c.env_steps, c.wall_time, result.episodes,
            round(result.failure_rate * result.episodes), result.localizations,
            {k: v.clone() for k, v in self.agent.greedy_actor.state_dict().items()},
            lam=self.dual.lam))
        row = {**result.row(), "env_steps": c.env_steps, "wall_time": c.wall_time,
               "lambda": self.dual.lam, "feasible": self._feasible(result), "best": is_best}
        self._evals.append(row)
        for sink in self.sinks:
            log_eval = getattr(sink, "log_eval", None)
            if log_eval is not None:
                log_eval(c.evals, row)
        if is_best:
            self._save_policy(self.run_dir / "best.pt", row)
        return result

    def _feasible(self, r: EvalResult) -> bool:
        cfg = self.config
        if not cfg.constraint.enabled:
            return True
        return r.failure_rate <= cfg.constraint.c_hat - cfg.train.select_margin

    def _consider(self, r: EvalResult) -> bool:
        """Feasible beats infeasible; among feasible, fewer localizations (then lower
        failure); among infeasible, lower failure. BaseRL: the higher evaluation return."""
        b = self.best
        feasible = self._feasible(r)
        score = -r.localizations + float(self.config.env.get("reward_fail", 0.0)) * r.failure_rate
        if not self.config.constraint.enabled:
            better = score > b.score
        elif feasible != b.feasible:
            better = feasible
        elif feasible:
            better = (r.localizations, r.failure_rate) < (b.localizations, b.failure_rate)
        else:
            better = (r.failure_rate, r.localizations) < (b.failure_rate, b.localizations)
        if better:
            self.best = Best(self.counters.evals, feasible, r.failure_rate, r.localizations,
                             score, self.counters.env_steps)
        return better

    def _final_selection(self) -> Candidate:
        """Score every pool candidate at every decision threshold on the final seeds, play
        the shortlist again on fresh ones, and ship the choice on the pooled episodes. No
        point is scored on the screening episodes that admitted it to the pool."""
        cfg, tc = self.config, self.config.train
        c_hat, limit = cfg.constraint.c_hat, cfg.constraint.c_hat - tc.final_margin
        scratch = copy.deepcopy(self.agent.greedy_actor)
        points = []
        for cand in self.pool.items:
            scratch.load_state_dict(cand.actor)
            for t in tc.final_thresholds:
                policy = RecurrentPolicy(scratch, self.features, cfg.net, t)
                result = evaluate(self.envs, policy, self.final_seeds, tc.max_episode_steps)
                points.append(cand.at_threshold(t, result))
        # within the budget itself: the margin is kept by the choice, made on more episodes
        shortlist = ranked(points, c_hat)[:tc.confirm_candidates]
        confirmed = []
        for point in shortlist:
            scratch.load_state_dict(point.actor)
            policy = RecurrentPolicy(scratch, self.features, cfg.net, point.threshold)
            more = evaluate(self.envs, policy, self.confirm_seeds, tc.max_episode_steps)
            confirmed.append(point.pooled(more))
        chosen = choose(confirmed or points, limit)
        rows = [{**c.summary(), "stage": "final",
                 "shortlisted": any(c is s for s in shortlist), "chosen": c is chosen}
                for c in points]
        rows += [{**c.summary(), "stage": "confirm", "shortlisted": True,
                  "chosen": c is chosen} for c in confirmed]
        with open(self.run_dir / "selection.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        meta = {"env_steps": chosen.env_steps, "wall_time": chosen.wall_time,
                "lambda": chosen.lam, "threshold": chosen.threshold, "eval": chosen.summary(),
                "selection": "the pool scored at each decision threshold on the final seeds, "
                             "the shortlist confirmed on fresh seeds (selection.csv)"}
        checkpoint.save(self.run_dir / "best.pt", "policy", {
            "config": to_dict(cfg), "actor": chosen.actor, "meta": meta})
        self.best = Best(chosen.eval, chosen.failure_rate <= limit, chosen.failure_rate,
                         chosen.localizations, -chosen.localizations, chosen.env_steps)
        return chosen

    def _last_eval(self) -> dict[str, float]:
        return self._evals[-1] if self._evals else {}

    # ------------------------------------------------------------------ checkpoints
    def _save_policy(self, path: Path, evaluation: dict[str, float]) -> None:
        meta = {"env_steps": self.counters.env_steps, "wall_time": self.counters.wall_time,
                "episodes": self.counters.episodes, "lambda": self.dual.lam,
                "eval": {k: float(v) for k, v in evaluation.items()}}
        checkpoint.save(path, "policy", {"config": to_dict(self.config),
                                         "actor": self.agent.greedy_actor.state_dict(),
                                         "meta": meta})

    def _save_trainer(self) -> None:
        if not self.agent.all_finite():
            raise UwlocError("non-finite network parameters: not overwriting "
                             f"{self.run_dir / 'last.pt'}")
        checkpoint.save(self.run_dir / "last.pt", "trainer", {
            "config": to_dict(self.config),
            "agent": self.agent.state_dict(),
            "dual": self.dual.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "counters": dict(self.counters.__dict__),
            "best": {k: float(v) if isinstance(v, float) else v
                     for k, v in self.best.__dict__.items()},
            "window": [list(w) for w in self.window],
            "csv_offsets": self.csv.offsets(),
            "pool": self.pool.state_dict(),
        })

    def _restore(self, path: Path) -> dict[str, int]:
        data = checkpoint.load(path, kind="trainer")
        if _fixed_part(data.get("config")) != _fixed_part(to_dict(self.config)):
            raise UwlocError(f"{path}: the checkpoint's config differs from this run's "
                             f"config.json (on --resume only {', '.join(RESUMABLE)} may "
                             f"change)")
        try:
            self.agent.load_state_dict(data["agent"])
            self.dual.load_state_dict(data["dual"])
            self.replay.load_state_dict(data["replay"])
            self.rng.bit_generator.state = data["rng"]
            torch.set_rng_state(data["torch_rng"])
            self.counters = Counters(**data["counters"])
            self.best = Best(**data["best"])
            self.window = deque((tuple(w) for w in data["window"]), maxlen=100)
            offsets = dict(data["csv_offsets"])
            self.pool.load_state_dict(data["pool"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise UwlocError(f"{path}: checkpoint does not match this run "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
        return offsets

    # ------------------------------------------------------------------ plumbing
    def _budget_spent(self, start: float) -> bool:
        """Env steps, or minutes less the time the final selection will take."""
        tc = self.config.train
        if tc.steps is not None and self.counters.env_steps >= tc.steps:
            return True
        # the closing screening and the final selection of the pool as it stands (a long run
        # fills it early), at the last screening's pace per episode plus 15 % (its episodes
        # ran a little faster than the selection's, measured)
        episodes = tc.eval_episodes + tc.final_eval_episodes(len(self.pool.items))
        reserve = 1.15 * self.counters.eval_seconds * episodes
        return tc.minutes is not None and time.perf_counter() - start >= tc.minutes * 60 - reserve

    def _bar(self) -> tqdm:
        tc = self.config.train
        by_steps = tc.steps is not None
        total = tc.steps if by_steps else int(tc.minutes * 60)  # type: ignore[operator]
        bar = tqdm(total=total, unit="step" if by_steps else "s", desc=self.config.algo,
                   disable=not self.progress, mininterval=1.0, dynamic_ncols=True)
        return bar

    def _bar_position(self, start: float) -> int:
        tc = self.config.train
        if tc.steps is not None:
            return min(self.counters.env_steps, tc.steps)
        return min(int(time.perf_counter() - start), int(tc.minutes * 60))  # type: ignore[operator]

    def _postfix(self) -> dict[str, str]:
        w = np.asarray(self.window) if self.window else np.zeros((1, 3))
        return {"ep": str(self.counters.episodes), "succ": f"{w[:, 0].mean():.2f}",
                "fail": f"{w[:, 1].mean():.2f}", "loc": f"{w[:, 2].mean():.1f}",
                "lam": f"{self.dual.lam:.1f}"}

    def _install_sigint(self) -> Any:
        """First Ctrl-C: finish the round, save, exit cleanly. Second: stop at once."""

        def handler(signum: int, frame: Any) -> None:
            if self._stop_requested:
                raise KeyboardInterrupt
            self._stop_requested = True
            tqdm.write("uwloc train: stopping after this round (Ctrl-C again to abort)")

        try:
            return signal.signal(signal.SIGINT, handler)
        except ValueError:  # not the main thread
            return None


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in (before, after]."""
    return after // every > before // every


def _fixed_part(config: Any) -> Any:
    """A config dict minus the fields a resumed run may change."""
    if not isinstance(config, dict) or not isinstance(config.get("train"), dict):
        return config
    free = {k.split(".", 1)[1] for k in RESUMABLE}
    train = {k: v for k, v in config["train"].items() if k not in free}
    return {**config, "train": train}
