"""The env as the ecosystem's own clients use it: Stable-Baselines3, gymnasium's checker,
rendering and video recording, keyword errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import uwloc
from uwloc.errors import UwlocError
from uwloc.sim.env import LOCALIZE, MOVE, LocalizeEnv


def test_unknown_keywords_are_type_errors_naming_the_field():
    with pytest.raises(TypeError, match=r"unknown field.*render_mod\b"):
        LocalizeEnv(map="train", render_mod="rgb_array")
    with pytest.raises(UwlocError, match="bogus"):
        gym.make(uwloc.ENV_ID, bogus=1)
    with pytest.raises(UwlocError, match="render_mode must be one of"):
        LocalizeEnv(map="train", render_mode="ascii")


def test_render_mode_none_and_metadata():
    env = gym.make(uwloc.ENV_ID, render_mode=None)
    assert env.unwrapped.render_mode is None
    assert set(env.metadata["render_modes"]) == {"rgb_array", "human"}
    assert env.metadata["render_fps"] > 0


def test_rgb_array_is_a_top_down_picture_of_the_episode():
    env = LocalizeEnv(map="train", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] % 16 == 0 and first.shape[1] % 16 == 0
    assert len(np.unique(first.reshape(-1, 3), axis=0)) >= 4  # rock, water, path, markers
    env.step(MOVE)
    env.step(LOCALIZE)
    second = env.render()
    assert second.shape == first.shape and not np.array_equal(first, second)
    fix = np.array([255, 120, 40], dtype=np.uint8)
    assert (second == fix).all(axis=-1).any()  # the fix so far is drawn


def test_human_mode_without_a_display_warns_and_goes_on(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = LocalizeEnv(map="train", render_mode="human")
    with pytest.warns(UserWarning, match="no display"):
        env.reset(seed=0)
    env.step(MOVE)
    env.close()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gymnasium_and_sb3_checkers_pass_with_rendering():
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    gym_check_env(gym.make(uwloc.ENV_ID, map="train", render_mode="rgb_array").unwrapped)
    sb3_env_checker.check_env(LocalizeEnv(map="train", render_mode="rgb_array"), warn=True)


def test_sb3_ppo_trains_through_make_vec_env(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    venv = make_vec_env(uwloc.ENV_ID, n_envs=2, env_kwargs={"map": "train"}, seed=0)
    model = sb3.PPO("MlpPolicy", venv, n_steps=256, batch_size=128, n_epochs=2, seed=0,
                    device="cpu")
    model.set_logger(configure(str(tmp_path), []))  # else SB3 leaves a folder in /tmp
    model.learn(2048)
    assert model.num_timesteps >= 2048
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2,)
    venv.close()


def test_record_video_writes_frames(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs moviepy to write files")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make(uwloc.ENV_ID, map="train", render_mode="rgb_array",
                               max_steps=20), str(tmp_path / "videos"),
                      episode_trigger=lambda _: True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(MOVE)
        done = terminated or truncated
    env.close()
    assert list((tmp_path / "videos").glob("*.mp4"))
