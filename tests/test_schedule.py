"""``sched``: the gap rule, the planner's episodes (never two fixes in a row, the same with a
seed whatever was played before, the same batched as alone), price and spec errors."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.planners import schedule
from uwloc.planners.base import LOCALIZE, make_planner
from uwloc.planners.calibration import Curve
from uwloc.planners.episode import run_batched
from uwloc.planners.heuristics import Threshold
from uwloc.planners.mixture import Mixed
from uwloc.planners.schedule import (
    HORIZON,
    RouteRisks,
    Schedule,
    ScheduleBatch,
    ScheduleCore,
    best_gap,
)
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv


def test_the_gap_ends_before_the_risky_move_when_failure_is_dear() -> None:
    p = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])  # the path ends after six moves
    lands = np.arange(1, 7)
    # a fix before the risky move leaves nothing to fix after; one earlier, one more fix
    values = {1: 1.0, 2: 1.0, 3: 0.0, 4: 0.0, 5: 0.0, 6: 0.0}
    cost, k = best_gap(p, lands, 100.0, values, 0)
    assert k == 3 and cost == pytest.approx(1.0)  # fix right before the fourth move
    assert best_gap(p, lands, 1.0, values, 0) == (pytest.approx(0.5), 6)  # cheap: risk it
    # a path as long as the horizon does not end there: its last gap still needs a fix
    full = np.zeros(HORIZON)
    assert best_gap(full, np.arange(1, HORIZON + 1), 10.0,
                    {d: 0.0 for d in range(1, HORIZON + 1)}, 0)[0] == pytest.approx(1.0)


def test_the_predicting_fork_widens_the_belief_and_leaves_it_untouched() -> None:
    env = LocalizeEnv(map="train")
    env.reset(seed=1)
    for _ in range(5):  # a belief spread over several positions
        env.step(0)
    b = env.belief
    before = (b.positions.copy(), b.weights.copy(), b._rng.bit_generator.state)
    fork = schedule.widened(b, np.random.default_rng(0))
    k = schedule.SPREAD
    assert fork.n == k * b.n and fork.weights.sum() == pytest.approx(1.0)
    assert np.allclose(fork.mean, b.mean)  # the same distribution, more particles
    assert fork.config.propagation == ("stratified" if schedule.STRATIFIED else
                                       b.config.propagation)
    path = env.navigator.waypoints[env.navigator.index:]
    schedule.predicted_moves([fork], [path], [env.goal])
    assert np.array_equal(b.positions, before[0]) and np.array_equal(b.weights, before[1])
    assert b._rng.bit_generator.state == before[2]  # the robot's draws are its own


def play(env: LocalizeEnv, planner: Schedule, seed: int) -> list[int]:
    obs, info = env.reset(seed=seed)
    planner.reset(seed)
    actions, done = [], False
    while not done:
        a = planner.act(obs, info)
        actions.append(a)
        obs, _, terminated, truncated, info = env.step(a)
        done = terminated or truncated
    return actions


def test_episodes_never_fix_twice_in_a_row_and_repeat_whatever_came_before() -> None:
    env = LocalizeEnv(map="train")
    planner = make_planner("sched:price=40", env=env, env_config=env.config)
    first = [play(env, planner, s) for s in (3, 4)]
    assert all(a != LOCALIZE or b != LOCALIZE for acts in first for a, b in pairwise(acts))
    assert sum(sum(acts) for acts in first) > 0  # it does localize
    fresh = make_planner("sched:price=40", env=env, env_config=env.config)
    assert play(env, fresh, 4) == first[1]  # the table holds nothing of episode 3


def test_a_dearer_failure_buys_more_fixes() -> None:
    env = LocalizeEnv(map="train")
    fixes = [sum(sum(play(env, Schedule(env, price), s)) for s in range(3))
             for price in (5.0, 300.0)]
    assert fixes[0] < fixes[1]


def test_the_batch_plays_the_single_planners_episodes() -> None:
    risks = RouteRisks()
    batch = ScheduleBatch(40.0, 2, risks)
    venv = LocalizeVectorEnv.of([LocalizeEnv(map="train") for _ in range(2)])
    batch.bind(venv.envs)
    results = run_batched(venv, batch, [5, 6, 7])
    env = LocalizeEnv(map="train")
    alone = [play(env, Schedule(env, 40.0), s) for s in (5, 6, 7)]
    assert [r.localizations for r in results] == [sum(a) for a in alone]
    assert [r.steps for r in results] == [len(a) for a in alone]


@pytest.mark.parametrize("forks_kept", [schedule.FORKS_KEPT, 0])
def test_rows_grown_as_a_price_asks_cost_what_whole_rows_cost(
        monkeypatch: pytest.MonkeyPatch, forks_kept: int) -> None:
    """A row predicted only as far as its price reads it (a dear failure ends every gap
    early) gives every cell the cost whole rows give; with its fork dropped (0 kept) the row
    is played again from the fix, the same draws."""
    monkeypatch.setattr(schedule, "FORKS_KEPT", forks_kept)
    env = LocalizeEnv(map="gen:1006")
    env.reset(seed=3)
    nav = env.navigator
    start = nav.planner.node(nav.waypoints[0])
    for price in (1000.0, 60.0, 5.0) if forks_kept else (60.0,):
        lazy, whole = RouteRisks(), RouteRisks(first=HORIZON)
        a, b = ScheduleCore(price, lazy), ScheduleCore(price, whole)
        assert a.value(env, start) == b.value(env, start)
        (rows,), (full,) = lazy.tables.values(), whole.tables.values()
        assert rows.keys() <= full.keys()
        assert all(r.complete for r in full.values())
        assert all(np.array_equal(r.p[:r.known], full[c].p[:r.known]) for c, r in rows.items())
        predicted = sum(r.known for r in rows.values())
        if price == 1000.0:  # most rows read a chunk or two
            assert predicted < 0.5 * sum(full[c].n for c in rows)


def test_bad_specs_fail_clearly() -> None:
    env = LocalizeEnv(map="train")
    with pytest.raises(UwlocError, match="unknown key 'gap'"):
        make_planner("sched:gap=3", env=env)
    with pytest.raises(UwlocError, match="takes no other key"):
        make_planner("sched:price=5,c=0.2", env=env)
    with pytest.raises(UwlocError, match="must be positive"):
        make_planner("sched:price=0", env=env)
    with pytest.raises(UwlocError, match="reads its env"):
        make_planner("sched:price=5")
    with pytest.raises(UwlocError, match="before bind"):
        ScheduleBatch(5.0, 1).act([0], np.zeros((1, 2)), [{}])
    with pytest.raises(UwlocError, match="vs takes ctp"):
        make_planner("sched:c=0.2,vs=tp", env=env)
    with pytest.raises(UwlocError, match=r"c must lie in \(0, 1\)"):
        make_planner("sched:c=1.5", env=env)


def test_vs_ctp_plays_whichever_imagined_curve_needs_fewer_fixes_at_the_target(
        monkeypatch: pytest.MonkeyPatch) -> None:
    env = LocalizeEnv(map="train")
    margin = schedule.SCHED_MARGIN  # the default aim below c: sched's own, not ctp's
    c = round(0.3 + margin, 6)
    spec = f"sched:c={c:g},vs=ctp"
    aim = c - margin  # the curves' middle knobs fail exactly the target
    # prices from dear to cheap (the schedule's), thresholds from low to high (ctp's)
    sched = Curve(np.array([300.0, 30.0, 3.0]), np.array([0.1, aim, 0.6]),
                  np.array([20.0, 8.0, 2.0]), np.zeros(3), 200)
    cheap = Curve(np.array([0.0, 0.02, 0.1]), np.array([0.1, aim, 0.6]),
                  np.array([15.0, 6.0, 1.0]), np.zeros(3), 200)
    dear = Curve(cheap.knobs, cheap.failure, np.array([25.0, 10.0, 3.0]), np.zeros(3), 200)
    monkeypatch.setattr(schedule, "schedule_curve", lambda config, tasks: sched)
    for tp, kind in ((cheap, Threshold), (dear, Schedule)):
        monkeypatch.setattr(schedule, "threshold_curve", lambda config, tasks, tp=tp: tp)
        planner = make_planner(spec, env=env, env_config=env.config)
        assert isinstance(planner, kind) and planner.name == spec
    assert planner.core.price == pytest.approx(30.0)  # the knob at the target
    # where the two aim differently (c_hat below a floor), the lower aim wins
    floored = Curve(cheap.knobs, np.array([0.35, 0.4, 0.6]), cheap.localizations, np.zeros(3),
                    200)
    monkeypatch.setattr(schedule, "threshold_curve", lambda config, tasks: floored)
    mixed = make_planner("sched:c=0.2,vs=ctp,mix=1", env=env, env_config=env.config)
    assert isinstance(mixed, Mixed) and mixed.name == "sched:c=0.2,vs=ctp,mix=1"
    # the target 0.2 - margin lies between the prices 300 and 30: the two mixed, one route
    # table, the second in the share that makes the mixture fail the target
    assert (mixed.first.core.price, mixed.second.core.price) == (300.0, 30.0)
    assert mixed.weight == pytest.approx((0.2 - margin - 0.1) / (aim - 0.1))
    assert mixed.first.core.risks is mixed.second.core.risks
    for one in ("sched:c=0.2,vs=ctp,mix=0", "sched:c=0.2,vs=ctp"):  # one price (the default)
        assert isinstance(make_planner(one, env=env, env_config=env.config), Schedule)
