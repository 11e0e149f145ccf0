"""The native vector env: the episodes of N single envs, gymnasium 1.x autoreset and infos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uwloc
from uwloc.errors import UwlocError
from uwloc.sim.env import LocalizeEnv
from uwloc.sim.vector_env import LocalizeVectorEnv, batch_infos


def _make(mode: str, n: int, map: str = "train", **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(uwloc.ENV_ID, num_envs=n, vectorization_mode=mode, map=map,
                        n_particles=40, **kwargs)


def _random_mix(p_localize: float):
    rng = np.random.default_rng(0)
    return lambda obs, last: (rng.random(len(obs)) < p_localize).astype(np.int64)


def _threshold_mix(obs: np.ndarray, last: np.ndarray) -> np.ndarray:
    """The ``tp:0.02`` rule per env: localize when p_hat > 0.02, never twice in a row."""
    return ((obs[:, 0] > 0.02) & (last != 1)).astype(np.int64)


def _assert_same_steps(native: gym.vector.VectorEnv, sync: gym.vector.VectorEnv, choose,
                       rounds: int, seed: int) -> int:
    """Step both with the same actions; every output and info field must agree bit for bit.
    Returns the number of episodes that ended."""
    a, ia = native.reset(seed=seed)
    b, ib = sync.reset(seed=seed)
    assert np.array_equal(a, b) and np.array_equal(ia["true_pose"], ib["true_pose"])
    last = np.zeros(native.num_envs, dtype=np.int64)
    ends = 0
    for _ in range(rounds):
        actions = choose(a, last)
        out_a, out_b = native.step(actions), sync.step(actions)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert np.array_equal(x, y)
        ia, ib = out_a[4], out_b[4]
        assert list(ia) == list(ib)  # same keys, same order
        assert ia["_risk_spent"].all() and ia["risk_spent"].shape == (native.num_envs,)
        for key in ia:
            assert ia[key].dtype == ib[key].dtype, key
            assert np.array_equal(ia[key], ib[key]), key
        a, last = out_a[0], actions
        ends += int((out_a[2] | out_a[3]).sum())
    return ends


@pytest.mark.parametrize("mix", ["P(loc)=0.1", "tp:0.02"])
def test_same_episodes_as_single_envs_with_autoreset(mix):
    native, sync = _make("vector_entry_point", 3, max_steps=25), _make("sync", 3, max_steps=25)
    assert isinstance(native.unwrapped, LocalizeVectorEnv)
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    choose = _random_mix(0.1) if mix == "P(loc)=0.1" else _threshold_mix
    assert _assert_same_steps(native, sync, choose, 300, seed=5) >= 20  # autoresets happened
    native.close()
    sync.close()


@pytest.mark.parametrize(("map", "noise"), [
    ("train", {"world_motion": "gaussian", "world_fix": "pattern"}),  # moves drawn apart
    ("chesapeake", {"filter_motion": "none"}),  # a wrong model with one outcome per move
    ("train", {"propagation": "stratified", "world_fix": "pattern"}),  # one draw per stratum
])
def test_same_episodes_under_other_noise_models(map, noise):
    """The batched filter's other paths (moves drawn apart and conditioned together; a model
    of one outcome, which draws nothing) give the single envs' episodes too."""
    native, sync = (_make(mode, 3, map=map, max_steps=25, **noise)
                    for mode in ("vector_entry_point", "sync"))
    assert _assert_same_steps(native, sync, _random_mix(0.1), 120, seed=2) >= 6
    native.close()
    sync.close()


def test_stepping_each_env_whole_gives_the_same_episodes():
    """With many particles the vector env steps each env whole instead of batching phases
    (``batched`` is False beyond ``BATCH_PARTICLES``); the episodes stay the same."""
    from uwloc.sim.vector_env import BATCH_PARTICLES

    native, sync = _make("vector_entry_point", 3, max_steps=25), _make("sync", 3, max_steps=25)
    assert native.unwrapped.batched
    native.unwrapped.batched = False
    assert _assert_same_steps(native, sync, _threshold_mix, 120, seed=9) >= 6
    many = LocalizeVectorEnv(num_envs=2, map="train", n_particles=BATCH_PARTICLES + 1)
    assert not many.batched
    native.close()
    sync.close()


def test_all_envs_ending_on_the_same_step():
    """A lone env's end is every env's: no next move to assess that step, then a reset."""
    native, sync = _make("vector_entry_point", 1), _make("sync", 1)
    assert _assert_same_steps(native, sync, _random_mix(0.1), 150, seed=4) >= 2
    native.close()
    sync.close()


def test_family_members_change_per_episode_as_in_single_envs():
    """On ``gen:0-3`` each sub-env binds another member map per episode; the vector env
    still gives the single envs' episodes (and the members do change)."""
    native, sync = (_make(mode, 2, map="gen:0-3", max_steps=30)
                    for mode in ("vector_entry_point", "sync"))
    assert _assert_same_steps(native, sync, _random_mix(0.1), 200, seed=11) >= 8
    assert all(len(env._bindings) > 1 for env in native.unwrapped.envs)  # maps changed
    native.close()
    sync.close()


def test_info_columns_read_from_the_envs_cover_the_light_info():
    """``step`` reads the light info's columns straight from the envs (``DIRECT_INFO``: every
    key of ``LIGHT_INFO`` known; a new key turns it off until it is added there); with the
    heavy fields it builds them from the per-env infos: the sync env's infos either way."""
    from uwloc.sim import vector_env

    assert vector_env.DIRECT_INFO
    native, sync = (_make(mode, 2, max_steps=20, full_info=True)
                    for mode in ("vector_entry_point", "sync"))
    assert not native.unwrapped._direct_info()
    assert _assert_same_steps(native, sync, _random_mix(0.2), 60, seed=8) >= 2
    native.reset(seed=1)
    info = native.step(np.array([0, 1]))[4]
    assert {"particles", "sweep", "surfacing"} <= info.keys()
    native.close()
    sync.close()


def test_the_optional_floor_lm_reaches_the_vector_info():
    """``floor_lm`` (opt-in, not in ``LIGHT_INFO``) comes through ``step`` as the sync env
    gives it: the direct columns step aside for it."""
    native, sync = (_make(mode, 2, max_steps=20, floor_lm=True)
                    for mode in ("vector_entry_point", "sync"))
    assert not native.unwrapped._direct_info()
    assert _assert_same_steps(native, sync, _random_mix(0.2), 30, seed=3) >= 1
    native.reset(seed=1)
    assert "floor_lm" in native.step(np.array([0, 0]))[4]
    native.close()
    sync.close()


def test_batched_infos_match_gymnasium_layout():
    """:func:`batch_infos` builds what gymnasium's ``_add_info`` builds env by env, keys
    missing in some envs (``fix``) and object fields included."""
    infos = [{"a": 1.5, "fix": np.array([1.0, 2.0]), "name": "x", "n": 3},
             {"a": 2.5, "name": "", "n": 4},
             {"a": 0.0, "fix": np.array([3.0, 4.0]), "name": "z", "n": np.int64(5)}]
    vec = LocalizeVectorEnv(num_envs=3, map="train")
    expected: dict = {}
    for i, info in enumerate(infos):
        expected = vec._add_info(expected, info, i)
    got = batch_infos(infos)
    assert list(got) == list(expected)
    for key in expected:
        assert got[key].dtype == expected[key].dtype, key
        assert np.array_equal(got[key], expected[key]), key


def test_bad_arguments_are_clear():
    with pytest.raises(UwlocError, match="num_envs"):
        LocalizeVectorEnv(num_envs=0, map="train")
    vec = LocalizeVectorEnv(num_envs=2, map="train")
    with pytest.raises(UwlocError, match="seeds"):
        vec.reset(seed=[1, 2, 3])
    vec.reset(seed=0)
    with pytest.raises(UwlocError, match="2 actions"):
        vec.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(TypeError, match="unknown field"):
        LocalizeVectorEnv(num_envs=2, map="train", bogus=1)


def _same_info(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for key in a:
        assert np.array_equal(np.asarray(a[key]), np.asarray(b[key])), key


@pytest.mark.parametrize("batched", [True, False])
def test_explicit_interface_gives_single_env_episodes(batched):
    """``reset_envs``/``step_envs``: chosen envs reset with chosen seeds, only the active envs
    stepped, each env on its own map (``of``; a family's members among them): every
    episode is the single env's for its seed, and an ended env waits for its reset."""
    maps = ["train", "gen:0-3", "chesapeake", "gen:0-3"]
    kwargs = dict(n_particles=40, max_steps=30)
    vec = LocalizeVectorEnv.of([LocalizeEnv(map=m, **kwargs) for m in maps])
    vec.batched = batched
    singles = [LocalizeEnv(map=m, **kwargs) for m in maps]
    seeds = iter(range(100, 200))
    first = [next(seeds) for _ in maps]
    obs, infos = vec.reset_envs(range(4), first)
    for i, (single, s) in enumerate(zip(singles, first, strict=True)):
        o, info = single.reset(seed=s)
        assert np.array_equal(obs[i], o)
        _same_info(infos[i], info)
    active, last = [0, 1, 2, 3], np.zeros(4, dtype=np.int64)
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(150):
        step_now = [i for i in active if rng.random() < 0.8 or t == 0]  # some envs wait
        if not step_now:
            continue
        actions = ((rng.random(len(step_now)) < 0.1) & (last[step_now] != 1)).astype(np.int64)
        out = vec.step_envs(step_now, actions)
        for k, (i, a) in enumerate(zip(step_now, actions.tolist(), strict=True)):
            o, r, term, trunc, info = singles[i].step(a)
            assert np.array_equal(out[0][k], o) and out[1][k] == r
            assert out[2][k] == term and out[3][k] == trunc
            _same_info(out[4][k], info)
            last[i] = a
            if term or trunc:
                ended += 1
                with pytest.raises(UwlocError, match="finished episode"):
                    vec.step_envs([i], [0])
                s = next(seeds)
                o_new, info_new = vec.reset_envs([i], [s])
                o, info = singles[i].reset(seed=s)
                assert np.array_equal(o_new[0], o)
                _same_info(info_new[0], info)
                last[i] = 0
    assert ended >= 8
    assert len(vec.envs[1]._bindings) > 1  # the family's env changed member maps


def test_explicit_interface_errors_are_clear():
    vec = LocalizeVectorEnv(num_envs=2, map="train", n_particles=40)
    with pytest.raises(UwlocError, match="2 seeds for 1 envs"):
        vec.reset_envs([0], [1, 2])
    with pytest.raises(UwlocError, match="distinct"):
        vec.reset_envs([1, 1], [1, 2])
    with pytest.raises(UwlocError, match=r"in \[0, 2\)"):
        vec.reset_envs([2], [1])
    vec.reset_envs([0, 1], [1, 2], options=[None, None])
    with pytest.raises(UwlocError, match="expected 1 actions"):
        vec.step_envs([0], [0, 1])
    with pytest.raises(UwlocError, match="non-empty list"):
        LocalizeVectorEnv.of([])


@pytest.mark.parametrize("max_steps", [None, 12])
def test_collection_on_the_vector_env_matches_envs_one_by_one(max_steps):
    """``uwloc.rl.collect.collect`` through the vector env (envs on different maps) gives
    the episodes of the same envs stepped one by one: same seeds to the same slots, same
    draws from the policy's generator, episodes cut at ``max_steps`` included."""
    from uwloc.planners.rl_policy import shipped_policy_path
    from uwloc.rl.checkpoint import load_policy
    from uwloc.rl.collect import EnvList, collect

    policy, _, _ = load_policy(shipped_policy_path("riskrl"))
    maps = ["train", "gen:0-3", "gen:0-3"]

    def run(batch):
        envs = [LocalizeEnv(map=m, n_particles=40, max_steps=40) for m in maps]
        return collect(batch(envs), list(range(50, 57)), policy,
                       np.arange(7) % 3 == 0, np.random.default_rng(3), max_steps=max_steps,
                       budgets=np.linspace(0.1, 0.4, 7))

    a, b = run(EnvList), run(LocalizeVectorEnv.of)
    assert len(a) == 7
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.actions, y.actions) and np.array_equal(x.features, y.features)
        assert np.array_equal(x.rewards, y.rewards) and np.array_equal(x.costs, y.costs)
        assert (x.terminated, x.success, x.floor0, x.ledger, x.budget) == (
            y.terminated, y.success, y.floor0, y.ledger, y.budget)
    if max_steps is not None:
        assert max(e.length for e in a) == max_steps


def test_a_training_run_on_the_vector_env_is_the_run_on_envs_one_by_one(tmp_path):
    """``Trainer(batch=LocalizeVectorEnv.of)`` (what ``uwloc train`` passes): the slots on
    ``train`` and a family, screenings and the final selection on validation maps; every
    metrics file and the trained actor equal those of the same run on ``EnvList``."""
    import csv

    import torch
    from toy import toy_config  # tests/toy.py

    from uwloc.rl.collect import EnvList
    from uwloc.rl.trainer import Trainer

    config = toy_config(**{"env": {"n_particles": 40, "max_steps": 60},
                           "train.maps": ["train", "gen:0-3"], "selection.maps": ["gen:1000-1001"],
                           "train.steps": 400, "train.warmup_episodes": 4,
                           "train.eval_every_steps": 100, "train.eval_episodes": 4,
                           "selection.final_episodes": 4, "selection.confirm_episodes": 4,
                           "selection.pool": 2, "selection.budgets": [0.2, 0.4]})

    def factory(map_name=None):
        return LocalizeEnv(**{**config.env, **({"map": map_name} if map_name else {})})

    def run(name, batch):
        trainer = Trainer(config, factory, tmp_path / name, progress=False, batch=batch)
        trainer.train()
        files = {}
        for f in ("episodes.csv", "updates.csv", "evals.csv", "selection.csv"):
            rows = list(csv.DictReader(open(tmp_path / name / f)))
            files[f] = [{k: v for k, v in r.items() if k not in ("wall_time", "update_ms")}
                        for r in rows]
        return files, trainer.agent.actor.state_dict()

    (a, actor_a), (b, actor_b) = run("list", EnvList), run("vector", LocalizeVectorEnv.of)
    assert a == b
    assert len(a["evals.csv"]) >= 2 and a["selection.csv"]
    assert all(torch.equal(actor_a[k], actor_b[k]) for k in actor_a)
