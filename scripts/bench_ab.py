"""Two checkouts' native vector envs in one process, stepped in alternating blocks (A/B).

    python scripts/bench_ab.py BEFORE AFTER [--map chesapeake] [--mix rand|tp] [--blocks 60]
                               [--single] [--phases sim.world:World.move,...]
                               [--env-after KEY=VALUE ...]

On a shared, noisy machine, separate processes of the same code swing 20-40 % between runs
(BENCHMARKS.md, issue 13, eighth round), so before/after speed is measured here in one
process: each checkout's ``uwloc`` package is copied under its own name (imports rewritten),
each gets its own vector env (16 envs, 100 particles by default, seed 0: the same episodes,
asserted after every block), and the two are stepped in blocks of 25 rounds, the order flipped
every block; CPU time is summed per package. ``--single``: one single env per checkout instead,
in blocks of 200 steps (resets included). Prints steps per CPU second of both, their ratio and
the median (and quartiles) of the per-block ratios; ``--phases`` adds wall microseconds per
env step spent in the named functions (``module:function`` or ``module:Class.method``,
relative to the package). The copies live in the temporary folder's ``uwloc_ab``; numba
compiles a changed copy's kernels on its first run (run it twice after a change), cached on
disk as usual after that. ``--env-after KEY=VALUE`` (repeatable) gives the after env config
overrides, to price an option against the default (``. . --env-after propagation=stratified``);
the episodes then differ by design, so they are not compared.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: no threaded BLAS behind numpy

import argparse
import importlib
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from uwloc.commands.common import env_kwargs

ROUNDS = 25  # rounds per block: 400 env steps with 16 envs
SINGLE_STEPS = 200  # steps per block of a single env
NAMES = ("uwloc_before", "uwloc_after")


def copy_package(checkout: Path, name: str, into: Path) -> None:
    """``checkout``'s ``uwloc`` package as ``into/name``, its absolute imports renamed. Each
    copy keeps its source's modification times, so numba's disk cache of an earlier run's
    copy stays valid while the checkout does not change; modules an earlier run's checkout
    had and this one lacks are removed."""
    target = into / name
    shutil.copytree(checkout / "uwloc", target, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__"))
    for path in target.rglob("*.py"):
        source = checkout / "uwloc" / path.relative_to(target)
        if not source.exists():  # left by an earlier run's checkout: not this one's
            path.unlink()
            continue
        text = re.sub(r"\buwloc\.", f"{name}.", path.read_text())  # imports, entry points
        text = re.sub(r"\b(from|import) uwloc\b", rf"\1 {name}", text)
        path.write_text(text)
        stamp = source.stat()
        os.utime(path, ns=(stamp.st_atime_ns, stamp.st_mtime_ns))

def time_phases(packages: list[str], specs: list[str]) -> dict[str, dict[str, float]]:
    """Wrap each named function of each package with a wall-clock accumulator."""
    spent: dict[str, dict[str, float]] = {p: dict.fromkeys(specs, 0.0) for p in packages}
    for package in packages:
        for spec in specs:
            module, _, attr = spec.partition(":")
            owner: Any = importlib.import_module(f"{package}.{module}")
            *path, leaf = attr.split(".")
            for part in path:
                owner = getattr(owner, part)
            fn, acc = getattr(owner, leaf), spent[package]

            def run(*args: Any, _fn: Any = fn, _acc: dict = acc, _spec: str = spec,
                    **kwargs: Any) -> Any:
                tic = time.perf_counter()
                out = _fn(*args, **kwargs)
                _acc[_spec] += time.perf_counter() - tic
                return out

            setattr(owner, leaf, run)
    return spent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--map", default="chesapeake")
    parser.add_argument("--mix", choices=("rand", "tp"), default="rand",
                        help="P(localize) = 0.1 random play, or the tp:0.02 rule")
    parser.add_argument("--blocks", type=int, default=60)
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--single", action="store_true", help="single envs, not vector envs")
    parser.add_argument("--phases", default="", help="comma-separated functions to time")
    parser.add_argument("--env-after", action="append", default=[], metavar="KEY=VALUE",
                        help="env config override of the after env only, repeatable")
    args = parser.parse_args()
    folder = Path(tempfile.gettempdir()) / "uwloc_ab"  # kept: numba's caches of the copies
    for checkout, name in zip((args.before, args.after), NAMES, strict=True):
        copy_package(checkout.resolve(), name, folder)
    sys.path.insert(0, str(folder))
    spent = time_phases(list(NAMES), [s for s in args.phases.split(",") if s])
    run(args, spent)


def run(args: argparse.Namespace, spent: dict[str, dict[str, float]]) -> None:
    n = 1 if args.single else args.envs
    state: dict[str, dict[str, Any]] = {}
    for name in NAMES:
        kwargs = env_kwargs(argparse.Namespace(  # dotted overrides nested, as `uwloc --env`
            map=args.map, particles=args.particles, max_steps=None,
            env=args.env_after if name == NAMES[1] else []))
        if args.single:
            env = importlib.import_module(f"{name}.sim.env").LocalizeEnv(**kwargs)
            obs, _ = env.reset(seed=0)
            state[name] = {"env": env, "obs": obs, "last": 0, "episode": 0}
        else:
            vector_env = importlib.import_module(f"{name}.sim.vector_env")
            venv = vector_env.LocalizeVectorEnv(n, **kwargs)
            obs, _ = venv.reset(seed=0)
            state[name] = {"env": venv, "obs": obs, "last": np.zeros(n, dtype=np.int64)}
        state[name].update(rng=np.random.default_rng(0), times=[])

    def block(s: dict[str, Any]) -> None:
        if args.single:
            return single_block(s)
        tic = time.process_time()
        obs, last, venv, rng = s["obs"], s["last"], s["env"], s["rng"]
        for _ in range(ROUNDS):
            if args.mix == "tp":  # localize when p_hat > 0.02, never twice in a row
                actions = ((obs[:, 0] > 0.02) & (last != 1)).astype(np.int64)
            else:
                actions = (rng.random(n) < 0.1).astype(np.int64)
            obs, _, terminated, truncated, _ = venv.step(actions)
            last = np.where(terminated | truncated, 0, actions)
        s["times"].append(time.process_time() - tic)
        s["obs"], s["last"] = obs, last

    def single_block(s: dict[str, Any]) -> None:
        tic = time.process_time()
        obs, last, env, rng = s["obs"], s["last"], s["env"], s["rng"]
        for _ in range(SINGLE_STEPS):
            if args.mix == "tp":
                action = int(obs[0] > 0.02 and last != 1)
            else:
                action = int(rng.random() < 0.1)
            obs, _, terminated, truncated, _ = env.step(action)
            last = action
            if terminated or truncated:
                s["episode"] += 1
                obs, _ = env.reset(seed=s["episode"])
                last = 0
        s["times"].append(time.process_time() - tic)
        s["obs"], s["last"] = obs, last

    for name in NAMES:  # warm-up: compiles, caches
        block(state[name])
        state[name]["times"].clear()
        spent[name].update(dict.fromkeys(spent[name], 0.0))
    for b in range(args.blocks):
        for name in NAMES if b % 2 == 0 else NAMES[::-1]:
            block(state[name])
        same = np.array_equal(state[NAMES[0]]["obs"], state[NAMES[1]]["obs"])
        if not args.env_after and not same:
            raise SystemExit(f"block {b}: the two checkouts' episodes differ")
    steps = args.blocks * (SINGLE_STEPS if args.single else ROUNDS * n)
    rate = {name: steps / sum(state[name]["times"]) for name in NAMES}
    ratios = sorted(a / b for a, b in zip(*(state[name]["times"] for name in NAMES),
                                          strict=True))
    k = len(ratios)
    kind = "single env" if args.single else f"vector env ({n})"
    print(f"{args.map} {args.mix} {kind}: before {rate[NAMES[0]]:,.0f} -> after "
          f"{rate[NAMES[1]]:,.0f} steps/CPU s, ratio {rate[NAMES[1]] / rate[NAMES[0]]:.3f}, "
          f"block median "
          f"{ratios[k // 2]:.3f} [{ratios[k // 4]:.3f}-{ratios[3 * k // 4]:.3f}] "
          f"({time.strftime('%H:%M:%S', time.gmtime())} UTC, load {os.getloadavg()[0]:.2f})")
    for spec in spent[NAMES[0]]:
        before, after = (1e6 * spent[name][spec] / steps for name in NAMES)
        print(f"    {spec}: before {before:.1f} -> after {after:.1f} us per env step")


if __name__ == "__main__":
    main()
