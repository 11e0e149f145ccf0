"""Headless training: collect -> update -> evaluate -> checkpoint, in rounds, then the selection.

One *round* runs ``n_envs`` episodes together (``greedy_envs`` of them greedy, the policy we
ship; the rest sample), then ``updates_per_round`` gradient updates; every ``eval_every_steps``
env steps the greedy policy is screened on held-out seeds and offered to the
:class:`~uwloc.rl.selection.Selection`; ``last.pt`` is written after the first minute and then
every few (``train.checkpoint_*``). Everything that happens is a function of the config, the
seed and the state at a round boundary, and checkpoints are written only there, so a run
resumed from ``last.pt`` repeats the uninterrupted run, whenever it was killed.

A run directory holds ``config.json``, ``episodes.csv``, ``updates.csv``, ``evals.csv``
(flushed row by row), ``last.pt`` (trainer checkpoint), ``best.pt`` (the selection's choice;
while the run lasts, its best screening so far), ``final.pt`` (the policy at the end) and
``selection.csv`` (every point the final selection scored).
"""

from __future__ import annotations

import json
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from uwloc.atomic import atomic_write_text
from uwloc.config import to_dict
from uwloc.errors import UwlocError
from uwloc.progress import progress as progress_bar
from uwloc.rl import checkpoint
from uwloc.rl.collect import BatchEnv, EnvLike, EnvList, collect
from uwloc.rl.config import RESUMABLE, RunConfig, run_config_from_dict
from uwloc.rl.evaluate import Score, budgets_for, evaluate
from uwloc.rl.lagrange import DualVariable
from uwloc.rl.metrics import CsvSink, MetricsSink
from uwloc.rl.networks import make_actor
from uwloc.rl.policy import RecurrentPolicy
from uwloc.rl.replay import Batch, Episode, EpisodeReplay
from uwloc.rl.sac import DiscreteSAC, Multiplier, NonFiniteError
from uwloc.rl.selection import Candidate, FinalChoice, Selection, write_rows

SEED_LOW, SEED_HIGH = 1_000_000, 2**31 - 1  # training episode seeds: never 0..999_999
MAX_NONFINITE = 5  # consecutive skipped updates before the run stops
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what timeout/schedulers send
# what a run writes into its directory; --overwrite removes exactly these
RUN_FILES = ("config.json", "episodes.csv", "updates.csv", "evals.csv", "last.pt", "best.pt",
             "final.pt", "selection.csv")


def check_run_dir(run_dir: Path, resume: bool, overwrite: bool) -> None:
    """Can a run start (or, ``resume``, continue) in ``run_dir``? Raises the one-line reason,
    before any env is built or step taken (``uwloc train`` calls it first thing)."""
    d = Path(run_dir)
    if d.exists() and not d.is_dir():
        raise UwlocError(f"--out {d} exists and is not a folder")
    if resume:
        if not (d / "last.pt").is_file():
            raise UwlocError(f"--resume: {d / 'last.pt'} does not exist (the run stopped "
                             f"before its first checkpoint, or never started); start again "
                             f"with --overwrite")
    elif not overwrite and d.is_dir() and any(d.iterdir()):
        raise UwlocError(f"{d} already holds a run; pass --resume to continue it, "
                         f"--overwrite to start again, or choose another --out")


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
    # the budget (steps, minutes) training ran out of; a resume with the same budget trains
    # no further and only finishes what is unfinished
    spent_budget: list[float | None] | None = None


@dataclass
class TrainResult:
    run_dir: Path
    counters: Counters
    best: Candidate | None
    feasible: bool  # whether ``best`` meets the budget (failure, timeouts) by its own rule
    interrupted: bool = False


class Trainer:
    """Builds or restores everything a run needs from ``config`` (or ``run_dir/last.pt``).

    A fresh run refuses a non-empty ``run_dir`` unless ``overwrite`` (which removes the files
    of the run that was there); ``resume`` continues the run in it. ``env_factory()`` makes
    one env; with ``train.maps`` or ``selection.maps`` it is called with a map name.
    ``batch(envs)`` makes the training envs, and the selection's, one :class:`BatchEnv`
    (the simulator's vector env batches their filters; default :class:`EnvList`, one by
    one); the episodes are the same either way.
    """

    def __init__(self, config: RunConfig, env_factory: Callable[..., EnvLike], run_dir: Path,
                 sinks: Sequence[MetricsSink] = (), resume: bool = False,
                 overwrite: bool = False, progress: bool = True,
                 batch: Callable[[list[EnvLike]], BatchEnv] = EnvList,
                 final_choice: FinalChoice | None = None) -> None:
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        self.final_choice = final_choice  # the final selection's choice, made elsewhere
        tc = config.train
        torch.manual_seed(tc.seed)
        self.features = config.features
        self.agent = DiscreteSAC(self.features.dim, config.net, config.sac, config.constraint,
                                 self.features)
        self.policy = self.agent.policy(self.features)
        self.dual = DualVariable(config.constraint, config.sac.gamma)
        self.replay = EpisodeReplay(tc.buffer_episodes, tc.max_episode_steps, self.features.dim)
        self.rng = np.random.default_rng(tc.seed)
        self.counters = Counters()
        # recent episodes' (success, failure, localizations): the smoothed rates in
        # episodes.csv, over the same window as the constraint's estimate
        self.window: deque[tuple[float, float, float]] = deque(maxlen=config.constraint.window)
        self.envs = batch(make_envs(env_factory, tc.maps, tc.n_envs))
        self.select_envs = (batch(make_envs(env_factory, config.selection.maps, tc.n_envs))
                            if config.selection.maps else self.envs)
        self.eval_seeds = list(range(tc.eval_seed, tc.eval_seed + tc.eval_episodes))
        self.selection = Selection(config.selection, config.constraint,
                                   tc.eval_seed + tc.eval_episodes,
                                   float(config.env.get("reward_fail", 0.0)))
        offsets = self._restore() if resume else self._fresh_directory(overwrite)
        atomic_write_text(self.run_dir / "config.json", json.dumps(to_dict(config), indent=2))
        self.csv = CsvSink(self.run_dir, offsets)
        self.sinks: list[MetricsSink] = [self.csv, *sinks]
        self._stop_requested = False
        self._last_eval: dict[str, float] = {}  # this session's last screening (final.pt)

    # ------------------------------------------------------------------ the loop
    def train(self) -> TrainResult:
        tc, c = self.config.train, self.counters
        torch.set_num_threads(tc.torch_threads)
        session = time.perf_counter()
        start = session - c.wall_time
        next_checkpoint = session + tc.checkpoint_first_s
        interrupted = worked = False  # worked: a round ran in this session
        try:
            with self._stop_on_signals():
                # the bar covers the budget only: its last line's rate is training's, not
                # that of the closing screening and selection after it
                with self._bar() as bar:
                    while not self._budget_spent(start):
                        before = c.env_steps
                        self._collect(start)
                        self._update(start)
                        c.rounds += 1
                        c.wall_time = time.perf_counter() - start
                        worked = True
                        if _crossed(before, c.env_steps, tc.eval_every_steps):
                            self._evaluate()
                        if time.perf_counter() >= next_checkpoint:
                            self._save_trainer()
                            next_checkpoint = time.perf_counter() + tc.checkpoint_every_s
                        bar.update(min(self._bar_position(start), bar.total) - bar.n)
                        bar.set_postfix(self._postfix(), refresh=False)
                        if self._stop_requested:
                            interrupted = True
                            break
                if not interrupted:
                    self._finish(start)
                elif worked:
                    self._save_trainer()
                    self._save_policy(self.run_dir / "final.pt")
        finally:
            for sink in self.sinks:
                sink.close()
        best = self.selection.best
        feasible = best is not None and self.selection.feasible(best, self.selection.done)
        return TrainResult(self.run_dir, c, best, feasible, interrupted)

    def _finish(self, start: float) -> None:
        """What a run owes once its budget is spent, each part only if it is not done yet:
        the closing screening, the checkpoints, the final selection."""
        c, tc = self.counters, self.config.train
        due = c.spent_budget != [tc.steps, tc.minutes]
        if c.last_eval_steps != c.env_steps:
            self._evaluate()
            due = True
        c.wall_time = time.perf_counter() - start
        c.spent_budget = [tc.steps, tc.minutes]
        if due:
            self._save_trainer()
            self._save_policy(self.run_dir / "final.pt")
        if self.selection.pool and not self.selection.done:
            self._choose()
            self._save_trainer()

    # ------------------------------------------------------------------ collect
    def _collect(self, start: float) -> None:
        tc, c = self.config.train, self.counters
        seeds = self.rng.integers(SEED_LOW, SEED_HIGH, size=tc.n_envs)
        greedy = np.arange(tc.n_envs) < tc.greedy_envs
        budgets = self._draw_budgets(tc.n_envs)
        torch.set_num_threads(1)  # batch-of-8 forward passes: threads only add overhead
        episodes = collect(self.envs, seeds, self.policy, greedy, self.rng,
                           max_steps=tc.max_episode_steps, budgets=budgets)
        torch.set_num_threads(tc.torch_threads)
        for ep in episodes:
            c.episodes += 1
            c.env_steps += ep.length
            self.replay.add(ep)
            if self.config.constraint.source == "all" or ep.greedy:
                self.dual.observe(ep.failed, ep.length, ep.budget, ep.floor0, ep.ledger)
            self._log_episode(ep, start)

    def _draw_budgets(self, n: int) -> np.ndarray | None:
        """Each episode's c_hat: drawn uniformly from ``constraint.c_range`` with the run's
        generator (so a resumed run draws the same), else the fixed c_hat (None without a
        constraint: no budget)."""
        cc = self.config.constraint
        if not cc.enabled:
            return None
        if cc.c_range is None:
            return np.full(n, cc.c_hat)
        return self.rng.uniform(*cc.c_range, size=n)

    def _log_episode(self, ep: Episode, start: float) -> None:
        c = self.counters
        self.window.append((float(ep.success), float(ep.failed), float(ep.localizations)))
        success, failure, localizations = self._rates()
        row = {"return": float(ep.rewards.sum()), "success": ep.success, "failure": ep.failed,
               "timeout": not ep.terminated, "localizations": ep.localizations,
               "steps": ep.length, "env_steps": c.env_steps,
               "wall_time": time.perf_counter() - start, "lambda": self.dual.lam,
               "c_hat": ep.budget, "ledger": ep.ledger,
               "success_rate": success, "failure_rate": failure,
               "localizations_mean": localizations, "greedy": ep.greedy}
        for sink in self.sinks:
            sink.log_episode(c.episodes, row)

    # ------------------------------------------------------------------ update
    def _update(self, start: float) -> None:
        tc, c = self.config.train, self.counters
        if c.episodes < tc.warmup_episodes:
            return
        sums: dict[str, float] = {}
        tic = time.perf_counter()
        done = 0
        for _ in range(tc.updates_per_round):
            batch = self.replay.sample(self.config.sac.batch_episodes, self.rng)
            mult = Multiplier(self._lambdas(batch), self.dual.threshold)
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

    def _lambdas(self, batch: Batch) -> float | torch.Tensor:
        """lambda for the batch: one, or each episode's lambda(c) (B,) over budget bins."""
        if self.config.constraint.c_range is None or batch.budgets is None:
            return self.dual.lam
        c = batch.budgets.numpy().astype(float)
        c = np.where(np.isnan(c), self.config.constraint.c_hat, c)
        return torch.from_numpy(self.dual.at(c).astype(np.float32))

    # ------------------------------------------------------------------ evaluate
    def _evaluate(self) -> None:
        """Screen the greedy policy on the held-out screening seeds; offer it for selection."""
        c = self.counters
        tic = time.perf_counter()
        result = self._score(self.policy, self.eval_seeds)
        c.eval_seconds = (time.perf_counter() - tic) / len(self.eval_seeds)
        c.last_eval_steps = c.env_steps
        c.evals += 1
        actor = {k: v.clone() for k, v in self.agent.actor.state_dict().items()}
        candidate = Candidate(**result.counts(), actor=actor, eval=c.evals,
                              env_steps=c.env_steps, wall_time=c.wall_time, lam=self.dual.lam)
        is_best = self.selection.offer(candidate)
        row = {**result.row(), "env_steps": c.env_steps, "wall_time": c.wall_time,
               "lambda": self.dual.lam, "feasible": self.selection.feasible(candidate),
               "best": is_best}
        self._last_eval = row
        for sink in self.sinks:
            sink.log_eval(c.evals, row)
        if is_best:
            self._save_choice(candidate, "the best screening so far (the run is not finished)")

    def _score(self, policy: RecurrentPolicy, seeds: Sequence[int]) -> Score:
        """The greedy ``policy`` on the selection envs, its episodes split across
        ``selection.budgets`` (scored per budget), or all at c_hat."""
        cfg = self.config
        if not cfg.constraint.enabled:
            return evaluate(self.select_envs, policy, seeds, cfg.train.max_episode_steps)
        budgets = budgets_for(cfg.selection.budgets or (cfg.constraint.c_hat,), len(seeds))
        result = evaluate(self.select_envs, policy, seeds, cfg.train.max_episode_steps,
                          budgets)
        return result if cfg.selection.budgets else replace(result, by_budget=())

    def _choose(self) -> None:
        """The final selection; ``best.pt`` and ``selection.csv`` become its choice."""
        cfg = self.config
        scratch = make_actor(self.features.dim, cfg.net, self.features)

        def score(actor: dict[str, torch.Tensor], threshold: float,
                  seeds: Sequence[int]) -> Score:
            scratch.load_state_dict(actor)
            policy = RecurrentPolicy(scratch, self.features, cfg.net, threshold,
                                     cfg.sac.mask_repeat_localize)
            return self._score(policy, seeds)

        rows = self.selection.choose(score, self.final_choice)
        write_rows(self.run_dir / "selection.csv", rows)
        assert self.selection.chosen is not None
        self._save_choice(self.selection.chosen,
                          "the pool scored at each decision threshold on the final seeds, "
                          + ("the shortlist confirmed on fresh seeds (selection.csv)"
                             if self.final_choice is None else
                             f"chosen {self.final_choice.how}, confirmed on fresh seeds"))

    # ------------------------------------------------------------------ checkpoint
    def _save_choice(self, chosen: Candidate, how: str) -> None:
        meta = {"env_steps": chosen.env_steps, "wall_time": chosen.wall_time,
                "lambda": chosen.lam, "threshold": chosen.threshold,
                "eval": chosen.summary(), "selection": how}
        checkpoint.save(self.run_dir / "best.pt", "policy", {
            "config": to_dict(self.config), "actor": chosen.actor, "meta": meta})

    def _save_policy(self, path: Path) -> None:
        c = self.counters
        meta = {"env_steps": c.env_steps, "wall_time": c.wall_time, "episodes": c.episodes,
                "lambda": self.dual.lam,
                "eval": {k: float(v) for k, v in self._last_eval.items()}}
        checkpoint.save(path, "policy", {"config": to_dict(self.config),
                                         "actor": self.agent.actor.state_dict(), "meta": meta})

    def _save_trainer(self) -> None:
        if not self.agent.all_finite():
            raise UwlocError("non-finite network parameters: not overwriting "
                             f"{self.run_dir / 'last.pt'}")
        checkpoint.save(self.run_dir / "last.pt", "trainer", {
            "config": to_dict(self.config),
            **{name: part.state_dict() for name, part in self._parts().items()},
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "counters": dict(self.counters.__dict__),
            "window": [list(w) for w in self.window],
            "csv_offsets": self.csv.offsets(),
        })

    def _parts(self) -> dict[str, Any]:
        """What a trainer checkpoint holds that saves and restores itself (``state_dict``)."""
        return {"agent": self.agent, "dual": self.dual, "replay": self.replay,
                "selection": self.selection}

    def add_sink(self, sink: MetricsSink) -> None:
        """Another metrics sink, made once the run folder is ready (a recording written into
        it would otherwise count as an earlier run's file)."""
        self.sinks.append(sink)

    def _fresh_directory(self, overwrite: bool) -> None:
        """An empty run directory (created if need be)."""
        d = self.run_dir
        check_run_dir(d, resume=False, overwrite=overwrite)
        if d.is_dir() and any(d.iterdir()):
            for name in RUN_FILES:
                (d / name).unlink(missing_ok=True)
            self._remove_torn_writes()
        d.mkdir(parents=True, exist_ok=True)

    def _remove_torn_writes(self) -> None:
        """Temporary files of this run's atomic writes that a kill left behind."""
        for name in RUN_FILES:
            for tmp in self.run_dir.glob(f".{name}.*.tmp"):
                tmp.unlink(missing_ok=True)

    def _restore(self) -> dict[str, int]:
        path = self.run_dir / "last.pt"
        check_run_dir(self.run_dir, resume=True, overwrite=False)
        data = checkpoint.load(path, kind="trainer")
        self._remove_torn_writes()
        if _fixed_part(_with_defaults(data.get("config"), path)) != _fixed_part(
                to_dict(self.config)):
            raise UwlocError(f"{path}: the checkpoint's config differs from this run's "
                             f"config.json (on --resume only {', '.join(RESUMABLE)} may "
                             f"change)")
        try:
            for name, part in self._parts().items():
                part.load_state_dict(data[name])
            self.rng.bit_generator.state = data["rng"]
            torch.set_rng_state(data["torch_rng"])
            self.counters = Counters(**data["counters"])
            self.window.extend(tuple(w) for w in data["window"])
            offsets = dict(data["csv_offsets"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise UwlocError(f"{path}: checkpoint does not match this run "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
        return offsets

    # ------------------------------------------------------------------ plumbing
    def _budget_spent(self, start: float) -> bool:
        """Env steps, or minutes less the time the closing screening and the final selection
        of the pool as it stands will take; once spent, spent for that budget."""
        tc, c = self.config.train, self.counters
        if c.spent_budget == [tc.steps, tc.minutes]:
            return True
        if tc.steps is not None and c.env_steps >= tc.steps:
            return True
        # at the last screening's pace per episode plus 15 % (its episodes ran a little
        # faster than the selection's, measured)
        episodes = tc.eval_episodes + self.selection.reserve_episodes(
            self.final_choice is not None)
        reserve = 1.15 * c.eval_seconds * episodes
        return tc.minutes is not None and time.perf_counter() - start >= tc.minutes * 60 - reserve

    def _bar(self) -> tqdm:
        """Progress in env steps, or in seconds of a minutes budget."""
        tc = self.config.train
        total = tc.steps if tc.steps is not None else int(tc.minutes * 60)  # type: ignore[operator]
        return progress_bar(total=total, unit="step" if tc.steps is not None else "s",
                            desc=self.config.algo, disable=not self.progress, mininterval=1.0,
                            dynamic_ncols=True)

    def _bar_position(self, start: float) -> int:
        if self.config.train.steps is not None:
            return self.counters.env_steps
        return int(time.perf_counter() - start)

    def _rates(self) -> tuple[float, float, float]:
        """Success, failure and localizations averaged over the window of recent episodes."""
        w = np.asarray(self.window) if self.window else np.zeros((1, 3))
        return float(w[:, 0].mean()), float(w[:, 1].mean()), float(w[:, 2].mean())

    def _postfix(self) -> dict[str, str]:
        success, failure, localizations = self._rates()
        return {"ep": str(self.counters.episodes), "succ": f"{success:.2f}",
                "fail": f"{failure:.2f}", "loc": f"{localizations:.1f}",
                "lam": f"{self.dual.lam:.1f}"}

    @contextmanager
    def _stop_on_signals(self) -> Iterator[None]:
        """First Ctrl-C or SIGTERM: finish the round, save, exit cleanly. A second: stop at
        once. The previous handlers come back afterwards."""

        def handler(signum: int, frame: Any) -> None:
            if self._stop_requested:
                raise KeyboardInterrupt
            self._stop_requested = True
            tqdm.write(f"uwloc train: {signal.Signals(signum).name}: stopping after this "
                       f"round (again to abort)")

        previous = {}
        try:
            for sig in STOP_SIGNALS:
                previous[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread: no handlers
            pass
        try:
            yield
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)


def make_envs(factory: Callable[..., EnvLike], maps: Sequence[str], n: int) -> list[EnvLike]:
    """``n`` envs: ``factory()`` each, or with ``maps`` ``factory(map)`` cycling through them
    (the factory takes a map name then)."""
    if not maps:
        return [factory() for _ in range(n)]
    return [factory(maps[i % len(maps)]) for i in range(n)]


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in (before, after]."""
    return after // every > before // every


def _with_defaults(config: Any, path: Path) -> Any:
    """A checkpoint's config as this version reads it: fields added since take their
    defaults (as ``config.json`` gets them), so a run saved before they existed resumes."""
    if not isinstance(config, dict):
        return config
    return to_dict(run_config_from_dict(config, f"{path}: config"))


def _fixed_part(config: Any) -> Any:
    """A config dict minus the fields a resumed run may change."""
    if not isinstance(config, dict):
        return config
    out = dict(config)
    for dotted in RESUMABLE:
        section, name = dotted.split(".")
        if isinstance(out.get(section), dict):
            out[section] = {k: v for k, v in out[section].items() if k != name}
    return out
