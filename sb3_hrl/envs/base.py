"""What every task shares: the goal-env interface, goals, success, rewards and episode ends."""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from sb3_hrl.envs.tasks import TASKS, GoalSpec

SpecT = TypeVar("SpecT", bound=GoalSpec)
SimT = TypeVar("SimT")


def build_from_edited_model(
    source: str | Path, edit: Callable[[ET.Element], None], build: Callable[[str], SimT]
) -> SimT:
    """
    Build a simulator from an edited copy of a MuJoCo model file, deleting the copy once it is loaded.

    MuJoCo and gymnasium load models from a path, so the edited XML has to exist as a file while ``build``
    runs; nothing of it is read afterwards.

    :param source: The model file to start from (one that gymnasium or gymnasium-robotics ships).
    :param edit: Changes the parsed ``<mujoco>`` element in place.
    :param build: Builds the simulator from the path of the edited file.
    :return: What ``build`` returned.
    """
    tree = ET.parse(source)
    edit(tree.getroot())
    handle, path = tempfile.mkstemp(prefix="sb3_hrl_", suffix=".xml")
    try:
        with os.fdopen(handle, "wb") as file:
            tree.write(file)
        return build(path)
    finally:
        os.remove(path)


class GoalTaskEnv(gym.Env, Generic[SpecT]):
    """
    Base of the tasks of ``TASKS``: a gymnasium-robotics style goal env.

    Observations are ``{"observation", "achieved_goal", "desired_goal"}``; ``info["is_success"]`` is set at
    every reset and step; ``compute_reward`` is batched over leading axes, so that ``HerReplayBuffer`` can
    relabel goals. Every random number comes from ``self.np_random``, which ``reset(seed=...)`` seeds.
    Subclasses build the simulator and implement the ``_`` hooks.

    :param task: Id of the task in ``TASKS``.
    :param spec_type: The spec class this env implements; another task's id is refused.
    :param evaluate: Whether resets use the task's evaluation goal (the zoo passes True to evaluation envs).
        Tasks whose evaluation goals are drawn like training goals accept it and ignore it.
    :param reward_type: ``"sparse"`` or ``"dense"``; defaults to the task's.
    :param render_mode: Passed to the simulator (``"rgb_array"``, ``"depth_array"`` or ``"human"``).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"]}

    def __init__(
        self,
        task: str,
        spec_type: type[SpecT],
        evaluate: bool = False,
        reward_type: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"Unknown task {task!r}, expected one of {sorted(TASKS)}")
        spec = TASKS[task].env
        if not isinstance(spec, spec_type):
            raise ValueError(
                f"{task!r} is a {type(spec).__name__} task, which {type(self).__name__} does not build: "
                f"use gym.make({task!r})"
            )
        self.task_id = task
        self.task: SpecT = spec
        self.evaluate = evaluate
        self.reward_type = spec.reward_type if reward_type is None else reward_type
        if self.reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', not {self.reward_type!r}")
        self.render_mode = render_mode
        self._steps = 0
        self._reached = False

    def _goal_spaces(self, low: float | Sequence[float], high: float | Sequence[float]) -> spaces.Box:
        return spaces.Box(
            low=np.broadcast_to(np.asarray(low, dtype=np.float64), (self.task.goal_dim,)).copy(),
            high=np.broadcast_to(np.asarray(high, dtype=np.float64), (self.task.goal_dim,)).copy(),
            dtype=np.float64,
        )

    def _set_spaces(self, obs_dim: int, goal_space: spaces.Box, action_space: spaces.Box) -> None:
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64),
                "achieved_goal": goal_space,
                "desired_goal": goal_space,
            }
        )
        self.action_space = action_space

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """
        Start an episode.

        :param seed: Seeds this env's generator, which draws every random number of the task.
        :param options: ``{"goal": ...}`` sets the goal explicitly (its meaning and shape are the task's,
            see ``goal_shape``); otherwise it is drawn as the task says.
        :return: First observation and ``{"is_success": ...}``.
        """
        super().reset(seed=seed)
        goal = None
        if options is not None and "goal" in options:
            goal = np.asarray(options["goal"], dtype=np.float64)
            if goal.shape != self.goal_shape:
                raise ValueError(
                    f"options['goal'] of {self.task_id} must have shape {self.goal_shape}, got {goal.shape}"
                )
        self._steps = 0
        self._reached = False
        self._reset_task(goal)
        obs = self._get_obs()
        return obs, {"is_success": self._is_success(obs)}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Advance the simulator by one env step; terminates only where the task's ``termination_period`` says so."""
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        self._simulate(action)
        obs = self._get_obs()
        success = self._is_success(obs)
        self._steps += 1
        self._reached |= success
        period = self.task.termination_period
        terminated = period is not None and self._reached and self._steps % period == 0
        info: dict[str, Any] = {"is_success": success}
        if self.task.action_cost:
            norm = float(np.sum(np.square(action))) if self.task.action_cost_squared else float(np.linalg.norm(action))
            info["action_cost"] = self.task.action_cost * norm
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, terminated, False, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """
        Reward of reaching ``achieved_goal`` when aiming at ``desired_goal``, batched over leading axes.

        :param achieved_goal: Achieved goals, shape ``(..., goal_dim)``.
        :param desired_goal: Desired goals, shape ``(..., goal_dim)``.
        :param info: The step's info dict, or a sequence of them (one per leading entry, as
            ``HerReplayBuffer`` passes them); their ``"action_cost"`` is subtracted. Empty dicts charge nothing.
        :return: Rewards, shape ``(...)``.
        """
        distance = self._distance(achieved_goal, desired_goal)
        reward = -distance if self.reward_type == "dense" else np.where(distance > self.task.success_radius, -1.0, 0.0)
        if isinstance(info, dict):
            cost = np.asarray(info.get("action_cost", 0.0))
        else:
            cost = np.array([entry.get("action_cost", 0.0) for entry in np.ravel(info)]).reshape(reward.shape)
        return reward - cost

    def _distance(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        k = self.task.success_dims
        return np.linalg.norm(np.asarray(achieved_goal)[..., :k] - np.asarray(desired_goal)[..., :k], axis=-1)

    def _is_success(self, obs: dict[str, np.ndarray]) -> bool:
        return bool(self._distance(obs["achieved_goal"], obs["desired_goal"]) <= self.task.success_radius)

    @property
    def goal_shape(self) -> tuple[int, ...]:
        """Shape of ``reset(options={"goal": ...})`` and of ``goal``: one entry per goal dimension of success."""
        return (self.task.success_dims,)

    @property
    def goal(self) -> np.ndarray:
        """The current goal, in the units of ``reset(options={"goal": ...})``."""
        raise NotImplementedError

    @property
    def model(self) -> mujoco.MjModel:
        """The simulator's MuJoCo model (for custom rendering)."""
        raise NotImplementedError

    @property
    def data(self) -> mujoco.MjData:
        """The simulator's MuJoCo data."""
        raise NotImplementedError

    def overview_camera(self) -> mujoco.MjvCamera:
        """A free camera that shows the whole task (``python -m sb3_hrl.plot task`` renders with it)."""
        raise NotImplementedError

    def _reset_task(self, goal: np.ndarray | None) -> None:
        """Put the simulator in its start state and set the goal (``goal`` if given, else drawn)."""
        raise NotImplementedError

    def _simulate(self, action: np.ndarray) -> None:
        """Advance the simulator by one env step with ``action`` (already clipped to the action space)."""
        raise NotImplementedError

    def _get_obs(self) -> dict[str, np.ndarray]:
        raise NotImplementedError


def free_camera(lookat: Sequence[float], distance: float, azimuth: float, elevation: float) -> mujoco.MjvCamera:
    """A MuJoCo free camera looking at ``lookat`` from ``distance``, angles in degrees."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance = distance
    camera.azimuth = azimuth
    camera.elevation = elevation
    return camera
