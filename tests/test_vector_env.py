"""The native vector env: the episodes of N single envs, gymnasium 1.x autoreset and infos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uwloc
from uwloc.errors import UwlocError
from uwloc.sim.vector_env import LocalizeVectorEnv


def _make(mode: str, n: int, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(uwloc.ENV_ID, num_envs=n, vectorization_mode=mode, map="train",
                        n_particles=40, **kwargs)


def test_same_episodes_as_single_envs_with_autoreset():
    native, sync = _make("vector_entry_point", 3, max_steps=25), _make("sync", 3, max_steps=25)
    assert isinstance(native.unwrapped, LocalizeVectorEnv)
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    a, ia = native.reset(seed=5)
    b, ib = sync.reset(seed=5)
    assert np.array_equal(a, b) and np.array_equal(ia["true_pose"], ib["true_pose"])
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(120):
        actions = (rng.random(3) < 0.2).astype(np.int64)
        out_a, out_b = native.step(actions), sync.step(actions)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert np.array_equal(x, y)
        ia, ib = out_a[4], out_b[4]
        assert set(ia) == set(ib)
        for key in ia:
            assert np.array_equal(ia[key], ib[key]), key
        ends += int((out_a[2] | out_a[3]).sum())
    assert ends >= 3  # autoresets happened
    native.close()
    sync.close()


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
