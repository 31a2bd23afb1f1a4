"""HIRO-style goal mazes: gymnasium-robotics' point or gymnasium's ant among walls generated from the task's spec."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium_robotics.envs.maze.point import PointEnv

from sb3_hrl.envs.base import GoalTaskEnv, build_from_edited_model, free_camera
from sb3_hrl.envs.tasks import WALL, MazeSpec


@dataclass(frozen=True)
class _Robot:
    """
    How a maze robot is built, as gymnasium-robotics builds its PointMaze / AntMaze.

    :param model: The robot's model file, which the walls are added to.
    :param build: Builds the simulator from the path of the model with walls.
    :param wall_height: Height of the walls (gymnasium-robotics: 0.5 x its native cell size of 1 or 4).
    :param marker_radius: Radius of the goal marker.
    :param timestep: Simulator timestep to write into the model; ``None`` keeps the model's.
    :param motor_gear: Gear to write into every motor of the model (the torque at full action); ``None`` keeps
        the model's.
    """

    model: Path
    build: Callable[[str, str | None], MujocoEnv]
    wall_height: float
    marker_radius: float
    timestep: float | None = None
    motor_gear: float | None = None


_ROBOTS = {
    "point": _Robot(
        model=Path(sys.modules[PointEnv.__module__].__file__).parent.parent / "assets" / "point" / "point.xml",
        build=lambda path, render_mode: PointEnv(xml_file=path, render_mode=render_mode),
        wall_height=0.5,
        marker_radius=0.2,
    ),
    "ant": _Robot(
        model=Path(sys.modules[AntEnv.__module__].__file__).parent / "assets" / "ant.xml",
        build=lambda path, render_mode: AntEnv(
            xml_file=path,
            exclude_current_positions_from_observation=False,
            reset_noise_scale=0.0,
            include_cfrc_ext_in_observation=False,
            render_mode=render_mode,
        ),
        wall_height=2.0,
        marker_radius=0.8,
        # The HIRO-lineage ant (rllab's model: ctrlrange +-30 at gear 1, timestep 0.02, 5 frames = 0.1 s per
        # step). gymnasium's gear 150 gives 5x the torque: under uniform random actions its ant ends upside
        # down in every 500-step episode (75% of the steps), and a maze episode does not end when it flips.
        timestep=0.02,
        motor_gear=30.0,
    ),
}


def _edit_model(spec: MazeSpec, robot: _Robot) -> Callable[[ET.Element], None]:
    """An edit that sets the robot's timestep and motor gear and adds the maze's walls and the goal marker.

    Wall geoms are named ``block_{row}_{column}`` (one per wall cell) and ``wall_{k}`` (the extra walls), in the
    order of ``MazeSpec.walls()``; their size and placement follow gymnasium-robotics' maze builder.
    """

    def edit(root: ET.Element) -> None:
        if robot.timestep is not None:
            option = root.find("option")
            (ET.SubElement(root, "option") if option is None else option).set("timestep", f"{robot.timestep}")
        if robot.motor_gear is not None:
            for motor in root.iter("motor"):
                motor.set("gear", f"{robot.motor_gear}")
        worldbody = root.find("worldbody")
        cells = [(i, j) for i, row in enumerate(spec.maze_map) for j, cell in enumerate(row) if cell == WALL]
        names = [f"block_{i}_{j}" for i, j in cells] + [f"wall_{k}" for k in range(len(spec.extra_walls))]
        half_height = robot.wall_height / 2
        for name, rect in zip(names, spec.walls()):
            (x, y), (half_x, half_y) = rect.centre, rect.half_size
            ET.SubElement(
                worldbody,
                "geom",
                name=name,
                type="box",
                pos=f"{x} {y} {half_height}",
                size=f"{half_x} {half_y} {half_height}",
                material="",
                contype="1",
                conaffinity="1",
                rgba="0.7 0.5 0.3 1.0",
            )
        ET.SubElement(
            worldbody,
            "site",
            name="target",
            pos=f"0 0 {half_height}",
            size=f"{robot.marker_radius}",
            rgba="1 0 0 0.7",
            type="sphere",
        )

    return edit


class GoalMazeEnv(GoalTaskEnv[MazeSpec]):
    """
    Goal-conditioned maze task of the HIRO family (``MazeSpec``), in the paper's frame.

    The simulator is gymnasium-robotics' ``PointEnv`` or gymnasium's ``AntEnv`` (as in gymnasium-robotics'
    PointMaze and AntMaze) on a model with the task's walls, so walls need not follow a grid and cells may have
    any size. Reward, success and goals are computed here; the episode ends by the ``TimeLimit`` of the
    registration, or on success where the task's ``termination_period`` says so (the ant may flip over and
    stay flipped, as in the papers). The ``observation`` holds the robot state without its x, y (a
    hierarchical agent's low level must not see absolute position); x, y is the ``achieved_goal``.

    :param task: Id of a maze task in ``TASKS``, e.g. ``"AntMazeU-v0"``.
    :param evaluate: Whether every reset uses the task's fixed evaluation goal instead of drawing one.
    :param reward_type: ``"sparse"`` or ``"dense"``; defaults to the task's.
    :param xy_noise_sigma: Std of the Gaussian noise added to x, y after every step; defaults to the task's.
    :param random_action_prob: Probability of executing a uniformly random action instead of the agent's
        (HRAC's stochastic maze); defaults to the task's.
    :param render_mode: Passed to the simulator (``"rgb_array"``, ``"depth_array"`` or ``"human"``).
    """

    def __init__(
        self,
        task: str,
        evaluate: bool = False,
        reward_type: str | None = None,
        xy_noise_sigma: float | None = None,
        random_action_prob: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(task, MazeSpec, evaluate=evaluate, reward_type=reward_type, render_mode=render_mode)
        self.xy_noise_sigma = self.task.xy_noise_sigma if xy_noise_sigma is None else xy_noise_sigma
        self.random_action_prob = self.task.random_action_prob if random_action_prob is None else random_action_prob
        if self.xy_noise_sigma < 0:
            raise ValueError(f"xy_noise_sigma must be non-negative, got {self.xy_noise_sigma}")
        if not 0 <= self.random_action_prob <= 1:
            raise ValueError(f"random_action_prob must lie in [0, 1], got {self.random_action_prob}")
        robot = _ROBOTS[self.task.robot]
        self._robot = build_from_edited_model(
            robot.model, _edit_model(self.task, robot), lambda path: robot.build(path, render_mode)
        )
        self._target_site = self._robot.model.site("target").id
        self._walls = self.task.walls()
        self._start_cells = np.array(self.task.start_cells()).reshape(-1, 2)
        if self.task.start is None and len(self._start_cells) == 0:
            raise ValueError(f"{task} has start=None but no START cell in its map to draw a start from")
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / (self._robot.dt * self.task.frame_repeat)))}
        self._set_spaces(
            obs_dim=self._robot.model.nq + self._robot.model.nv - 2,
            goal_space=self._goal_spaces(self.task.goal_low, self.task.goal_high),
            action_space=self._robot.action_space,
        )
        self._goal = np.array(self.task.eval_goal, dtype=np.float64)

    @property
    def goal(self) -> np.ndarray:
        """The goal's x, y."""
        return self._goal.copy()

    @property
    def model(self) -> mujoco.MjModel:
        return self._robot.model

    @property
    def data(self) -> mujoco.MjData:
        return self._robot.data

    def _draw_goal(self) -> np.ndarray:
        if self.evaluate or self.task.train_goals == "eval":
            return np.array(self.task.eval_goal, dtype=np.float64)
        low, high = self.task.goal_low, self.task.goal_high
        if self.task.train_goals == "uniform":
            return self.np_random.uniform(low, high)
        for _ in range(10_000):
            goal = self.np_random.uniform(low, high)
            if not any(wall.contains(goal) for wall in self._walls):
                return goal
        raise ValueError(f"{self.task_id}: no free goal found in the box {low}..{high}; it lies inside the walls")

    def _reset_task(self, goal: np.ndarray | None) -> None:
        # The start is drawn first, so that a seed gives the same start whether or not the goal is given.
        if self.task.start is None:
            start = self._start_cells[self.np_random.integers(len(self._start_cells))]
        else:
            start = np.array(self.task.start)
        start = start + self.np_random.uniform(-self.task.start_noise, self.task.start_noise, size=2)
        self._goal = self._draw_goal() if goal is None else goal
        self._robot.model.site_pos[self._target_site][:2] = self._goal
        mujoco.mj_resetData(self._robot.model, self._robot.data)
        qpos = self._robot.init_qpos.copy()
        qpos[:2] = start
        # set_state runs MuJoCo's forward pass, which also places the moved goal marker
        self._robot.set_state(qpos, self._robot.init_qvel.copy())

    def _simulate(self, action: np.ndarray) -> None:
        if self.random_action_prob > 0 and self.np_random.random() < self.random_action_prob:
            action = self.np_random.uniform(self.action_space.low, self.action_space.high)
        for _ in range(self.task.frame_repeat):
            self._robot.step(action)
        if self.xy_noise_sigma > 0:
            qpos = self._robot.data.qpos.copy()
            qpos[:2] += self.np_random.normal(0.0, self.xy_noise_sigma, size=2)
            self._robot.set_state(qpos, self._robot.data.qvel.copy())

    def _get_obs(self) -> dict[str, np.ndarray]:
        qpos, qvel = self._robot.data.qpos, self._robot.data.qvel
        return {
            "observation": np.concatenate([qpos[2:], qvel]),
            "achieved_goal": qpos[:2].copy(),
            "desired_goal": self._goal.copy(),
        }

    def overview_camera(self) -> mujoco.MjvCamera:
        """Looks down on the whole maze from the side of its lower edge."""
        extent = self.task.extent()
        size = max(extent.x_max - extent.x_min, extent.y_max - extent.y_min)
        return free_camera((*extent.centre, 0.0), distance=1.45 * size, azimuth=90.0, elevation=-65.0)

    def render(self) -> np.ndarray | None:
        """Render the simulator; the goal marker follows the current goal."""
        return self._robot.render()

    def close(self) -> None:
        """Close the simulator and its renderer."""
        self._robot.close()
