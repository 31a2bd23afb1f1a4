"""gymnasium-robotics' Fetch push and pick-and-place with the goals of the GCMR code."""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium_robotics.envs.fetch.fetch_env import DEFAULT_CAMERA_CONFIG, MujocoFetchEnv
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv

from sb3_hrl.envs.base import GoalTaskEnv, free_camera
from sb3_hrl.envs.tasks import FetchSpec

_SIMULATORS: dict[str, type[MujocoFetchEnv]] = {
    "push": MujocoFetchPushEnv,
    "pick_and_place": MujocoFetchPickAndPlaceEnv,
}


class GoalFetchEnv(GoalTaskEnv[FetchSpec]):
    """
    Fetch push / pick-and-place (``FetchSpec``) with ``achieved_goal = [object, gripper]``.

    ``observation`` is the reference's: ``[achieved_goal, the 25 gymnasium-robotics observations]`` (the
    reference also normalises the 25 with running statistics; here they are raw). The goal is the
    object's target (x, y for push, x, y, z for pick-and-place), task frame; gymnasium-robotics draws the
    object's start and the target with this env's generator, at evaluation too. The simulator's own reward
    and time limit are not used: the registration gives 100-step episodes.

    :param task: Id of a Fetch task in ``TASKS``, e.g. ``"FetchPushGoal-v0"``.
    :param evaluate: Accepted for the zoo's evaluation envs; evaluation targets are drawn like training ones.
    :param reward_type: ``"sparse"`` or ``"dense"``; defaults to the task's.
    :param render_mode: Passed to the simulator.
    """

    def __init__(
        self, task: str, evaluate: bool = False, reward_type: str | None = None, render_mode: str | None = None
    ) -> None:
        super().__init__(task, FetchSpec, evaluate=evaluate, reward_type=reward_type, render_mode=render_mode)
        self._sim = _SIMULATORS[self.task.variant](render_mode=render_mode)
        self._origin = np.array(self.task.frame_origin)
        self._k = self.task.object_dims
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self._sim.dt))}
        self._set_spaces(
            obs_dim=self.task.goal_dim + self._sim.observation_space["observation"].shape[0],
            goal_space=self._goal_spaces(-np.inf, np.inf),
            action_space=self._sim.action_space,
        )

    @property
    def goal(self) -> np.ndarray:
        """The object's target, task frame."""
        return self._sim.goal[: self._k] - self._origin[: self._k]

    @property
    def model(self) -> mujoco.MjModel:
        return self._sim.model

    @property
    def data(self) -> mujoco.MjData:
        return self._sim.data

    def _reset_task(self, goal: np.ndarray | None) -> None:
        # The simulator draws the object's start and the target from this env's seeded generator.
        self._sim.np_random = self.np_random
        self._sim.reset()
        if goal is not None:
            target = self._sim.goal.copy()
            target[: self._k] = goal + self._origin[: self._k]
            self._sim.goal = target
        self._sim._render_callback()  # moves the target marker to the goal

    def _simulate(self, action: np.ndarray) -> None:
        self._sim.step(action)

    def _get_obs(self) -> dict[str, np.ndarray]:
        raw = self._sim._get_obs()
        gripper, obj = raw["observation"][:3], raw["achieved_goal"]
        achieved = np.concatenate([obj[: self._k] - self._origin[: self._k], gripper - self._origin])
        return {
            "observation": np.concatenate([achieved, raw["observation"]]),
            "achieved_goal": achieved,
            "desired_goal": np.concatenate([self._sim.goal[: self._k] - self._origin[: self._k], obj - self._origin]),
        }

    def overview_camera(self) -> mujoco.MjvCamera:
        """gymnasium-robotics' Fetch camera."""
        return free_camera(
            DEFAULT_CAMERA_CONFIG["lookat"],
            distance=DEFAULT_CAMERA_CONFIG["distance"],
            azimuth=DEFAULT_CAMERA_CONFIG["azimuth"],
            elevation=DEFAULT_CAMERA_CONFIG["elevation"],
        )

    def render(self) -> np.ndarray | None:
        return self._sim.render()

    def close(self) -> None:
        self._sim.close()
