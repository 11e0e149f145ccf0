"""The L-M floor: the failure probability of localizing before every move, the navigator's
replanning after each drift included, from the belief side (``uwloc.estimation.lm_floor``)."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.estimation.lm_floor import (
    DEFAULT_SUBDIVISIONS,
    Lattice,
    LMFloor,
    RouteTree,
    navigator_command,
    outcome_displacement,
    outcome_frame,
    play_lm,
)
from uwloc.estimation.noise import MotionModel, MotionNoise
from uwloc.planners.base import LOCALIZE, MOVE
from uwloc.planners.rl_policy import Spec, parse_spec
from uwloc.planners.shield import reserve, shielded
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.navigation import route_tree_arrays


def tree_of(env: LocalizeEnv) -> RouteTree:
    nav = env.navigator
    assert nav.route is not None
    return RouteTree(*route_tree_arrays(nav.planner, nav.route), env.map.shape,
                     env.map.cell_size)


def floor_of(env: LocalizeEnv, subdivisions: int = DEFAULT_SUBDIVISIONS) -> LMFloor:
    b = env.belief
    lattice = Lattice.of(b.field, env.map.shape, env.map.cell_size, subdivisions)
    return LMFloor(b.field, b.motion, tree_of(env), env.goal, b.spacing, lattice)


def test_the_kernels_command_is_the_navigators_first_waypoint() -> None:
    """Anywhere on the map (in rock, off the route, in the goal cell): the command after a
    fresh fix is the first segment of ``RoutePlanner.path`` from there."""
    env = LocalizeEnv(map="gen:1000", n_particles=10, floor_lm=True)
    env.reset(seed=0)
    nav, tree = env.navigator, tree_of(env)
    rng = np.random.default_rng(0)
    w, h = env.map.size_m
    points = np.vstack([rng.uniform([0, 0], [w, h], size=(1500, 2)),
                        env.goal.position + rng.uniform(-5, 5, size=(50, 2)),
                        nav.waypoints[:10]])
    moves = 0
    for xy in points:
        u, status = navigator_command(tree, nav.step, xy)
        try:
            path = nav.planner.path(nav.route, xy)
        except UwlocError:
            assert status == 1
            continue
        if len(path) < 2:
            assert status == 2
            continue
        assert status == 0
        np.testing.assert_allclose(u, path[1] - path[0], rtol=0, atol=1e-9)
        moves += 1
    assert moves > 500


@pytest.mark.parametrize("kind", ["paper", "gaussian", "none"])
def test_the_outcome_frame_rebuilds_the_motion_models_outcomes(kind: str) -> None:
    model = MotionModel(MotionNoise(kind=kind, current=(0.3, -0.2), drift=0.7), 10.0, 10.0)
    along, lateral, probs = outcome_frame(model)
    commands = np.random.default_rng(1).normal(size=(50, 2)) * 6
    want, want_probs = model.outcomes_many(commands)
    np.testing.assert_array_equal(probs, want_probs)
    got = np.array([[outcome_displacement(ux, uy, model.step, a, lat, 0.3, -0.2)
                     for a, lat in zip(along, lateral, strict=True)] for ux, uy in commands])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("map_name", "seed"), [("train", 0), ("gen:1006", 2)])
def test_the_floor_is_the_failure_of_monte_carlo_lm_play(map_name: str, seed: int) -> None:
    """Against L-M play simulated under the filter's model (exact positions, no lattice),
    the floor at the start on the 7 x 7 lattice lies within noise, the env's (the default
    lattice) within noise and that lattice's error (0.01); ``floor_ahead`` (0 on both routes:
    no move from its waypoint can hit) falls far short of it."""
    env = LocalizeEnv(map=map_name, n_particles=10, floor_lm=True)
    _, info = env.reset(seed=seed)
    b = env.belief
    start = info["start"]
    n = 6000
    failed = play_lm(b.field, b.motion, tree_of(env), env.goal, b.spacing, start, n,
                     np.random.default_rng(seed))
    mc = failed.mean()
    se = np.sqrt(mc * (1 - mc) / n)
    assert floor_of(env).at(start[None]) == pytest.approx(info["floor_lm"])  # the env's
    assert mc > 0.02 and abs(floor_of(env, 7).at(start[None]) - mc) < 3 * se
    assert abs(info["floor_lm"] - mc) < 3 * se + 0.01
    assert mc - info["floor_ahead"] > 6 * se  # the old floor's shortfall is no noise


def test_the_floor_at_reset_predicts_what_the_envs_lm_play_spends() -> None:
    """The env's own L-M play (``static:1``: MuJoCo world, particle filter, navigator): the
    ledger of an episode (``p_hat`` summed) has the route's L-M failure probability under the
    filter's model as its expectation. Paired per episode, ``floor_lm`` at reset matches it
    within noise; ``floor_ahead`` falls short by far more than the noise."""
    env = LocalizeEnv(map="train", n_particles=20, floor_lm=True)
    lm, ahead, ledger = [], [], []
    for seed in range(60):
        _, info = env.reset(seed=seed)
        lm.append(info["floor_lm"])
        ahead.append(info["floor_ahead"])
        action, done = MOVE, False
        while not done:
            action = LOCALIZE if action == MOVE else MOVE
            _, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        ledger.append(info["risk_spent"])
    lm_gap = np.array(ledger) - np.array(lm)
    ahead_gap = np.array(ledger) - np.array(ahead)
    se = lm_gap.std(ddof=1) / np.sqrt(len(lm_gap))
    assert np.mean(ledger) > 0.01
    assert abs(lm_gap.mean()) < 3 * se
    assert ahead_gap.mean() > 3 * ahead_gap.std(ddof=1) / np.sqrt(len(ahead_gap))


def test_values_are_probabilities_solved_only_where_read_and_deterministic() -> None:
    env = LocalizeEnv(map="train", n_particles=10, floor_lm=True)
    env.reset(seed=0)
    start = env.map.cell_center(env.start_cell)[None]
    lazy = floor_of(env)
    value = lazy.at(start)
    assert 0 < lazy.solved.mean() < 0.5  # the tube L-M play can reach, not the map
    full = floor_of(env)
    grid = full.solve_all()
    assert ((grid >= 0) & (grid <= 1)).all() and grid.max() == 1.0 and grid.min() == 0.0
    # a closed reachable set: the same values as the solve over the whole lattice
    np.testing.assert_allclose(lazy.values[lazy.solved], full.values[lazy.solved], atol=1e-7)
    assert abs(value - full.at(start)) < 1e-7
    # the same reads, the same values, bit for bit
    assert floor_of(env).at(start) == value
    assert np.array_equal(floor_of(env).solve_all(), grid)
    # a belief's floor is the weighted mean of its particles' values
    pts = np.vstack([start, start + 3.0])
    assert full.at(pts, np.array([0.25, 0.75])) == pytest.approx(
        0.25 * full.at(pts[:1]) + 0.75 * full.at(pts[1:]))


def test_the_env_reports_the_floor_of_its_belief_and_keeps_it_per_goal() -> None:
    env = LocalizeEnv(map="train", n_particles=30, floor_lm=True)
    _, info = env.reset(seed=0)
    solved = env._lm_floor
    assert solved is not None and 0 <= info["floor_lm"] <= 1
    _, _, _, _, info = env.step(MOVE)
    b = env.belief
    assert info["floor_lm"] == pytest.approx(solved.at(b.positions, b.weights))
    _, _, _, _, info = env.step(LOCALIZE)  # exact fix: every particle at the fix
    assert info["floor_lm"] == pytest.approx(solved.at(info["fix"][None]))
    env.reset(seed=1)  # train: the same goal, the same solved floor
    assert env._lm_floor is solved


def test_lattice_needs_a_positive_integer_subdivision() -> None:
    env = LocalizeEnv(map="train", n_particles=10, floor_lm=True)
    with pytest.raises(UwlocError, match="subdivisions"):
        Lattice.of(env.belief.field, env.map.shape, env.map.cell_size, 0)


def test_the_lm_shield_reserves_the_lm_floor() -> None:
    assert parse_spec("riskrl", "c=0.2,shield=lm") == Spec(None, 0.2, "lm", False, None)
    info = {"floor_ahead": 0.0, "floor_lm": 0.18, "risk_spent": 0.0}
    assert reserve("lm", info) == 0.18 and reserve("floor", info) == 0.0
    assert reserve("budget", info) == 0.0
    # c 0.2, nothing spent, p_hat 0.05: the route's floor_ahead reads 0 and lets the move
    # through; the L-M floor of 0.18 does not, except right after a LOCALIZE
    assert shielded(MOVE, 0.05, 0.0, 0.2, MOVE, reserve("floor", info)) == MOVE
    assert shielded(MOVE, 0.05, 0.0, 0.2, MOVE, reserve("lm", info)) == LOCALIZE
    assert shielded(MOVE, 0.05, 0.0, 0.2, LOCALIZE, reserve("lm", info)) == MOVE


def test_the_rl_adapter_reserves_floor_lm_with_shield_lm() -> None:
    """The same policy, observation and ledger: ``shield=floor`` lets the move through (the
    route's floor reads 0), ``shield=lm`` keeps the L-M floor back and localizes."""
    from toy import Corridor, toy_config  # tests/toy.py

    from uwloc.planners.rl_policy import RLPlanner
    from uwloc.rl.sac import DiscreteSAC

    cfg = toy_config(**{"sac.init_localize_prob": 0.01})
    agent = DiscreteSAC(cfg.features.dim, cfg.net, cfg.sac, cfg.constraint)
    env = Corridor(width=0, drift=0.0, length=20)
    obs, info = env.reset(seed=0)
    info = {**info, "floor_ahead": 0.0, "floor_lm": 0.35}
    actions = {}
    for mode in ("floor", "lm"):
        planner = RLPlanner(agent.policy(cfg.features), "never", c_hat=0.3, shield=mode)
        planner.reset(0)
        actions[mode] = planner.act(obs, info)
    assert actions == {"floor": MOVE, "lm": LOCALIZE}


def test_floor_lm_is_opt_in_and_shield_lm_says_how_to_turn_it_on() -> None:
    """Solving the L-M floor per new goal costs a harbour env ~15 % of its speed, so the env
    computes it only with ``floor_lm=True``; ``shield=lm`` on an env without it is refused
    before any episode, and a bare info without the key names the option."""
    from uwloc.planners.base import make_planner

    plain = LocalizeEnv(map="train", n_particles=10)
    _, info = plain.reset(seed=0)
    assert "floor_lm" not in info and plain._lm_floor is None
    with pytest.raises(UwlocError, match="floor_lm=true"):
        make_planner("riskrl:c=0.2,shield=lm", env_config=plain.config)
    with pytest.raises(UwlocError, match="floor_lm=true"):
        reserve("lm", info)
    make_planner("riskrl:c=0.2,shield=floor", env_config=plain.config)  # no floor_lm needed
    on = LocalizeEnv(map="train", n_particles=10, floor_lm=True)
    _, info = on.reset(seed=0)
    assert 0.0 <= info["floor_lm"] <= 1.0
    make_planner("riskrl:c=0.2,shield=lm", env_config=on.config)
