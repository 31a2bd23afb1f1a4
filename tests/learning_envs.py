"""A reduced point maze for the learning regression test (``tests/test_learning.py``).

``SMALL_U_MAZE`` is PointMazeU-v0 at half size: the same robot (gymnasium-robotics' force-driven ball, 4
simulator steps per env step), the same U map and the project's ``GoalMazeEnv``, but cells of 2 instead of 4.
Start (0, 0) and evaluation goal (0, 4) lie at the two ends of a corridor that bends around the wall
x in [-1, 3], y in [1, 3]: about 12 units of path (some 40 steps of the ball) instead of 24, and the straight
line to the goal runs into the wall. The success radius is PointMazeU's 2.5 halved. Two settings differ from
a plain halving:

- training goals are drawn from the free corridor (``"free"``), not from the whole box, a third of which is
  wall;
- an episode that has reached the goal ends at the next multiple of 10 steps (``termination_period=10``, as
  the project's W and bottleneck mazes do), so the task asks to reach the goal, not to park inside it.

The spec is neither added to ``TASKS`` nor registered with gymnasium.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any
from unittest import mock

import gymnasium as gym

from sb3_hrl.envs import TASKS, GoalMazeEnv, MazeSpec, Task
from sb3_hrl.envs.tasks import U_MAZE

SMALL_U_MAZE = replace(
    TASKS["PointMazeU-v0"].env,
    scale=2.0,
    eval_goal=(0.0, 4.0),
    goal_low=(-1.0, -1.0),
    goal_high=(5.0, 5.0),
    train_goals="free",
    success_radius=1.25,
    termination_period=10,
)
"""Half-size PointMazeU: start (0, 0), evaluation goal (0, 4) behind the wall at y in [1, 3], x < 3."""

assert SMALL_U_MAZE.maze_map == U_MAZE and SMALL_U_MAZE.robot == "point"

MAX_EPISODE_STEPS = 100
"""A fifth of PointMazeU's 500: 2.5 times the steps of a good path."""

_TASK_ID = "SmallPointMazeU-test"


def make_small_maze(
    evaluate: bool = False, max_episode_steps: int = MAX_EPISODE_STEPS, spec: MazeSpec = SMALL_U_MAZE, **kwargs: Any
) -> gym.Env:
    """The reduced maze (or another maze ``spec``) in gymnasium's ``TimeLimit``.

    ``GoalMazeEnv`` takes a task id and reads its spec from ``TASKS`` when it is built, so the entry is there
    only while the constructor runs (``mock.patch.dict`` restores the table on exit); the env keeps the spec.

    :param evaluate: Every reset uses the evaluation goal (0, 4) instead of drawing one.
    :param kwargs: Passed to ``GoalMazeEnv`` (``reward_type``, ``xy_noise_sigma``...).
    """
    task = Task(env=spec, max_episode_steps=max_episode_steps, n_timesteps=0)
    with mock.patch.dict(TASKS, {_TASK_ID: task}):
        env = GoalMazeEnv(_TASK_ID, evaluate=evaluate, **kwargs)
    return gym.wrappers.TimeLimit(env, max_episode_steps=max_episode_steps)
