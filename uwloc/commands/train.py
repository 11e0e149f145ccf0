"""``uwloc train``: train RiskRL or BaseRL headless, resumable, into a run directory."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uwloc.atomic import atomic_write_text
from uwloc.commands.common import add_env_args, check_at_least, check_writable, env_kwargs
from uwloc.config import apply_overrides, parse_override, to_dict
from uwloc.errors import UwlocError

if TYPE_CHECKING:
    from uwloc.planners.calibrated_score import CalibratedChoice

# what a fresh run gets for the arguments not given; on --resume, only what is given counts
FRESH = {"algo": "riskrl", "risk": 0.4, "seed": 0, "map": "train", "particles": 100}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train a RiskRL or BaseRL policy",
        description="Train a recurrent discrete SAC policy (RiskRL: P(failure) <= --risk by a "
        "Lagrange multiplier; BaseRL: -256 on failure). Writes config.json, episodes.csv, "
        "updates.csv, evals.csv, last.pt, best.pt and final.pt into --out. Ctrl-C or SIGTERM "
        "saves and stops; --resume continues.")
    p.add_argument("--algo", choices=("riskrl", "baserl"), default=None,
                   help="default riskrl")
    add_env_args(p)
    p.add_argument("--preset", choices=("budget", "priced", "paper"), default=None,
                   help="a fresh run's starting config (docs/rl.md): budget (the default: one "
                   "RiskRL policy for any c_hat, bounded budget-aware inputs, trained on "
                   "train and gen:0-63, selected on gen:1000-1015); priced (the same, each "
                   "episode at a fixed price of failure instead of a budget, for "
                   "calibrate=map, its final choice by calibrated score: about 12 minutes "
                   "more, calibrated.csv); paper (the paper's inputs p_hat, d_hat, previous "
                   "action; map train; one c_hat)")
    p.add_argument("--risk", type=float, default=None,
                   help="allowed failure probability c_hat (default 0.4)")
    p.add_argument("--seed", type=int, default=None, help="default 0")
    p.add_argument("--out", required=True, help="run directory, e.g. runs/riskrl_train")
    p.add_argument("--steps", type=int, default=None, help="budget in environment steps")
    p.add_argument("--minutes", type=float, default=None,
                   help="budget in wall-clock minutes (default 20 when --steps is not given)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out; arguments given must agree with its "
                   "config, only the budget and the final selection (--set "
                   "selection.margin=...) may change")
    p.add_argument("--overwrite", action="store_true",
                   help="discard the run in --out and start again")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, repeatable, e.g. --set sac.lr=3e-4 "
                   "--set constraint.margin=0.05 (fields: docs/rl.md)")
    p.add_argument("--rerun", default=None, metavar="PATH",
                   help="also record training metrics to a Rerun .rrd file")
    p.add_argument("--export", default=None, metavar="DIR",
                   help="copy the best policy and its config to DIR (a shipped policy)")
    p.add_argument("--population", type=int, default=1, metavar="N",
                   help="train N runs with seeds SEED..SEED+N-1 in parallel processes (one "
                   "core each) under OUT/seedK, then keep the one whose selected policy scored "
                   "best on the pooled held-out episodes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    # None: not given (a fresh run takes FRESH, a resumed one keeps its own)
    p.set_defaults(func=run, map=None, particles=None)


def build_config(args: argparse.Namespace) -> Any:
    from uwloc.rl.config import DEFAULT_PRESET, preset, preset_overrides, run_config_from_dict

    budget = _budget(args)
    overrides = dict(parse_override(o) for o in args.set)
    if args.resume:
        if args.preset is not None:
            raise UwlocError("--preset starts a run; a resumed run keeps its own config")
        path = Path(args.out) / "config.json"
        if not path.is_file():
            raise UwlocError(f"--resume: {path} does not exist")
        try:
            config = run_config_from_dict(json.loads(path.read_text()), str(path))
        except json.JSONDecodeError as exc:
            raise UwlocError(f"{path}: not valid JSON ({exc})") from None
        _refuse_disagreements(args, config, overrides)
        return apply_overrides(config, {**overrides, **budget}) if overrides or budget \
            else config
    for name, value in FRESH.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    name = args.preset or DEFAULT_PRESET
    if name == "paper" and args.map not in ("train", None):
        raise UwlocError(f"--preset paper trains on map train only, not --map {args.map!r}")
    base = preset(args.algo)
    env = {**base.env, **env_kwargs(args)}
    fresh: dict[str, Any] = {"env": env, "train.seed": args.seed,
                             **preset_overrides(name, args.algo), **budget}
    if name != "paper":  # the paper's protocol had no mask
        fresh["sac.mask_repeat_localize"] = exact_fixes(env)
    if args.algo == "riskrl":
        fresh["constraint.c_hat"] = args.risk
    return apply_overrides(base, {**fresh, **overrides})  # refuses the test maps


def exact_fixes(env: dict[str, Any]) -> bool:
    """Whether a fix gives the exact position, in the world and in the filter's model (a
    second fix in a row then changes nothing): the env's ``world_fix`` and ``filter_fix``
    kinds, exact by default."""
    def kind(value: Any) -> str:
        if value is None:
            return "exact"
        return str(value.get("kind", "exact") if isinstance(value, dict) else value)

    return kind(env.get("world_fix")) == "exact" and kind(env.get("filter_fix")) == "exact"


def _refuse_disagreements(args: argparse.Namespace, config: Any,
                          overrides: dict[str, Any]) -> None:
    """On --resume, every argument given must say what the run's config says."""
    from uwloc.rl.config import RESUMABLE

    given: list[tuple[str, Any, Any]] = [
        ("--algo", args.algo, config.algo), ("--seed", args.seed, config.train.seed),
        ("--risk", args.risk, config.constraint.c_hat if config.constraint.enabled else None)]
    env = {"--map": ("map", args.map), "--particles": ("n_particles", args.particles),
           "--max-steps": ("max_steps", args.max_steps)}
    env.update({f"--env {key}": (key, value)
                for key, value in (parse_override(o) for o in args.env)})
    given += [(flag, value, _lookup(config.env, key)) for flag, (key, value) in env.items()]
    saved = to_dict(config)
    given += [(f"--set {key}", _lookup(to_dict(apply_overrides(config, {key: value})), key),
               _lookup(saved, key)) for key, value in overrides.items() if key not in RESUMABLE]
    bad = [f"{flag} {value!r} (the run has {have!r})" for flag, value, have in given
           if value is not None and value != have]
    if bad:
        raise UwlocError(f"--resume: {args.out} was started with other arguments: "
                         f"{'; '.join(bad)}. Resume without them, or start a new run "
                         f"(only {', '.join(RESUMABLE)} may change)")


def _lookup(tree: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return None
        tree = tree[part]
    return tree


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    if args.steps is None and args.minutes is None:
        return {}
    return {"train.steps": args.steps, "train.minutes": args.minutes}


def run(args: argparse.Namespace) -> int:
    check_writable(args.out, folder=True)
    check_at_least(args.population, 1, "--population")
    if args.resume and args.overwrite:
        raise UwlocError("--resume continues the run in --out, --overwrite discards it: "
                         "pass one")
    if args.population > 1:
        return run_population(args)
    from uwloc.rl.population import export_policy
    from uwloc.rl.trainer import Trainer, check_run_dir
    from uwloc.sim.env import LocalizeEnv
    from uwloc.sim.vector_env import LocalizeVectorEnv

    config = build_config(args)  # (on --resume, arguments that disagree with the run fail)
    check_run_dir(Path(args.out), args.resume, args.overwrite)  # before the envs are built
    if args.rerun:
        check_writable(args.rerun, "--rerun")
    env_config = dict(config.env)
    for name in {env_config.get("map", "train"), *config.train.maps, *config.selection.maps}:
        LocalizeEnv(**{**env_config, "map": name})  # fail fast on a bad map or env override

    def factory(map_name: str | None = None) -> LocalizeEnv:
        return LocalizeEnv(**{**env_config, **({"map": map_name} if map_name else {})})

    final = None
    if config.constraint.prices is not None and config.selection.calibrated_maps:
        from uwloc.planners.calibrated_score import CalibratedChoice

        final = CalibratedChoice(config, Path(args.out))
    trainer = Trainer(config, factory, Path(args.out), resume=args.resume,
                      overwrite=args.overwrite, progress=not args.quiet,
                      batch=LocalizeVectorEnv.of, final_choice=final)
    if args.rerun:  # once the run folder is ready: the recording may go into it
        from uwloc.record.training import TrainingRecorder

        trainer.add_sink(TrainingRecorder(args.rerun))
    result = trainer.train()
    b, c = result.best, result.counters
    print(f"{config.algo}: {c.episodes} episodes, {c.env_steps} env steps, {c.updates} updates "
          f"in {c.wall_time / 60:.1f} min; lambda {trainer.dual.lam:.2f}")
    if b is not None:
        print(f"best (eval {b.eval}, {b.env_steps} steps, threshold {b.threshold:g}): failure "
              f"{b.failure_rate:.3f}, timeouts {b.timeout_rate:.3f}, localizations "
              f"{b.localizations:.2f} on {b.episodes} held-out episodes, feasible "
              f"{result.feasible} -> {Path(args.out) / 'best.pt'}")
    if result.interrupted:
        print(f"interrupted: saved {Path(args.out) / 'last.pt'}; continue with --resume")
        return 130
    if b is not None and final is not None:
        record_calibrated(Path(args.out), final)
    if args.export:
        print(f"exported {export_policy(Path(args.out), Path(args.export))}")
    return 0


def record_calibrated(out: Path, final: CalibratedChoice) -> None:
    """``calibrated.json``: the calibrated score of a priced run's choice (what a population
    ranks its members by), from its final choice, or scored again where this session made
    none (a finished run resumed) and the record is missing or of another policy."""
    from uwloc.planners.calibrated_score import calibrated_score
    from uwloc.rl.population import CALIBRATED, calibrated_record, member_calibrated

    best = out / "best.pt"
    score = final.chosen_score
    if score is None and member_calibrated(out) is not None:
        return
    if score is None:
        score = calibrated_score(best, final.maps, final.env,
                                 tasks=final.config.selection.calibrated_tasks)
    atomic_write_text(out / CALIBRATED, json.dumps(
        calibrated_record(best, score.summary()), indent=2) + "\n")
    print(f"calibrated use: {score.unreached} of {len(score.cells)} map x budget cells out of "
          f"reach, {score.ratio:.3f}x the threshold's localizations where reached -> "
          f"{out / CALIBRATED}")


def member_argv(args: argparse.Namespace, seed: int, out: Path) -> list[str]:
    """A member's ``uwloc train`` arguments: those given to the parent, with its own seed and
    directory (population, export and recording stay with the parent)."""
    argv = ["--seed", str(seed), "--out", str(out), "--quiet"]
    for flag, value in (("--algo", args.algo), ("--preset", args.preset),
                        ("--risk", args.risk), ("--map", args.map),
                        ("--particles", args.particles), ("--max-steps", args.max_steps),
                        ("--steps", args.steps), ("--minutes", args.minutes)):
        if value is not None:
            argv += [flag, str(value)]
    for flag, values in (("--env", args.env), ("--set", args.set)):
        for v in values:
            argv += [flag, v]
    return [*argv, "--resume"] if args.resume else argv


def run_population(args: argparse.Namespace) -> int:
    """Members in parallel processes, then the best selected policy among them."""
    from uwloc.rl.population import export_policy, train_population

    if args.rerun:
        raise UwlocError("--rerun records one run; record a member with --population 1")
    if args.overwrite:
        raise UwlocError("--overwrite starts one run again; remove a population's folder "
                         "yourself")
    out = Path(args.out)
    first = args.seed if args.seed is not None else FRESH["seed"]
    seeds = None if args.resume else [first + k for k in range(args.population)]
    chosen, codes = train_population(out, seeds, lambda s, d: [
        sys.executable, "-m", "uwloc.cli", "train", *member_argv(args, s, d)])
    m = chosen.choice
    if chosen.calibrated is not None:
        print(f"chosen member seed {chosen.seed} by calibrated score: "
              f"{chosen.calibrated['unreached']} of {chosen.calibrated['cells']} cells out of "
              f"reach, {chosen.calibrated['ratio']:.3f}x the threshold's localizations "
              f"-> {out / 'best.pt'}")
    else:
        print(f"chosen member seed {chosen.seed}: failure {m.failure_rate:.3f}, timeouts "
              f"{m.timeout_rate:.3f}, localizations {m.localizations:.2f} on {m.episodes} "
              f"held-out episodes -> {out / 'best.pt'}")
    if chosen.calibrated is None and chosen_priced(chosen.run_dir):
        print("note: with constraint.prices the members' own selection does not predict how "
              "they do calibrated (in two groups of four priced runs it put last the one that "
              "validated best, BENCHMARKS.md), and not every member has a calibrated score "
              f"(selection.calibrated_maps 0, or interrupted); compare the members in "
              f"{out}/seed* with scripts/rank_priced.py before shipping one", file=sys.stderr)
    if args.export:
        print(f"exported {export_policy(out, Path(args.export))}")
    return 130 if 130 in codes else 0


def chosen_priced(run_dir: Path) -> bool:
    """Was the run in ``run_dir`` trained at fixed prices (``--preset priced``)?"""
    from uwloc.rl.checkpoint import load_policy

    _, config, _ = load_policy(run_dir / "best.pt")
    return config.constraint.prices is not None
