"""One env construction: ``sb3_hrl.make_env`` and ``HierarchicalTD3`` on an id build what ``rl_zoo3.train`` builds."""

from __future__ import annotations

import argparse
import warnings

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import VecEnv

from sb3_hrl import HierarchicalTD3, make_env

HYPERPARAMS = "hyperparams/hiro.yml"


def zoo_env(env_id: str, eval_env: bool = False) -> VecEnv:
    """The training (or evaluation) env of ``rl_zoo3.train --algo hier_td3 --env <env_id> -conf hiro.yml``."""
    from pathlib import Path

    from rl_zoo3.exp_manager import ExperimentManager

    config = str(Path(__file__).resolve().parents[1] / HYPERPARAMS)
    manager = ExperimentManager(argparse.Namespace(), "hier_td3", env_id, "logs", config=config, verbose=0)
    hyperparams, _ = manager.read_hyperparameters()
    _, manager.env_wrapper, _, _ = manager._preprocess_hyperparams(hyperparams)
    return manager.create_envs(1, eval_env=eval_env, no_log=True)


def wrappers(env: gym.Env) -> list[str]:
    """The env's wrapper classes, outermost first, down to the env itself."""
    names = []
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    return [*names, type(env).__name__]


@pytest.mark.parametrize("env_id", ["PointMaze_UMaze-v3", "PointMaze_Open-v3", "AntMazeU-v0", "FetchReach-v4"])
def test_python_builds_the_env_the_zoo_builds(env_id: str) -> None:
    ours, zoo = make_env(env_id, seed=0), zoo_env(env_id)
    assert ours.observation_space == zoo.observation_space and ours.action_space == zoo.action_space
    assert wrappers(ours.envs[0]) == wrappers(zoo.envs[0])
    assert ours.envs[0].spec.kwargs == zoo.envs[0].spec.kwargs


def test_the_stock_mazes_get_the_success_key_and_the_clock() -> None:
    chain = wrappers(make_env("PointMaze_Medium-v3").envs[0])
    assert [name for name in chain if not name.startswith("_")][:3] == ["TimeFeatureWrapper", "SuccessInfoWrapper", "Monitor"]
    assert make_env("PointMaze_Medium-v3").observation_space["observation"].shape == (5,)  # 4 + the time feature
    assert wrappers(make_env("FetchReach-v4").envs[0])[0] == "Monitor"  # no wrapper on Fetch, as its zoo block
    assert make_env("PointMazeU-v0", n_envs=2).num_envs == 2


def test_an_id_trains_on_the_zoo_env_and_logs_the_success_rate() -> None:
    model = HierarchicalTD3(
        "MultiInputPolicy", "PointMaze_UMaze-v3", "hiro", seed=0, learning_starts=50, batch_size=16, high_batch_size=16,
        buffer_size=1000, high_buffer_size=1000, policy_kwargs=dict(net_arch=[16]),
    )  # fmt: skip
    assert wrappers(model.env.envs[0]) == wrappers(zoo_env("PointMaze_UMaze-v3").envs[0])
    model.learn(310)  # one 300-step episode
    assert len(model.ep_success_buffer) == 1  # SB3 logs rollout/success_rate from it


def test_an_env_without_its_tasks_wrappers_is_named() -> None:
    with pytest.warns(UserWarning, match=r"lacks \['sb3_hrl.envs.wrappers.SuccessInfoWrapper', .*TimeFeatureWrapper'\]") as caught:
        HierarchicalTD3("MultiInputPolicy", gym.make("PointMaze_UMaze-v3"), "hiro", buffer_size=10, high_buffer_size=10)
    assert caught[0].filename == __file__  # the caller's line
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        for env in (make_env("PointMaze_UMaze-v3"), gym.make("FetchReach-v4")):  # its wrappers; a task with none
            HierarchicalTD3("MultiInputPolicy", env, "hiro", buffer_size=10, high_buffer_size=10)
