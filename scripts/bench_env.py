"""Env steps per second on one core under realistic action mixes, resets included.

    python scripts/bench_env.py [--steps 20000] [--profile] [--vector-envs 16] [--vector-only]
                                [--world-cuts] [--phases] [--scaling] [--particles 100 ...]

Through ``gym.make`` (the wrappers users get), for train and chesapeake with 100 and 10,000
particles, under three action mixes: random play with P(localize) = 0.1 (a trained planner
mostly moves), the ``tp:0.02`` threshold planner's own actions, and the old 50/50 random mix.
Rates are per second of the process's CPU time (``time.process_time``; the machine this was
written on is shared, so wall time counts other users' work). Then the native vector env: 16
envs in one process at P(localize) = 0.1 and under the ``tp:0.02`` rule (``--vector-only``:
that table alone). ``--profile`` prints cProfile's Python calls per step and top functions for
the P(localize) = 0.1 mix on chesapeake, 100 particles, for the single env and then for the
vector env. ``--world-cuts``: what the world's collision shortcuts save, in one process (the
vector env at P(localize) = 0.1, 100 particles, blocks of steps alternating between the world
as it is, without the out-of-reach skip, and without any shortcut: ``mj_kinematics`` over
every geom and the 24-probe sweep for every move), as CPU microseconds per world move.
``--phases``: where a vector env step goes (16 envs, 100 particles, P(localize) = 0.1), wall
microseconds per env step of each phase of ``LocalizeVectorEnv._step_batched``, timing
wrappers' own cost included (best of three runs). ``--compiled``: the part of a vector env
step spent in compiled code (every numba kernel called from Python, MuJoCo's collision and
kinematics passes), against the whole: what a rewrite of the per-env Python as
arrays across envs would keep, its floor. ``--mixed-maps``: 8 envs each on its own map
(``train``, ``gen:1-7``: training's slots) against 8 on one map, through the explicit
interface training's collection uses. ``--scaling``: CPU microseconds per vector step at 1 to
64 envs (P(localize) = 0.1, 100 particles, best of three runs each) and the line through them
(Theil-Sen: the median of the pairwise slopes, so one disturbed reading does not tilt it): what
a step costs once per batch, whatever the number of envs, and what each env adds.
Targets (issue 13): >= 6,000 steps/s (100 particles), >= 1,500 (10,000), >= 25,000 (16 envs).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: no threaded BLAS behind numpy

import argparse
import cProfile
import pstats
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import uwloc
from uwloc.planners.base import make_planner

Chooser = Callable[[np.ndarray, dict], int]


def random_mix(p_localize: float, seed: int) -> Callable[[gym.Env], Chooser]:
    def make(env: gym.Env) -> Chooser:
        rng = np.random.default_rng(seed)
        return lambda obs, info: int(rng.random() < p_localize)
    return make


def planner_mix(spec: str) -> Callable[[gym.Env], Chooser]:
    def make(env: gym.Env) -> Chooser:
        planner = make_planner(spec, env=env.unwrapped)
        planner.reset(0)
        return lambda obs, info: int(planner.act(obs, info))
    return make


MIXES = {"P(loc)=0.1": random_mix(0.1, 0), "tp:0.02": planner_mix("tp:0.02"),
         "50/50": random_mix(0.5, 0)}


def steps_per_second(env: gym.Env, choose: Chooser, steps: int, seed: int = 0,
                     clock: Callable[[], float] = time.process_time) -> float:
    """Steps per second of this process's CPU time (the machine is shared: wall time counts
    other users' work), resets included; the action choice (a comparison) is inside the loop."""
    tic = clock()
    obs, info = env.reset(seed=seed)
    episode = 0
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(choose(obs, info))
        if terminated or truncated:
            episode += 1
            obs, info = env.reset(seed=seed + episode)
    return steps / (clock() - tic)


def threshold_rule(obs: np.ndarray, last: np.ndarray) -> np.ndarray:
    """The ``tp:0.02`` planner's rule for every env at once: localize when p_hat > 0.02,
    never twice in a row."""
    return ((obs[:, 0] > 0.02) & (last != 1)).astype(np.int64)


def vector_steps_per_second(name: str, n_particles: int, num_envs: int, steps: int,
                            mix: str) -> float:
    """Total steps per CPU second of the native vector env (autoresets included) under
    P(localize) = 0.1 or the ``tp:0.02`` rule."""
    vec = gym.make_vec(uwloc.ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       map=name, n_particles=n_particles)
    rng = np.random.default_rng(0)
    rounds = max(1, steps // num_envs)
    tic = time.process_time()
    obs, _ = vec.reset(seed=0)
    last = np.zeros(num_envs, dtype=np.int64)
    for _ in range(rounds):
        if mix == "tp:0.02":
            actions = threshold_rule(obs, last)
        else:
            actions = (rng.random(num_envs) < 0.1).astype(np.int64)
        obs, _, terminated, truncated, _ = vec.step(actions)
        last = np.where(terminated | truncated, 0, actions)  # a new episode starts afresh
    rate = rounds * num_envs / (time.process_time() - tic)
    vec.close()
    return rate


def world_cuts(name: str, num_envs: int, steps: int) -> dict[str, tuple[float, float]]:
    """Per setting: CPU us per world move (the vector env's ``move_worlds``, its time over
    the moves it made) and the vector env's steps per CPU second, the settings interleaved
    in blocks of 50 steps (the machine's load hits all alike)."""
    import uwloc.sim.vector_env as vector_env

    vec = gym.make_vec(uwloc.ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       map=name, n_particles=100)
    worlds = [env.world for env in vec.unwrapped.envs]
    shortcuts = [(w.reach, list(w._sweep_for)) for w in worlds]
    longest = worlds[0].scene.sweeps[-1][1]

    def setting(label: str) -> None:
        for w, (reach, sweep_for) in zip(worlds, shortcuts, strict=True):
            w.reach = None if label != "as is" else reach
            w._kinematics.exact = label != "no shortcut"  # False: mj_kinematics
            w._sweep_for = sweep_for if label != "no shortcut" else [longest] * len(sweep_for)

    labels = ("as is", "no reach skip", "no shortcut")
    move_time = dict.fromkeys(labels, 0.0)
    moves = dict.fromkeys(labels, 0)
    step_time = dict.fromkeys(labels, 0.0)
    current = [labels[0]]
    move = vector_env.move_worlds

    def timed(worlds, commands):  # type: ignore[no-untyped-def]
        tic = time.process_time()
        out = move(worlds, commands)
        move_time[current[0]] += time.process_time() - tic
        moves[current[0]] += len(worlds)
        return out

    vector_env.move_worlds = timed
    try:
        rng = np.random.default_rng(0)
        vec.reset(seed=0)
        per_setting = max(1, steps // (3 * 50 * num_envs))  # blocks of each setting
        for block in range(3 * per_setting):
            current[0] = labels[block % 3]
            setting(current[0])
            tic = time.process_time()
            for _ in range(50):
                vec.step((rng.random(num_envs) < 0.1).astype(np.int64))
            step_time[current[0]] += time.process_time() - tic
    finally:
        vector_env.move_worlds = move
        vec.close()
    return {k: (1e6 * move_time[k] / max(moves[k], 1), per_setting * 50 * num_envs / step_time[k])
            for k in labels}


Label = str | Callable[[tuple], str]  # a phase's label, or one read from its call's arguments


def timed_runs(name: str, num_envs: int, steps: int, patches: list[tuple[object, str, Label]],
               calls: dict[str, int] | None = None) -> tuple[float, dict[str, float]]:
    """Wall us per env step of the whole vector env step and of each patched function
    (``(owner, attribute, label)``, the label a string or a function of the call's arguments;
    one wrapper per function object, so a function bound under two names counts once a call),
    best of three runs; the originals are restored. ``calls``: filled with each label's calls
    in the best run."""
    spent: dict[str, float] = {}
    counted: dict[str, int] = {}
    wrappers: dict[int, Callable] = {}

    def wrap(label: Label, fn: Callable) -> Callable:
        if id(fn) not in wrappers:
            def run(*args, **kwargs):  # type: ignore[no-untyped-def]
                tic = time.perf_counter()
                out = fn(*args, **kwargs)
                key = label if isinstance(label, str) else label(args)
                spent[key] = spent.get(key, 0.0) + time.perf_counter() - tic
                counted[key] = counted.get(key, 0) + 1
                return out
            wrappers[id(fn)] = run
        return wrappers[id(fn)]

    originals = [(owner, attr, getattr(owner, attr)) for owner, attr, _ in patches]
    for (owner, attr, fn), (_, _, label) in zip(originals, patches, strict=True):
        setattr(owner, attr, wrap(label, fn))
    try:
        best: tuple[float, dict[str, float]] | None = None
        for _ in range(3):
            spent.clear()
            counted.clear()
            tic = time.perf_counter()
            vector_steps_per_second(name, 100, num_envs, steps, "P(loc)=0.1")
            total = time.perf_counter() - tic
            if best is None or total < best[0]:
                best = (total, dict(spent))
                if calls is not None:
                    calls.clear()
                    calls.update(counted)
    finally:
        for owner, attr, fn in originals:
            setattr(owner, attr, fn)
    assert best is not None
    per_step = 1e6 / (max(1, steps // num_envs) * num_envs)
    return best[0] * per_step, {k: v * per_step for k, v in best[1].items()}


def phases(name: str, num_envs: int, steps: int,
           calls: dict[str, int] | None = None) -> tuple[float, dict[str, float]]:
    """Wall us per env step of the whole step and of each timed phase (best of three runs):
    the batched phases once per step (the worlds' moves among them), the per-env ones
    (resets, route searches, moves near rocks, the new routes' floors, a MOVE's and a
    LOCALIZE's ``_begin_step`` apart) once per call; ``calls``: each phase's calls."""
    import uwloc.sim.env as env_module
    import uwloc.sim.navigation as navigation
    import uwloc.sim.vector_env as vector_env
    import uwloc.sim.world as world_module

    env_class = env_module.LocalizeEnv
    timed = [(vector_env, "observe_next"), (vector_env, "advance_beliefs"),
             (vector_env, "light_info_columns"), (env_class, "_begin_reset"),
             (navigation.RoutePlanner, "route_to"), (vector_env, "move_worlds"),
             (world_module.World, "_move_near_rocks"), (env_module, "route_fix_risk"),
             (env_module, "assess"), (env_class, "_plan_next"), (env_class, "_observed"),
             (env_class, "_begin_step"), (env_class, "_settle")]
    # (part of the resets: the routes, searched on a cache miss; ``route_to`` is timed, since
    # the cache holds a bound ``_search`` that a patch of the class would not reach. Part of
    # observe_next: the filter's assess, the next commands, and d_hat with a new route's
    # floor. Part of the worlds' moves: those near rocks. Per env: _begin_step, with a
    # LOCALIZE's surfacing, fix and replan, and _settle.)
    patches: list[tuple[object, str, Label]] = [
        (owner, attr, f"{owner.__name__}.{attr}" if isinstance(owner, type) else attr)
        for owner, attr in timed]
    begin = "LocalizeEnv._begin_step"
    patches = [(o, a, (lambda args: f"{begin}, {'MOVE' if args[1] == 0 else 'LOCALIZE'}")
                if label == begin else label) for o, a, label in patches]
    vector_steps_per_second(name, 100, num_envs, 1000, "P(loc)=0.1")  # warm caches
    total, parts = timed_runs(name, num_envs, steps, patches, calls)
    labels = [label for _, _, label in patches if isinstance(label, str)]
    labels += [f"{begin}, MOVE", f"{begin}, LOCALIZE"]
    return total, {label: parts.get(label, 0.0) for label in labels}


def compiled_share(name: str, num_envs: int, steps: int) -> tuple[float, float, dict[str, float]]:
    """Wall us per env step of the whole vector env step, of the compiled calls in it, and
    per compiled function (best of three runs). Every numba dispatcher that a ``uwloc``
    module calls from Python is wrapped after a warm-up run has compiled them all (compiled
    callers keep their compiled callees), and so are ``mujoco.mj_collision`` and
    ``mj_kinematics``: the wrappers' own cost (well under a microsecond a call) is
    counted as compiled time, so the Python share is if anything under-stated."""
    import sys

    import mujoco
    from numba.core.registry import CPUDispatcher

    vector_steps_per_second(name, 100, num_envs, 1000, "P(loc)=0.1")  # compile, warm caches
    patches: list[tuple[object, str, str]] = [
        (module, attr, attr) for n, module in list(sys.modules.items()) if n.startswith("uwloc.")
        for attr, value in list(vars(module).items()) if isinstance(value, CPUDispatcher)]
    patches += [(mujoco, fn, fn) for fn in ("mj_collision", "mj_kinematics")]
    total, parts = timed_runs(name, num_envs, steps, patches)
    parts = dict(sorted(parts.items(), key=lambda kv: -kv[1]))
    return total, sum(parts.values()), parts


def profile(steps: int, num_envs: int) -> None:
    env = gym.make(uwloc.ENV_ID, map="chesapeake", n_particles=100)
    choose = MIXES["P(loc)=0.1"](env)
    steps_per_second(env, choose, 500)
    _print_profile("single env", lambda: steps_per_second(env, choose, steps), steps)
    if num_envs:
        _print_profile(f"vector env, {num_envs} envs",
                       lambda: vector_steps_per_second("chesapeake", 100, num_envs, steps,
                                                       "P(loc)=0.1"), steps)


def _print_profile(label: str, run: Callable[[], float], steps: int) -> None:
    prof = cProfile.Profile()
    prof.enable()
    run()
    prof.disable()
    stats = pstats.Stats(prof)
    print(f"\ncProfile, {label}: {stats.total_calls / steps:.0f} Python calls per env step")
    stats.sort_stats("tottime").print_stats(15)


SCALING_ENVS = (1, 2, 4, 8, 16, 32, 64)


def scaling(name: str, steps: int) -> tuple[dict[int, float], float, float]:
    """CPU us per vector step at each of :data:`SCALING_ENVS` envs (best of three runs of about
    ``steps`` env steps, at least 200 vector steps), and the line ``fixed + per_env * n``
    through them (Theil-Sen): (the readings, fixed, per_env)."""
    from scipy.stats import theilslopes

    vector_steps_per_second(name, 100, 4, 400, "P(loc)=0.1")  # compile, warm caches
    readings = {}
    for n in SCALING_ENVS:
        env_steps = max(steps, 200 * n)
        rate = max(vector_steps_per_second(name, 100, n, env_steps, "P(loc)=0.1")
                   for _ in range(3))
        readings[n] = 1e6 * n / rate
    per_env, fixed, _, _ = theilslopes(list(readings.values()), list(readings))
    return readings, float(fixed), float(per_env)


MIXED_MAPS = ["train", *[f"gen:{i}" for i in range(1, 8)]]  # one per env, as training's slots


def mixed_rate(maps: list[str], steps: int) -> float:
    """Env steps per CPU second of a vector env with one env on each of ``maps``, stepped and
    reset through the explicit interface as training's collection does (P(localize) 0.1)."""
    import numpy as np

    from uwloc.sim.env import LocalizeEnv
    from uwloc.sim.vector_env import LocalizeVectorEnv

    n = len(maps)
    vec = LocalizeVectorEnv.of([LocalizeEnv(map=m) for m in maps])
    rng = np.random.default_rng(0)
    vec.reset_envs(range(n), list(range(n)))
    seed = n

    def run(rounds: int) -> None:
        nonlocal seed
        for _ in range(rounds):
            actions = (rng.random(n) < 0.1).astype(np.int64)
            _, _, terminated, truncated, _ = vec.step_envs(range(n), actions)
            ended = [i for i in range(n) if terminated[i] or truncated[i]]
            if ended:
                vec.reset_envs(ended, list(range(seed, seed + len(ended))))
                seed += len(ended)

    run(300)  # every map bound and compiled
    rounds = max(1, steps // n)
    tic = time.process_time()
    run(rounds)
    return rounds * n / (time.process_time() - tic)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--vector-envs", type=int, default=16)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--vector-only", action="store_true",
                        help="only the vector env's table")
    parser.add_argument("--world-cuts", action="store_true",
                        help="only the world's collision shortcuts, on and off (us per move)")
    parser.add_argument("--without-floor", action="store_true",
                        help="measure the env with the route's floor (floor_ahead) zeroed: "
                        "what computing it costs")
    parser.add_argument("--particles", type=int, nargs="+", default=[100, 10_000],
                        help="the particle counts of the tables (default: 100 10000)")
    parser.add_argument("--phases", action="store_true",
                        help="only the vector env's phases (wall us per env step)")
    parser.add_argument("--compiled", action="store_true",
                        help="only the vector env's time in compiled code (wall us per env "
                        "step): the floor of a struct-of-arrays rewrite")
    parser.add_argument("--mixed-maps", action="store_true",
                        help="only the vector env with one env per map (train, gen:1-7), as "
                        "training's collection steps it, against the same on one map")
    parser.add_argument("--scaling", action="store_true",
                        help="only the vector env's CPU us per step at 1-64 envs, split into "
                        "a cost per batch and a cost per env")
    args = parser.parse_args()
    if args.scaling:
        print("vector env, 100 particles, P(loc)=0.1: CPU us per vector step (best of 3); "
              "25,000 steps/s at 16 envs allows 640")
        print(f"{'map':<12}" + "".join(f"{n:>9}" for n in SCALING_ENVS)
              + "   fit: per batch + per env")
        for name in ("train", "chesapeake"):
            readings, fixed, per_env = scaling(name, args.steps)
            print(f"{name:<12}" + "".join(f"{us:9.0f}" for us in readings.values())
                  + f"   {fixed:6.0f} + {per_env:5.1f} n", flush=True)
        return
    if args.mixed_maps:
        print("vector env, 8 envs, 100 particles, P(loc)=0.1, explicit interface: env steps "
              "per CPU second")
        for label, maps in (("train x 8", ["train"] * 8), ("gen:1 x 8", ["gen:1"] * 8),
                            ("train, gen:1-7", MIXED_MAPS)):
            print(f"{label:<16}{mixed_rate(maps, args.steps):10,.0f}", flush=True)
        return
    if args.compiled:
        print(f"vector env, {args.vector_envs} envs, 100 particles, P(loc)=0.1: wall us per "
              "env step in compiled code (best of 3)")
        for name in ("train", "chesapeake"):
            total, inside, parts = compiled_share(name, args.vector_envs, args.steps)
            print(f"{name:<12} whole step {total:6.1f}, compiled {inside:5.1f} "
                  f"({100 * inside / total:.0f} %), Python {total - inside:5.1f}")
            for label, us in parts.items():
                if us >= 0.2:
                    print(f"{'':<12}{label:>34}: {us:6.2f}", flush=True)
        return
    if args.phases:
        print(f"vector env, {args.vector_envs} envs, 100 particles, P(loc)=0.1: wall us per "
              "env step (timing wrappers included, best of 3)")
        print(f"{'':<12}{'':>34}  us/env step  calls/env step  us/call")
        for name in ("train", "chesapeake"):
            calls: dict[str, int] = {}
            total, parts = phases(name, args.vector_envs, args.steps, calls)
            print(f"{name:<12}{'whole step':>34}: {total:6.1f}")
            env_steps = max(1, args.steps // args.vector_envs) * args.vector_envs
            for label, us in parts.items():
                n = calls.get(label, 0) / env_steps
                per_call = f"{us / n:8.1f}" if n else ""
                print(f"{'':<12}{label:>34}: {us:6.1f}  {n:12.3f}  {per_call}", flush=True)
        return
    if args.without_floor:
        import numpy as np

        import uwloc.sim.env as env_module

        env_module.route_fix_risk = (  # type: ignore[assignment]
            lambda field, motion, waypoints, spacing, goal=None:
            np.zeros(max(len(waypoints) - 1, 0)))
    if args.world_cuts:
        print("world moves, CPU us per move / vector env steps per CPU second "
              f"({args.vector_envs} envs, 100 particles, P(loc)=0.1)")
        for name in ("train", "chesapeake"):
            cuts = world_cuts(name, args.vector_envs, args.steps)
            print(f"{name:<12}" + "".join(f"{label:>16}: {us:5.1f} us / {rate:7,.0f}"
                                          for label, (us, rate) in cuts.items()), flush=True)
        return
    if not args.vector_only:
        print(f"{'map':<12}{'particles':>10}" + "".join(f"{m:>14}" for m in MIXES)
              + "   (steps per CPU second, gym.make, one core)")
    for name in () if args.vector_only else ("train", "chesapeake"):
        for n in args.particles:
            steps = args.steps if n == 100 else max(args.steps // 5, 1000)
            row = f"{name:<12}{n:>10}"
            for make in MIXES.values():
                env = gym.make(uwloc.ENV_ID, map=name, n_particles=n)
                choose = make(env)
                steps_per_second(env, choose, 300)  # warm caches
                row += f"{steps_per_second(env, choose, steps):>14,.0f}"
            print(row, flush=True)
    if args.vector_envs:
        print(f"\nvector env, {args.vector_envs} envs (total steps per CPU second, one core)")
        print(f"{'map':<12}{'particles':>10}{'P(loc)=0.1':>14}{'tp:0.02':>14}")
        for name in ("train", "chesapeake"):
            for n in args.particles:
                steps = args.steps if n == 100 else max(args.steps // 5, 1000)
                rates = [vector_steps_per_second(name, n, args.vector_envs, steps, mix)
                         for mix in ("P(loc)=0.1", "tp:0.02")]
                print(f"{name:<12}{n:>10}" + "".join(f"{r:>14,.0f}" for r in rates),
                      flush=True)
    if args.profile:
        profile(args.steps, args.vector_envs)


if __name__ == "__main__":
    main()
