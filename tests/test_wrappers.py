"""The time-feature wrapper the presets use: sb3-contrib's values, the wrapped env's space left alone."""

import warnings

import gymnasium as gym
import numpy as np
from sb3_contrib.common.wrappers import TimeFeatureWrapper as ContribTimeFeatureWrapper

import sb3_hrl  # noqa: F401  (registers the tasks)
from sb3_hrl.envs.wrappers import TimeFeatureWrapper


def test_the_time_feature_leaves_the_inner_space_and_matches_sb3_contrib() -> None:
    inner = gym.make("PointMazeU-v0")
    inner_space = inner.observation_space["observation"].shape
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker inside the env would warn on a widened inner space
        env = TimeFeatureWrapper(inner)
        obs, _ = env.reset(seed=0)
        step = env.step(env.action_space.sample())[0]
    assert inner.observation_space["observation"].shape == inner_space
    assert env.observation_space["observation"].shape == (inner_space[0] + 1,)
    assert env.observation_space.contains(obs) and env.observation_space.contains(step)
    reference = ContribTimeFeatureWrapper(gym.make("PointMazeU-v0", disable_env_checker=True))
    expected, _ = reference.reset(seed=0)
    for key in obs:
        np.testing.assert_array_equal(obs[key], expected[key])
