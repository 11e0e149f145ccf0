"""The route's floor: the risk a fresh fix before every move still leaves, from the belief side."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.estimation.goal import Goal
from uwloc.estimation.lookahead import (
    RouteRisk,
    probed_fix_risk,
    route_fix_risk,
    route_outcomes,
)
from uwloc.estimation.noise import MotionModel, MotionNoise
from uwloc.sim.env import LOCALIZE, MOVE, LocalizeEnv
from uwloc.stats import wilson_interval


@pytest.mark.parametrize("kind", ["paper", "gaussian", "none"])
def test_outcomes_of_many_commands_match_one_at_a_time(kind):
    model = MotionModel(MotionNoise(kind=kind, current=(0.1, -0.05)), 2.0, 2.0)
    commands = np.random.default_rng(0).normal(size=(7, 2)) * 2
    commands[3] = 0.0  # a zero-length command stays put
    disp, probs = model.outcomes_many(commands)
    for u, d in zip(commands, disp, strict=True):
        one_d, one_p = model.outcomes(u)
        if not u.any():  # one outcome for a zero move; the batch repeats it M times
            np.testing.assert_allclose(d, np.repeat(one_d, len(d), axis=0), atol=1e-12)
            continue
        np.testing.assert_allclose(d, one_d, atol=1e-12)
        np.testing.assert_allclose(probs, one_p)


@pytest.mark.parametrize("kind", ["paper", "gaussian", "none"])
@pytest.mark.parametrize("current", [(0.0, 0.0), (0.3, -0.17)])
def test_the_route_outcomes_are_the_motion_models_to_the_bit(kind, current):
    model = MotionModel(MotionNoise(kind=kind, current=current, drift=0.7), 10.0, 10.0)
    commands = np.random.default_rng(1).normal(size=(500, 2)) * 7
    commands[:3] = 0.0
    commands[3:6, 0] = 0.0
    disp, probs = route_outcomes(model, commands)
    want_disp, want_probs = model.outcomes_many(commands)
    assert np.array_equal(disp, want_disp) and np.array_equal(probs, want_probs)


@pytest.mark.parametrize("kind", ["paper", "gaussian"])
def test_compiled_fix_risk_is_the_probed_one(kind):
    env = LocalizeEnv(map="train", n_particles=20, world_motion=kind)
    b = env.belief
    rng = np.random.default_rng(3)
    risky = 0
    for seed in range(6):
        env.reset(seed=seed)
        route = env.navigator.waypoints
        # the route itself, the same route pushed towards rock (replans start off the
        # waypoints), without a goal and with the goal on a waypoint the route passes
        shifted = route + rng.normal(0.0, 0.4 * env.map.cell_size, size=route.shape)
        for waypoints in (route, shifted):
            for goal in (env.goal, None, Goal(waypoints[len(waypoints) // 2], env.goal.radius)):
                got = route_fix_risk(b.field, b.motion, waypoints, b.spacing, goal)
                want = probed_fix_risk(b.field, b.motion, waypoints, b.spacing, goal)
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
                risky += int((want > 0).sum())
    assert risky > 20  # the comparison saw moves that hit


def test_suffix_sums_read_at_the_navigator_index():
    ahead = RouteRisk(np.array([0.1, 0.0, 0.2]))
    assert [ahead.floor_ahead(i) for i in range(5)] == pytest.approx([0.3, 0.2, 0.2, 0.0, 0.0])
    assert ahead.floor_ahead(-1) == ahead.floor_ahead(0)
    # each move's own share: what a fix before it leaves at risk, 0 past the end
    assert [ahead.of_move(i) for i in range(5)] == pytest.approx([0.1, 0.0, 0.2, 0.0, 0.0])


def test_suffix_sums_are_numpys_reversed_cumsum_to_the_bit():
    rng = np.random.default_rng(4)
    for size in [0, 1, 2, *rng.integers(3, 90, size=200).tolist()]:
        risk = rng.random(size) * rng.choice([1e-9, 1e-3, 1.0])
        want = np.concatenate([np.cumsum(risk[::-1])[::-1], [0.0]])
        assert RouteRisk(risk).ahead.tobytes() == want.tobytes()


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.2, -0.1)])
def test_the_paper_floor_in_one_call_is_the_outcomes_then_the_kernel_to_the_bit(current):
    from uwloc.estimation import lookahead

    env = LocalizeEnv(map="chesapeake", n_particles=20,
                      world_motion=MotionNoise(kind="paper", current=current))
    b = env.belief
    rng = np.random.default_rng(5)
    for seed in range(8):
        env.reset(seed=seed)
        route = env.navigator.waypoints
        waypoints = route + rng.normal(0.0, 0.4 * env.map.cell_size, size=route.shape)
        f = b.field
        disp, probs = route_outcomes(b.motion, np.diff(waypoints, axis=0))
        want = lookahead._fix_risk(*f.kernel_grid, f.radius, 2 * f.resolution, waypoints, disp,
                                   probs, float(b.spacing), *env.goal.position.tolist(),
                                   float(env.goal.radius) ** 2)
        got = route_fix_risk(b.field, b.motion, waypoints, b.spacing, env.goal)
        assert got.tobytes() == want.tobytes()


def test_floor_at_the_start_predicts_the_failure_of_localizing_before_every_move():
    env = LocalizeEnv(map="chesapeake", n_particles=20)
    floors, failures = [], 0
    n = 80
    for seed in range(n):
        env.reset(seed=500 + seed)
        b = env.belief
        risk = route_fix_risk(b.field, b.motion, env.navigator.waypoints, b.spacing, env.goal)
        assert risk.shape == (len(env.navigator.waypoints) - 1,) and (risk >= 0).all()
        floors.append(RouteRisk(risk).floor_ahead(0))
        done, last = False, MOVE
        while not done:
            last = LOCALIZE if last == MOVE else MOVE
            _, _, term, trunc, info = env.step(last)
            done = term or trunc
        failures += bool(info["failure"])
    low, high = wilson_interval(failures, n)
    assert 0.05 < np.mean(floors) and low <= np.mean(floors) <= high
