"""The scale rules of sb3_hrl.envs.scale against the papers' per-task values, and on gymnasium-robotics' envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_hrl.envs import TASKS, MazeSpec
from sb3_hrl.envs.scale import GoalScale, UnknownScaleError, goal_scale, scaled_settings
from goal_envs import PlaneGoalEnv

MAZES = [env_id for env_id, task in TASKS.items() if isinstance(task.env, MazeSpec)]
LENGTHS = (
    "subgoal_range", "high_noise_sigma", "landmark_shift", "soft_relabel_shift", "novelty_close_threshold",
    "landmark_clip_value", "landmark_goal_threshold",
)  # fmt: skip


def derived(env_id: str) -> dict:
    task = TASKS[env_id]
    scale = GoalScale(True, cell=task.env.scale)
    return scaled_settings(scale, task.hyperparams.low_reward_scale, task.hyperparams.gamma)


@pytest.mark.parametrize("env_id", ["PointMazeU-v0", "AntMazeU-v0", "AntMazeUDense-v0", "AntMazeStochasticU-v0"])
def test_the_rule_is_the_papers_values_on_the_u_maze(env_id: str) -> None:
    table, rule = TASKS[env_id].hyperparams, derived(env_id)
    for name in LENGTHS:
        assert rule[name] == pytest.approx(getattr(table, name)), name
    assert rule["adjacency_margins"] == pytest.approx(table.adjacency_margins)


@pytest.mark.parametrize("env_id", MAZES)
def test_the_rule_is_within_a_factor_of_two_of_the_papers_values_on_every_maze(env_id: str) -> None:
    """The papers kept the U maze's numbers on the W maze (cells of 2) and the large U (cells of 8)."""
    table, rule = TASKS[env_id].hyperparams, derived(env_id)
    for name in LENGTHS:
        ratio = rule[name] / getattr(table, name)
        assert 0.5 <= ratio <= 2.0, (name, rule[name], getattr(table, name))
    assert 0.5 <= rule["adjacency_margins"][0] / table.adjacency_margins[0] <= 2.0


def test_gymnasium_robotics_mazes_are_read_from_their_cell() -> None:
    assert goal_scale(gym.make("PointMaze_Medium-v3")).cell == 1.0
    ant = scaled_settings(goal_scale(gym.make("AntMaze_UMaze-v5")))
    assert ant["subgoal_range"] == 10.0 and ant["landmark_clip_value"] == -38.0  # the U maze's cell of 4
    ours = goal_scale(gym.make("AntMazeW-v0"))  # sb3-hrl's mazes expose their spec's cell
    assert ours.cell == 2.0


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4", "FetchReach-v4"])
def test_the_fetch_box_holds_every_sampled_goal_and_object(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    scale = goal_scale(env, subgoal_freq=5)
    assert not scale.relative
    for seed in range(30):
        observation, _ = env.reset(seed=seed)
        for point in (observation["desired_goal"], observation["achieved_goal"]):
            assert np.all(scale.low <= point) and np.all(point <= scale.high), (seed, point)
    settings = scaled_settings(scale)
    assert np.allclose(np.array(settings["subgoal_centre"]) - settings["subgoal_range"], scale.low, atol=1e-3)


def test_a_bounded_box_sets_the_cell_and_an_unbounded_one_asks_for_the_range() -> None:
    assert goal_scale(PlaneGoalEnv()).cell == pytest.approx(10.0 / 3)
    with pytest.raises(UnknownScaleError, match="Pass subgoal_range=R"):
        goal_scale(PlaneGoalEnv(bounded_goals=False))
    assert goal_scale(PlaneGoalEnv(bounded_goals=False), subgoal_range=5.0).cell == pytest.approx(2.0)


def test_absolute_subgoals_take_the_goal_space_or_the_callers_box() -> None:
    bounded = goal_scale(PlaneGoalEnv(), relative=False)  # the +-5 goal space itself, not 2.5 cells of 10/3
    assert not bounded.relative and np.array_equal(bounded.low, [-5, -5]) and np.array_equal(bounded.high, [5, 5])
    given = goal_scale(PlaneGoalEnv(bounded_goals=False), subgoal_range=[1.0, 2.0], relative=False, subgoal_centre=[3, 0])
    assert np.array_equal(given.low, [2, -2]) and np.array_equal(given.high, [4, 2])
    with pytest.raises(UnknownScaleError, match="absolute subgoals.*subgoal_centre"):
        goal_scale(PlaneGoalEnv(bounded_goals=False), relative=False)
    # Relative subgoals asked for on Fetch: L is a third of the widest side of its box.
    fetch = gym.make("FetchReach-v4")
    assert goal_scale(fetch, 5, relative=True).cell == pytest.approx(0.8 / 3)


def test_hand_envs_ask_for_the_range() -> None:
    with pytest.raises(UnknownScaleError, match="unbounded.*Pass subgoal_range=R"):
        goal_scale(gym.make("HandReach-v3"))
