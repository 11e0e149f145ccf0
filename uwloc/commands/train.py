"""``uwloc train``: train RiskRL or BaseRL headless, resumable, into a run directory."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from uwloc.commands.common import add_env_args, check_writable, env_kwargs
from uwloc.config import apply_overrides, parse_override
from uwloc.errors import UwlocError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train a RiskRL or BaseRL policy",
        description="Train a recurrent discrete SAC policy (RiskRL: P(failure) <= --risk by a "
        "Lagrange multiplier; BaseRL: -256 on failure). Writes config.json, episodes.csv, "
        "updates.csv, evals.csv, last.pt, best.pt and final.pt into --out. Ctrl-C saves and "
        "stops; --resume continues.")
    p.add_argument("--algo", choices=("riskrl", "baserl"), default="riskrl")
    add_env_args(p)
    p.add_argument("--risk", type=float, default=0.4, help="allowed failure probability c_hat")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="run directory, e.g. runs/riskrl_train")
    p.add_argument("--steps", type=int, default=None, help="budget in environment steps")
    p.add_argument("--minutes", type=float, default=None,
                   help="budget in wall-clock minutes (default 20 when --steps is not given)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out (only the budget and the final selection, "
                   "--set train.final_margin=..., may change)")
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
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace) -> Any:
    from uwloc.rl.config import RESUMABLE, preset, run_config_from_dict

    out = Path(args.out)
    budget = _budget(args)
    if args.resume:
        path = out / "config.json"
        if not path.is_file():
            raise UwlocError(f"--resume: {path} does not exist")
        bad = [o for o in args.set if parse_override(o)[0] not in RESUMABLE]
        if bad:
            raise UwlocError(f"--resume keeps the run's config; only {', '.join(RESUMABLE)} "
                             f"may change, not {', '.join(bad)}")
        try:
            config = run_config_from_dict(json.loads(path.read_text()), str(path))
        except json.JSONDecodeError as exc:
            raise UwlocError(f"{path}: not valid JSON ({exc})") from None
        overrides = dict(parse_override(o) for o in args.set)
        return apply_overrides(config, {**overrides, **budget}) if overrides or budget \
            else config
    base = preset(args.algo)
    env = {**base.env, **env_kwargs(args)}
    overrides: dict[str, Any] = {"env": env, "train.seed": args.seed, **budget}
    if args.algo == "riskrl":
        overrides["constraint.c_hat"] = args.risk
    for text in args.set:
        key, value = parse_override(text)
        overrides[key] = value
    return apply_overrides(base, overrides)


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    if args.steps is None and args.minutes is None:
        return {}
    return {"train.steps": args.steps, "train.minutes": args.minutes}


def _sinks(args: argparse.Namespace) -> list[Any]:
    if not args.rerun:
        return []
    try:
        from uwloc.record.training import TrainingRecorder
    except ImportError as exc:
        raise UwlocError(f"--rerun: training recordings are not available ({exc})") from None
    return [TrainingRecorder(args.rerun)]


def export_policy(run_dir: Path, dest: Path) -> Path:
    """Copy ``best.pt`` (as ``policy.pt``), ``config.json``, ``evals.csv`` (the training
    curve), ``selection.csv`` and the selected evaluation to ``dest``: what
    ``make_planner("riskrl")`` loads."""
    best = run_dir / "best.pt"
    if not best.is_file():
        raise UwlocError(f"{best}: no best policy to export")
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(best, dest / "policy.pt")
    for name in ("config.json", "evals.csv", "selection.csv", "population.csv"):
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, dest / name)
        elif (dest / name).is_file():
            (dest / name).unlink()  # left from an earlier export
    from uwloc.rl.checkpoint import load_policy

    _, _, meta = load_policy(dest / "policy.pt")
    (dest / "selection.json").write_text(json.dumps(meta, indent=2) + "\n")
    return dest / "policy.pt"


def run(args: argparse.Namespace) -> int:
    check_writable(args.out, folder=True)
    if args.population < 1:
        raise UwlocError(f"--population must be at least 1, got {args.population}")
    if args.population > 1:
        return run_population(args)
    from uwloc.rl.trainer import Trainer
    from uwloc.sim.env import LocalizeEnv

    config = build_config(args)
    env_config = dict(config.env)
    LocalizeEnv(**env_config)  # fail fast on a bad map or env override

    def factory() -> LocalizeEnv:
        return LocalizeEnv(**env_config)

    trainer = Trainer(config, factory, Path(args.out), sinks=_sinks(args), resume=args.resume,
                      progress=not args.quiet)
    result = trainer.train()
    b, c = result.best, result.counters
    print(f"{config.algo}: {c.episodes} episodes, {c.env_steps} env steps, {c.updates} updates "
          f"in {c.wall_time / 60:.1f} min; lambda {trainer.dual.lam:.2f}")
    if b.eval >= 0:
        print(f"best (eval {b.eval}, {b.env_steps} steps): failure {b.failure_rate:.3f}, "
              f"localizations {b.localizations:.2f}, feasible {b.feasible} -> "
              f"{Path(args.out) / 'best.pt'}")
    if args.export:
        print(f"exported {export_policy(Path(args.out), Path(args.export))}")
    if result.interrupted:
        print(f"interrupted: saved {Path(args.out) / 'last.pt'}; continue with --resume")
        return 130
    return 0


def member_argv(args: argparse.Namespace, seed: int, out: Path) -> list[str]:
    """A member's ``uwloc train`` arguments: the parent's, with its own seed and directory."""
    argv = ["--algo", args.algo, "--risk", str(args.risk), "--seed", str(seed),
            "--out", str(out), "--quiet"]
    if args.map is not None:
        argv += ["--map", args.map]
    if args.particles is not None:
        argv += ["--particles", str(args.particles)]
    if args.max_steps is not None:
        argv += ["--max-steps", str(args.max_steps)]
    for flag, value in (("--steps", args.steps), ("--minutes", args.minutes)):
        if value is not None:
            argv += [flag, str(value)]
    for flag, values in (("--env", args.env), ("--set", args.set)):
        for v in values:
            argv += [flag, v]
    return [*argv, "--resume"] if args.resume else argv


def run_population(args: argparse.Namespace) -> int:
    """Members in parallel processes, then the best selected policy among them."""
    import subprocess
    import sys

    from uwloc.rl.checkpoint import load_policy
    from uwloc.rl.selection import Candidate, choose

    if args.rerun:
        raise UwlocError("--rerun records one run; record a member with --population 1")
    out = Path(args.out)
    if args.resume:
        seeds = sorted(int(d.name[4:]) for d in out.glob("seed*") if d.is_dir())
        if not seeds:
            raise UwlocError(f"--resume: no members (seed*/) in {out}")
    else:
        if out.exists() and any(out.iterdir()):
            raise UwlocError(f"{out} is not empty; choose another --out or pass --resume")
        seeds = [args.seed + k for k in range(args.population)]
    dirs = [out / f"seed{s}" for s in seeds]
    print(f"training {len(dirs)} members in parallel: {', '.join(map(str, dirs))} "
          f"(progress in each member's episodes.csv)")
    procs = [subprocess.Popen([sys.executable, "-m", "uwloc.cli", "train",
                               *member_argv(args, s, d)])
             for s, d in zip(seeds, dirs, strict=True)]
    codes = []
    for proc in procs:
        while True:
            try:
                codes.append(proc.wait())
                break
            except KeyboardInterrupt:  # members got the same Ctrl-C: let them save
                continue
    if any(c not in (0, 130) for c in codes):
        raise UwlocError(f"a member failed (exit codes {codes}); see its directory in {out}")
    members = []
    for d in dirs:
        _, config, meta = load_policy(d / "best.pt")
        e = meta["eval"]
        members.append(Candidate(int(d.name[4:]), int(meta["env_steps"]),
                                 float(meta["wall_time"]), int(e["episodes"]),
                                 round(float(e["failure_rate"]) * int(e["episodes"])),
                                 float(e["localizations"]), {}))
    threshold = (config.constraint.c_hat - config.train.final_margin
                 if config.constraint.enabled else 1.0)
    chosen = choose(members, threshold) if config.constraint.enabled else max(
        members, key=lambda m: -m.localizations - 256.0 * m.failure_rate)
    best = out / f"seed{chosen.eval}"
    for name in ("best.pt", "config.json", "evals.csv", "selection.csv"):
        if (best / name).is_file():
            shutil.copyfile(best / name, out / name)
    rows = ["seed,episodes,failure_rate,localizations,chosen"] + [
        f"{m.eval},{m.episodes},{m.failure_rate:.4f},{m.localizations:.4f},{m is chosen}"
        for m in members]
    (out / "population.csv").write_text("\n".join(rows) + "\n")
    print(f"chosen member seed {chosen.eval}: failure {chosen.failure_rate:.3f}, "
          f"localizations {chosen.localizations:.2f} on {chosen.episodes} held-out episodes "
          f"-> {out / 'best.pt'}")
    if args.export:
        print(f"exported {export_policy(out, Path(args.export))}")
    return 130 if 130 in codes else 0
