"""The gymnasium environment: API conformance, determinism, and the truth/belief separation."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uwloc
from uwloc.errors import UwlocError
from uwloc.planners.base import make_planner
from uwloc.sim.env import HEAVY_INFO, LIGHT_INFO, LOCALIZE, MOVE, LocalizeEnv


def _episode(env, actions_from, seed):
    """Trace of an episode: (obs, true pose, particles) per step."""
    obs, info = env.reset(seed=seed)
    trace = [(obs, info["true_pose"], env.details()["particles"])]
    planner = make_planner(actions_from, env=env)
    planner.reset(seed)
    while True:
        obs, _, terminated, truncated, info = env.step(planner.act(obs, info))
        trace.append((obs, info["true_pose"], env.details()["particles"]))
        if terminated or truncated:
            return trace, info


def test_registered_and_passes_the_env_checker():
    env = gym.make(uwloc.ENV_ID, map="train", n_particles=50)
    with warnings.catch_warnings():  # the checker renders "human" too: no display here
        warnings.filterwarnings("ignore", message="render_mode='human': no display",
                                category=UserWarning)
        check_env(env.unwrapped)
    assert env.action_space == gym.spaces.Discrete(2)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) == set(LIGHT_INFO)  # light by default
    _, info = LocalizeEnv(map="train", full_info=True).reset(seed=0)
    assert set(info) == set(LIGHT_INFO) | {"particles", "weights", "particles_collided", "path"}


def test_same_seed_same_episode_bit_for_bit():
    a, b = LocalizeEnv(map="train"), LocalizeEnv(map="train")
    ta, _ = _episode(a, "m3xl", 7)
    tb, _ = _episode(b, "m3xl", 7)
    assert len(ta) == len(tb)
    for (oa, pa, xa), (ob, pb, xb) in zip(ta, tb, strict=True):
        assert np.array_equal(oa, ob) and np.array_equal(pa, pb) and np.array_equal(xa, xb)
    tc, _ = _episode(a, "m3xl", 8)
    assert any(not np.array_equal(x[1], y[1]) for x, y in zip(ta, tc, strict=False))


def test_world_never_reads_the_belief():
    """Different filters (particle counts, assumed noise), same seed and actions: same truth."""
    actions = [MOVE, MOVE, LOCALIZE, MOVE, MOVE, MOVE, LOCALIZE, MOVE]
    envs = [LocalizeEnv(map="train", n_particles=20),
            LocalizeEnv(map="train", n_particles=500, filter_motion={"forward_prob": 0.5})]
    poses = []
    for env in envs:
        env.reset(seed=3)
        poses.append([env.step(a)[4]["true_pose"] for a in actions])
    assert np.array_equal(np.array(poses[0]), np.array(poses[1]))


def test_belief_never_reads_the_truth():
    """Different truths (world noise), same seed, moves only while alive: the same belief."""
    beliefs = []
    for world_motion in ({"forward_prob": 0.8}, {"kind": "none"}):
        env = LocalizeEnv(map="train", world_motion=world_motion,
                          filter_motion={"forward_prob": 0.8}, full_info=True)
        env.reset(seed=5)
        for _ in range(3):
            _, _, terminated, _, info = env.step(MOVE)
            assert not terminated
        beliefs.append(info["particles"].copy())
    assert np.array_equal(beliefs[0], beliefs[1])


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_match_single_envs(mode):
    vec = gym.make_vec(uwloc.ENV_ID, num_envs=2, vectorization_mode=mode, map="train",
                       n_particles=30)
    obs, _ = vec.reset(seed=[11, 12])
    single = LocalizeEnv(map="train", n_particles=30)
    ref = [single.reset(seed=s)[0] for s in (11, 12)]
    assert np.array_equal(obs, np.stack(ref))
    for _ in range(5):
        obs, reward, *_ = vec.step(np.array([MOVE, LOCALIZE]))
        assert obs.shape == (2, 2) and reward.shape == (2,)
    vec.close()


def test_localize_costs_one_and_counts():
    env = LocalizeEnv(map="train", full_info=True)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(LOCALIZE)
    assert reward == -1.0 and not terminated and info["localizations"] == 1
    assert info["fix"].shape == (2,) and info["surfacing"][1, 2] == 0.0
    assert np.allclose(info["fix"], info["true_pose"][:2])  # exact fix by default
    _, reward, _, _, info = env.step(MOVE)
    assert reward == 0.0 and np.asarray(info["sweep"]).shape[1] == 2


def test_failure_ends_the_episode_with_cost_and_configurable_reward():
    env = LocalizeEnv(map="train", reward_fail=-256.0)
    for seed in range(50):
        _, info = _episode(env, "never", seed)
        if info["failure"]:
            break
    assert info["failure"] in ("collision", "out_of_bounds", "missed_goal")
    assert info["cost"] == 1.0 and not info["success"]


def test_always_localizing_times_out():
    env = LocalizeEnv(map="train", max_steps=15)
    trace, info = _episode(env, "always", 0)
    assert info["timeout"] and not info["success"] and info["cost"] == 0.0
    assert len(trace) == 16


def test_static_planner_reaches_the_goal_sometimes():
    env = LocalizeEnv(map="train")
    outcomes = [_episode(env, "m2xl", s)[1]["success"] for s in range(20)]
    assert 5 <= sum(outcomes) <= 20


def test_bad_actions_and_configs_raise_clear_errors():
    env = LocalizeEnv(map="train")
    env.reset(seed=0)
    with pytest.raises(UwlocError, match="action must be 0"):
        env.step(2)
    with pytest.raises(UwlocError, match="n_particles"):
        LocalizeEnv(map="train", n_particles=0)
    with pytest.raises(UwlocError, match="unknown field"):
        LocalizeEnv(map="train", particles=10)
    with pytest.raises(UwlocError, match="forward_prob"):
        LocalizeEnv(map="train", world_motion={"forward_prob": 1.5})
    with pytest.raises(UwlocError, match="start is in rock"):
        LocalizeEnv(map="train", start=(0, 0))
    env = LocalizeEnv(map="train", max_steps=1)
    env.reset(seed=0)
    env.step(LOCALIZE)
    with pytest.raises(UwlocError, match="finished episode"):
        env.step(MOVE)


def test_harbour_tasks_are_far_apart_and_reproducible():
    env = LocalizeEnv(map="chesapeake")
    tasks = []
    for seed in range(5):
        env.reset(seed=seed)
        tasks.append((env.start_cell, env.goal_cell))
        route = env.assets.planner.route_to(env.goal_cell)
        assert route.steps[env.start_cell] >= 50
    env.reset(seed=0)
    assert (env.start_cell, env.goal_cell) == tasks[0]
    assert len(set(tasks)) == 5
    start, goal = tasks[1]
    env.reset(seed=0, options={"start": start, "goal": goal})
    assert (env.start_cell, env.goal_cell) == (start, goal)


def test_terminal_d_hat_comes_from_the_belief_not_the_truth():
    env = LocalizeEnv(map="train")
    differ = 0
    for seed in range(6):
        trace, info = _episode(env, "never", seed)
        assert info["failure"] or info["success"]
        d_hat = trace[-1][0][1]
        assert d_hat == np.float32(env.navigator.steps_to_goal(env.belief.mean))
        differ += d_hat != np.float32(env.navigator.steps_to_goal(env.world.position))
    assert differ >= 3  # the truth would have given other values


def test_risk_spent_sums_the_p_hat_of_each_move():
    env = LocalizeEnv(map="train")
    obs, info = env.reset(seed=4)
    assert info["risk_spent"] == 0.0
    ledger = 0.0
    for t in range(40):
        action = LOCALIZE if t % 5 == 4 else MOVE
        if action == MOVE:
            ledger += float(obs[0])
        obs, _, terminated, truncated, info = env.step(action)
        assert info["risk_spent"] == pytest.approx(ledger, abs=0.0)
        if terminated or truncated:
            break
    assert ledger > 0.0


def test_heavy_info_on_demand_matches_the_state():
    env = LocalizeEnv(map="train")
    env.reset(seed=2)
    _, _, _, _, light = env.step(MOVE)
    assert not set(HEAVY_INFO) & set(light)
    with env.full_info():
        _, _, _, _, heavy = env.step(MOVE)
    assert {"sweep", "particles", "path"} <= set(heavy)
    assert np.array_equal(heavy["particles"], env.belief.positions)
    assert not set(HEAVY_INFO) & set(env.step(LOCALIZE)[4])
