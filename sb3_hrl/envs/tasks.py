"""Task table: every setting of every goal-conditioned task, keyed by its gymnasium id.

A :class:`Task` holds what the env is (a :class:`GoalSpec` of its kind: maze, reach, push or Fetch), its episode
length and the per-task values of ``HierarchicalTD3``'s arguments (:class:`Hyperparams`). The envs read the spec,
:mod:`sb3_hrl.presets` writes the zoo files of ``hyperparams/`` from the rest, so adding a task is one entry in
``TASKS``. Numbers come from the GCMR paper (appendix "Environment Details", Tables 1-3) and the authors' launch
scripts; where the rebuilt task cannot match the original, the field's comment says why.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, ClassVar, Literal, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec, load_env_creator

Map = tuple[tuple[int, ...], ...]
XY = tuple[float, float]
XYZ = tuple[float, float, float]

# Cell codes of a maze map.
FREE, WALL, START = 0, 1, 2


class Rect(NamedTuple):
    """An axis-aligned rectangle of the plane (a wall's footprint), in the task's frame."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    @property
    def centre(self) -> XY:
        return ((self.x_min + self.x_max) / 2, (self.y_min + self.y_max) / 2)

    @property
    def half_size(self) -> XY:
        return ((self.x_max - self.x_min) / 2, (self.y_max - self.y_min) / 2)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ``(..., 2)`` lies strictly inside the rectangle."""
        x, y = np.asarray(points)[..., 0], np.asarray(points)[..., 1]
        return (self.x_min < x) & (x < self.x_max) & (self.y_min < y) & (y < self.y_max)


@dataclass(frozen=True, kw_only=True)
class GoalSpec:
    """
    What every task shares: how reaching the goal is judged and rewarded.

    :param success_radius: A step is a success when the L2 distance between the first ``success_dims`` entries
        of ``achieved_goal`` and ``desired_goal`` is at most this.
    :param reward_type: ``"sparse"`` (-1 per step outside ``success_radius``, 0 inside) or ``"dense"`` (minus
        that distance).
    :param action_cost: Weight of the action penalty subtracted from every reward (0 disables it). The step
        reports it as ``info["action_cost"]``, so ``compute_reward`` charges it again on relabelled goals.
    :param action_cost_squared: The penalty is ``action_cost * ||a||^2`` (True) or ``action_cost * ||a||``.
    :param termination_period: ``None``: the episode only ends by its time limit. An integer ``k``: once the
        goal has been reached, the episode terminates at the next step count that is a multiple of ``k``
        (the reference's early stop, aligned with c so that no high-level segment is cut short).
    """

    entry_point: ClassVar[str]

    success_radius: float
    reward_type: Literal["sparse", "dense"] = "sparse"
    action_cost: float = 0.0
    action_cost_squared: bool = True
    termination_period: int | None = None

    @property
    def goal_dim(self) -> int:
        """Size of ``achieved_goal`` and ``desired_goal``."""
        raise NotImplementedError

    @property
    def success_dims(self) -> int:
        """How many leading goal dimensions success and reward are measured on."""
        return self.goal_dim


@dataclass(frozen=True, kw_only=True)
class MazeSpec(GoalSpec):
    """
    A HIRO-style maze for gymnasium-robotics' point or gymnasium's ant, built from wall boxes.

    Coordinates are the paper's (HIRO's ``maze_env``), and the simulator uses the same frame: cell ``(i, j)``
    of ``maze_map`` is centred at ``((j - origin_cell[1]) * scale, (i - origin_cell[0]) * scale)``, so y grows
    with ``i``. Achieved and desired goals are the robot's x, y.

    :param robot: ``"point"`` (gymnasium-robotics' force-driven ball) or ``"ant"`` (gymnasium's Ant model with the
        reference's torque and timestep).
    :param maze_map: Rows of the grid by increasing y: ``WALL`` (1), ``FREE`` (0), or ``START`` (2, a free
        cell that a random start may pick).
    :param scale: Side length of one grid cell.
    :param origin_cell: ``(row, column)`` of the cell centred at the origin.
    :param start: Start position before ``start_noise``; ``None`` draws the centre of a ``START`` cell.
    :param start_noise: Half-width of the uniform noise added to each start coordinate.
    :param eval_goal: Goal of evaluation episodes (``evaluate=True``).
    :param goal_low: Lower corner of the box that training goals are drawn from; also the lower bound of
        the ``achieved_goal`` / ``desired_goal`` spaces.
    :param goal_high: Upper corner of that box and bound.
    :param train_goals: ``"uniform"`` over the box (may land in walls, as in the reference), ``"free"``
        (uniform over the box outside every wall) or ``"eval"`` (always ``eval_goal``).
    :param extra_walls: Walls besides the grid's, e.g. thinner than a cell.
    :param frame_repeat: Simulator steps per env step, each with the same action. gymnasium-robotics' ball
        moves at most 0.05 per simulator step (speed clipped to 5, timestep 0.01); 4 of them give HIRO's point
        its per-step reach of 0.2, so a c = 10 segment can cover the 2 units the papers' subgoals need.
    :param xy_noise_sigma: Std of the Gaussian noise added to the robot's x, y after every step (the
        stochastic maze of the GCMR scripts).
    :param random_action_prob: Probability that a step executes a uniformly random action instead of the
        agent's (HRAC's stochastic maze).
    """

    entry_point: ClassVar[str] = "sb3_hrl.envs.mazes:GoalMazeEnv"

    robot: Literal["point", "ant"]
    maze_map: Map
    scale: float
    origin_cell: tuple[int, int]
    start: XY | None
    start_noise: float
    eval_goal: XY
    goal_low: XY
    goal_high: XY
    train_goals: Literal["uniform", "free", "eval"]
    extra_walls: tuple[Rect, ...] = ()
    frame_repeat: int = 1
    xy_noise_sigma: float = 0.0
    random_action_prob: float = 0.0

    @property
    def goal_dim(self) -> int:
        return 2

    def cell_centre(self, row: int, column: int) -> XY:
        return ((column - self.origin_cell[1]) * self.scale, (row - self.origin_cell[0]) * self.scale)

    def cell_rect(self, row: int, column: int) -> Rect:
        x, y = self.cell_centre(row, column)
        half = self.scale / 2
        return Rect(x - half, y - half, x + half, y + half)

    def walls(self) -> tuple[Rect, ...]:
        """Footprints of every wall: one box per wall cell, then the extra walls."""
        cells = tuple(
            self.cell_rect(i, j)
            for i, row in enumerate(self.maze_map)
            for j, cell in enumerate(row)
            if cell == WALL
        )
        return cells + self.extra_walls

    def start_cells(self) -> tuple[XY, ...]:
        """Centres of the ``START`` cells, from which a random start is drawn."""
        return tuple(
            self.cell_centre(i, j) for i, row in enumerate(self.maze_map) for j, cell in enumerate(row) if cell == START
        )

    def extent(self) -> Rect:
        """The rectangle the whole map covers, outer walls included."""
        first = self.cell_rect(0, 0)
        last = self.cell_rect(len(self.maze_map) - 1, len(self.maze_map[0]) - 1)
        return Rect(first.x_min, first.y_min, last.x_max, last.y_max)


@dataclass(frozen=True, kw_only=True)
class ReachSpec(GoalSpec):
    """
    Reacher3D rebuilt on gymnasium's Pusher model (the 7-DoF arm), object and goal puck removed.

    Goals are in the reference's frame: the reference arm's shoulder stands at (0, -0.188, 0), gymnasium's at
    (0, -0.6, 0), so positions are the simulator's minus ``frame_origin`` = (0, -0.412, 0) and the targets and
    the +-1 subgoal box sit where they sat relative to the shoulder. The end effector is the Pusher's
    ``tips_arm`` body.

    :param frame_origin: Simulator position of the task frame's origin.
    :param target_centre: Mean of the target, task frame.
    :param target_noise: Std of the Gaussian noise on each target coordinate (training and evaluation alike).
    :param frame_skip: Simulator steps (0.01 s) per env step.
    """

    entry_point: ClassVar[str] = "sb3_hrl.envs.arms:GoalReachEnv"

    frame_origin: XYZ
    target_centre: XYZ
    target_noise: float
    frame_skip: int

    @property
    def goal_dim(self) -> int:
        return 3


@dataclass(frozen=True, kw_only=True)
class PushSpec(GoalSpec):
    """
    The 7-DoF arm pushes a puck to a goal, on gymnasium's Pusher model (``pusher_v5.xml``: the reference's
    ``pusher.xml`` with a puck heavy enough for MuJoCo 3's contacts to move it).

    The achieved goal is the reference's ``[object - goal (x, y), tip - object (x, y, z)]`` and the desired
    goal is 0: the puck on the goal and the tip at the puck; success and reward use the first two entries.
    Positions are the simulator's (the reference used the same model). The goal is the model's goal body,
    (0.45, -0.05) unless ``reset(options={"goal": (x, y)})`` moves it.

    :param object_start: Mean displacement (x, y) of the puck from its body's model position.
    :param object_noise: Std of the Gaussian noise on each coordinate of that displacement.
    :param arm_velocity_noise: Half-width of the uniform noise on the arm's initial joint velocities.
    :param frame_skip: Simulator steps (0.01 s) per env step.
    """

    entry_point: ClassVar[str] = "sb3_hrl.envs.arms:GoalPushEnv"

    object_start: XY
    object_noise: float
    arm_velocity_noise: float
    frame_skip: int

    @property
    def goal_dim(self) -> int:
        return 5

    @property
    def success_dims(self) -> int:
        return 2


@dataclass(frozen=True, kw_only=True)
class FetchSpec(GoalSpec):
    """
    gymnasium-robotics' Fetch push / pick-and-place with the reference's goals.

    The achieved goal is ``[object, gripper]`` (object x, y for push, x, y, z for pick-and-place; gripper
    x, y, z), the desired goal ``[target, object]``: the object at the target and the gripper at the object.
    Success and reward use the object part. Positions are the simulator's minus ``frame_origin``, as in the
    reference, so that the +-0.8 subgoal box is centred on the table. Initial object and targets follow
    gymnasium-robotics' sampling, in training and evaluation.

    :param variant: ``"push"`` (``MujocoFetchPushEnv``) or ``"pick_and_place"`` (``MujocoFetchPickAndPlaceEnv``).
    :param frame_origin: Simulator position of the task frame's origin.
    """

    entry_point: ClassVar[str] = "sb3_hrl.envs.fetch:GoalFetchEnv"

    variant: Literal["push", "pick_and_place"]
    frame_origin: XYZ

    @property
    def object_dims(self) -> int:
        """Object coordinates in the goals: x, y on the table (push) or x, y, z (pick-and-place)."""
        return 2 if self.variant == "push" else 3

    @property
    def goal_dim(self) -> int:
        return self.object_dims + 3

    @property
    def success_dims(self) -> int:
        return self.object_dims


@dataclass(frozen=True, kw_only=True)
class StockSpec:
    """
    A goal env that gymnasium-robotics registers, used as it is registered.

    sb3-hrl adds its settings (the scale-dependent ones derived from the env, see :mod:`sb3_hrl.envs.scale`) and
    the evaluation protocol: the env's own random starts and goals in training and evaluation alike, and the
    success of an episode read at its last step (``continuing_task=True`` with ``reset_target=False``: the maze's
    goal stays put and the episode runs to its time limit, so success means standing at the goal at the end).

    :param family: ``"maze"`` (``PointMaze_*``, ``AntMaze_*``: ``info["success"]`` within 0.45 of the goal, copied
        to ``info["is_success"]`` by :class:`~sb3_hrl.envs.wrappers.SuccessInfoWrapper`) or ``"fetch"`` (``Fetch*``:
        ``info["is_success"]`` within 0.05).
    :param success_radius: The env's own success distance, for the documentation.
    """

    family: Literal["maze", "fetch"]
    success_radius: float


def _arg(default: Any, group: str) -> Any:
    """A :class:`Hyperparams` field of ``group``; ``sb3_hrl.presets`` emits a group only for the methods using it."""
    return field(default=default, metadata={"group": group})


@dataclass(frozen=True)
class Hyperparams:
    """
    Per-task values of ``HierarchicalTD3`` arguments: every field name is a constructor argument.

    Defaults are the maze values of the GCMR paper (Tables 1 and 2) and the authors' scripts; a task sets what
    differs. The fields are grouped by the component that reads them (``core``: every method; ``adjacency``:
    HRAC, HIGL, ACLG; ``landmarks``: HIGL, ACLG; ``gcmr``: the GCMR presets), and ``None`` leaves the
    constructor's default. The four target-noise fields are in normalised units (the reference's raw value
    divided by the half-range of the action or subgoal box of the reference's task).
    """

    learning_rate: float = _arg(1e-3, "core")
    actor_learning_rate: float = _arg(1e-4, "core")
    buffer_size: int = _arg(200_000, "core")
    high_buffer_size: int = _arg(200_000, "core")
    # One episode of uniformly random subgoals and actions: the reference trains after its first episode.
    learning_starts: int = _arg(500, "core")
    batch_size: int = _arg(128, "core")
    high_batch_size: int = _arg(128, "core")
    tau: float = _arg(0.005, "core")
    gamma: float = _arg(0.95, "core")
    high_gamma: float = _arg(0.99, "core")
    train_freq: int = _arg(1, "core")
    gradient_steps: int = _arg(1, "core")
    high_train_freq: int = _arg(10, "core")
    policy_delay: int = _arg(1, "core")
    high_policy_delay: int = _arg(1, "core")
    target_policy_noise: float | None = _arg(None, "core")
    target_noise_clip: float | None = _arg(None, "core")
    high_target_policy_noise: float | None = _arg(None, "core")
    high_target_noise_clip: float | None = _arg(None, "core")
    subgoal_freq: int = _arg(10, "core")
    relative_subgoals: bool = _arg(True, "core")
    subgoal_range: float | tuple[float, ...] = _arg(10.0, "core")
    subgoal_centre: tuple[float, ...] | None = _arg(None, "core")
    high_reward_scale: float = _arg(0.1, "core")
    low_reward_scale: float = _arg(1.0, "core")
    high_noise_sigma: float = _arg(1.0, "core")
    low_noise_sigma: float = _arg(1.0, "core")
    correction: str = _arg("hiro", "core")
    n_correction_candidates: int = _arg(10, "core")
    policy_kwargs: str = _arg("dict(net_arch=[300, 300])", "core")  # the zoo evaluates this string
    adjacency_coef: float = _arg(20.0, "adjacency")
    adjacency_factor: float = _arg(0.5, "adjacency")
    adjacency_margins: tuple[float, float] = _arg((1.0, 1.2), "adjacency")
    adjacency_train_freq: int = _arg(50_000, "adjacency")
    adjacency_epochs: int = _arg(25, "adjacency")
    landmark_coef: float = _arg(1.0, "landmarks")
    n_coverage_landmarks: int = _arg(60, "landmarks")
    n_novelty_landmarks: int = _arg(60, "landmarks")
    landmark_start_step: int = _arg(60_000, "landmarks")
    landmark_refresh_freq: int = _arg(10, "landmarks")
    landmark_shift: float = _arg(2.0, "landmarks")
    landmark_clip_value: float = _arg(-38.0, "landmarks")
    landmark_goal_threshold: float = _arg(-10.0, "landmarks")
    novelty_close_threshold: float = _arg(0.2, "landmarks")
    soft_relabel_shift: float = _arg(20.0, "gcmr")
    gradient_penalty_coef: float = _arg(1.0, "gcmr")
    rollout_planning_coef: float = _arg(5e-4, "gcmr")
    dynamics_start_step: int = _arg(20_000, "gcmr")
    dynamics_train_freq: int = _arg(2_000, "gcmr")
    gcmr_start_step: int = _arg(20_000, "gcmr")


@dataclass(frozen=True)
class Task:
    """
    One registered task: the env, its episode length and its training settings.

    :param env: What the env is; a :class:`GoalSpec`'s class names the gymnasium entry point, a :class:`StockSpec`
        is registered by gymnasium-robotics.
    :param max_episode_steps: Episode length, enforced by gymnasium's ``TimeLimit`` (``None``: a stock env made without
        a registration, which has none).
    :param n_timesteps: Training steps of the GCMR paper (the zoo's ``n_timesteps``).
    :param hyperparams: ``HierarchicalTD3`` arguments of this task shared by the methods (for a :class:`StockSpec`,
        those the scale rules of :mod:`sb3_hrl.envs.scale` replace are derived from the env).
    :param time_feature: Whether the zoo adds sb3-contrib's ``TimeFeatureWrapper``: the reference's
        observation carries a clock feature (t * 0.001) on the mazes but not on the bottleneck maze and the arms.
    :param method_overrides: Per preset name, values that the method used on this task instead (e.g. HIGL's
        landmark counts); keys are constructor arguments or ``n_timesteps``.
    """

    env: GoalSpec | StockSpec
    max_episode_steps: int | None
    n_timesteps: int
    hyperparams: Hyperparams = Hyperparams()
    time_feature: bool = True
    method_overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: MappingProxyType({}))


def _overrides(**per_method: Mapping[str, Any]) -> Mapping[str, Mapping[str, Any]]:
    return MappingProxyType({name: MappingProxyType(dict(values)) for name, values in per_method.items()})


# HIRO's U maze. Row i lies at y = (i - 1) * scale, column j at x = (j - 1) * scale, so the start cell is
# the origin and the corridor bends from row y = 0 to row y = 2 * scale.
U_MAZE: Map = (
    (1, 1, 1, 1, 1),
    (1, 0, 0, 0, 1),
    (1, 1, 1, 0, 1),
    (1, 0, 0, 0, 1),
    (1, 1, 1, 1, 1),
)

# HIGL's W ("exists"-shaped) maze: three corridors two cells wide, joined on the right. Every START cell may
# be the start; the two FREE cells at the left end of the middle corridor, next to the goal, may not.
W_MAZE: Map = (
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
    (1, 2, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 2, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 1, 1, 1, 1, 1, 1, 2, 2, 1),
    (1, 0, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 0, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 1, 1, 1, 1, 1, 1, 2, 2, 1),
    (1, 2, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 2, 2, 2, 2, 2, 2, 2, 2, 1),
    (1, 1, 1, 1, 1, 1, 1, 1, 1, 1),
)

# The bottleneck of DHRL's maze as the GCMR code sizes it: two plates 1.0 thick across the connecting corridor
# (x in [6, 10]) at y = 4, one from each side, leaving a gap of 1.6 at x in [7.15, 8.75]. The ant's legs span
# about 1.6, so it barely passes.
BOTTLENECK_WALLS = (Rect(6.0, 3.5, 7.15, 4.5), Rect(8.75, 3.5, 10.0, 4.5))

# The HIRO/HIGL U maze: start (0, 0), evaluation goal (0, 8) at the other end of the corridor.
ANT_MAZE_U = MazeSpec(
    robot="ant",
    maze_map=U_MAZE,
    scale=4.0,
    origin_cell=(1, 1),
    start=(0.0, 0.0),
    start_noise=0.1,
    eval_goal=(0.0, 8.0),
    goal_low=(-2.0, -2.0),
    goal_high=(10.0, 10.0),
    train_goals="uniform",
    success_radius=2.5,
)

# The papers' low-level sigma of 1.0 is 1/30 of the rllab ant's +-30 action range; gymnasium's ant acts in +-1
# (the maze ant at gear 30, the rllab torque), so the same share of the range is 0.033.
ANT = Hyperparams(low_noise_sigma=0.033)
# The reference code's target-policy noise N(0, 0.2) clipped to 0.5 is in raw units: on the mazes' subgoals
# (+-10) that is 0.02 / 0.05 of the normalised range, and on the ant's torques (the rllab ant's +-30, gear 1;
# ours +-1, gear 30) 1/30 of it, like the gradient penalty's U[-1, 1] probes. The point acts in +-1: raw units.
MAZE_REFERENCE_UNITS = dict(high_target_policy_noise=0.2 / 10, high_target_noise_clip=0.5 / 10)
ANT_REFERENCE_UNITS = dict(
    MAZE_REFERENCE_UNITS, target_policy_noise=0.2 / 30, target_noise_clip=0.5 / 30, gradient_penalty_probe_scale=1 / 30
)
# HIGL's landmarks on the U mazes (paper's Table 3: 20 + 20); HIGL's README trains the U, W and stochastic
# ant mazes for 1e6 steps.
HIGL_ANT_U = dict(n_coverage_landmarks=20, n_novelty_landmarks=20)

# The arm tasks of the scripts (`aclg_gcmr_fetch.sh`): absolute subgoals, c = 5, Gaussian sigma 0.2 (high) and
# 0.1 (low), target noise 0.1 (low) and 0.2 (high) in raw units, low-level reward scale 0.1, adjacency
# margins 0.01 / 0.012, close threshold 0.02, planner clip -15 and goal threshold -5, dynamics model from
# step 10,000 refit every 500, GCMR from step 10,000, delta_sg 10.
ARM = Hyperparams(
    learning_starts=100,
    subgoal_freq=5,
    relative_subgoals=False,
    high_noise_sigma=0.2,
    low_reward_scale=0.1,
    adjacency_margins=(0.01, 0.012),
    landmark_clip_value=-15.0,
    landmark_goal_threshold=-5.0,
    novelty_close_threshold=0.02,
    soft_relabel_shift=10.0,
    dynamics_start_step=10_000,
    dynamics_train_freq=500,
    gcmr_start_step=10_000,
)
HIGL_ARM = dict(n_coverage_landmarks=20, n_novelty_landmarks=20, landmark_shift=1.0)

# FetchPush / FetchPickAndPlace (`aclg_gcmr_openai_fetch.sh`): the arm settings with low sigma 0.3, target
# noise 0.2 at both levels (raw), reward scales 1.0 (low) and 0.01 (high), margins 0.1 / 0.12, close
# threshold 0.2, no adjacency term, lambda_gp 0.01 and lambda_osrp 5e-5.
FETCH = replace(
    ARM,
    subgoal_range=0.8,
    low_noise_sigma=0.3,
    high_target_policy_noise=0.2 / 0.8,
    high_target_noise_clip=0.5 / 0.8,
    low_reward_scale=1.0,
    high_reward_scale=0.01,
    adjacency_coef=0.0,
    adjacency_margins=(0.1, 0.12),
    novelty_close_threshold=0.2,
    gradient_penalty_coef=0.01,
    rollout_planning_coef=5e-5,
)
# gymnasium-robotics' success threshold; the reference's wrapper subtracts ||a|| from every reward.
FETCH_PUSH = FetchSpec(
    variant="push", frame_origin=(1.3, 0.8, 0.45), success_radius=0.05, action_cost=1.0, action_cost_squared=False
)

TASKS: dict[str, Task] = {
    "PointMazeU-v0": Task(
        env=replace(ANT_MAZE_U, robot="point", frame_repeat=4),
        max_episode_steps=500,
        n_timesteps=500_000,
        hyperparams=Hyperparams(adjacency_factor=0.7, rollout_planning_coef=5e-5),
        method_overrides=_overrides(aclg_gcmr_reference=MAZE_REFERENCE_UNITS, higl=dict(HIGL_ANT_U, landmark_shift=0.5)),
    ),
    "AntMazeU-v0": Task(
        env=ANT_MAZE_U,
        max_episode_steps=500,
        n_timesteps=700_000,
        hyperparams=ANT,
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=dict(HIGL_ANT_U, n_timesteps=1_000_000)),
    ),
    "AntMazeUDense-v0": Task(
        env=replace(ANT_MAZE_U, reward_type="dense"),
        max_episode_steps=500,
        n_timesteps=700_000,
        hyperparams=ANT,
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=dict(HIGL_ANT_U, n_timesteps=1_000_000)),
    ),
    "AntMazeW-v0": Task(
        env=MazeSpec(
            robot="ant",
            maze_map=W_MAZE,
            scale=2.0,
            origin_cell=(1, 1),
            start=None,
            start_noise=0.1,
            eval_goal=(2.0, 7.0),
            goal_low=(-1.0, -1.0),
            goal_high=(15.0, 15.0),
            train_goals="eval",
            success_radius=1.0,
            termination_period=10,
        ),
        max_episode_steps=500,
        n_timesteps=600_000,
        hyperparams=replace(ANT, soft_relabel_shift=10.0),
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=dict(n_timesteps=1_000_000)),
    ),
    "AntMazeBottleneck-v0": Task(
        env=replace(
            ANT_MAZE_U,
            extra_walls=BOTTLENECK_WALLS,
            train_goals="free",
            termination_period=10,
        ),
        max_episode_steps=600,
        n_timesteps=700_000,
        hyperparams=replace(ANT, learning_starts=600, gradient_penalty_coef=10.0, rollout_planning_coef=5e-3),
        time_feature=False,
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=HIGL_ANT_U),
    ),
    "AntMazeLargeU-v0": Task(
        env=replace(
            ANT_MAZE_U,
            scale=8.0,
            eval_goal=(0.0, 16.0),
            goal_low=(-4.0, -4.0),
            goal_high=(20.0, 20.0),
            success_radius=5.0,
        ),
        max_episode_steps=500,
        n_timesteps=1_200_000,
        hyperparams=replace(ANT, landmark_shift=3.0, soft_relabel_shift=30.0),
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=dict(HIGL_ANT_U, landmark_shift=2.0)),
    ),
    "AntMazeStochasticU-v0": Task(
        env=replace(ANT_MAZE_U, xy_noise_sigma=0.05),
        max_episode_steps=500,
        n_timesteps=700_000,
        hyperparams=ANT,
        method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS, higl=dict(HIGL_ANT_U, n_timesteps=1_000_000)),
    ),
    "Reacher3D-v0": Task(
        env=ReachSpec(
            frame_origin=(0.0, -0.412, 0.0),
            target_centre=(0.0, 0.25, 0.0),
            target_noise=0.1,
            # 2 steps of 0.01 s, as the reference: its arm (damping 10, torque +-20) and this one (damping 1,
            # torque +-2) both turn a joint at most 0.04 rad per step.
            frame_skip=2,
            success_radius=0.25,
            # The reference's 1e-4 * ||a||^2 on +-20 torques, scaled to the same cost at the same share of +-2.
            action_cost=1e-2,
        ),
        max_episode_steps=100,
        n_timesteps=500_000,
        # Low-level sigma 0.1 and target noise 0.1 / clip 0.5 of the reference's +-20 torques, as shares of +-2.
        hyperparams=replace(
            ARM,
            subgoal_range=1.0,
            low_noise_sigma=0.01,
            target_policy_noise=0.1 / 20,
            target_noise_clip=0.5 / 20,
            landmark_shift=3.0,
        ),
        time_feature=False,
        method_overrides=_overrides(higl=HIGL_ARM),
    ),
    "PusherGoal-v0": Task(
        env=PushSpec(
            object_start=(0.15, -0.25),
            object_noise=0.025,
            arm_velocity_noise=0.005,
            frame_skip=4,
            success_radius=0.25,
            action_cost=1e-3,
        ),
        max_episode_steps=100,
        n_timesteps=500_000,
        hyperparams=replace(
            ARM,
            subgoal_range=2.0,
            low_noise_sigma=0.1,
            target_policy_noise=0.1 / 2,
            target_noise_clip=0.5 / 2,
            high_target_policy_noise=0.2 / 2,
            high_target_noise_clip=0.5 / 2,
            adjacency_coef=0.0,
            n_coverage_landmarks=20,
            n_novelty_landmarks=20,
        ),
        time_feature=False,
        method_overrides=_overrides(higl=HIGL_ARM),
    ),
    "FetchPushGoal-v0": Task(
        env=FETCH_PUSH,
        max_episode_steps=100,
        n_timesteps=500_000,
        hyperparams=FETCH,
        time_feature=False,
        method_overrides=_overrides(higl=dict(HIGL_ARM)),
    ),
    "FetchPickAndPlaceGoal-v0": Task(
        env=replace(FETCH_PUSH, variant="pick_and_place"),
        max_episode_steps=100,
        n_timesteps=1_000_000,
        hyperparams=FETCH,
        time_feature=False,
        method_overrides=_overrides(higl=dict(HIGL_ARM)),
    ),
}


# gymnasium-robotics' own goal envs, as registered (see StockSpec for the evaluation protocol), by kind. What is set
# here is what the scale of the goal space does not decide (sb3_hrl.envs.scale derives the rest from each env): the
# point acts in +-1 like PointMazeU-v0's, the ant like our ant (low sigma 1/30 of its +-1 torques), and the Fetch envs
# take the reference's Fetch settings. The reference preset's raw-unit target noise and probes are the U maze's
# (normalised by the subgoal range, which follows the cell on every maze, so the same share of it).
STOCK_MAZE = StockSpec(family="maze", success_radius=0.45)
STOCK_FETCH = StockSpec(family="fetch", success_radius=0.05)
STOCK_POINT = Task(
    env=STOCK_MAZE,
    max_episode_steps=None,
    n_timesteps=500_000,
    hyperparams=Hyperparams(adjacency_factor=0.7, rollout_planning_coef=5e-5),
    method_overrides=_overrides(aclg_gcmr_reference=MAZE_REFERENCE_UNITS),
)
STOCK_ANT = Task(
    env=STOCK_MAZE,
    max_episode_steps=None,
    n_timesteps=700_000,
    hyperparams=ANT,
    method_overrides=_overrides(aclg_gcmr_reference=ANT_REFERENCE_UNITS),
)
STOCK_FETCH_TASK = Task(
    env=STOCK_FETCH,
    max_episode_steps=None,
    n_timesteps=500_000,
    hyperparams=replace(FETCH, subgoal_range=None),
    time_feature=False,
    method_overrides=_overrides(higl=dict(HIGL_ARM)),
)


@dataclass(frozen=True)
class StockFamily:
    """
    One kind of gymnasium-robotics goal env, known by its env classes, and the task that every env of the kind runs.

    Every registered variant of a kind (Open, Dense, Diverse_G, Diverse_GR, older versions), a prefixed id and an env
    made without a spec are the same kind, so they share its settings; those that follow the size of the goal space
    are derived from each env (:mod:`sb3_hrl.envs.scale`).

    :param name: How pages and messages call the kind.
    :param classes: ``module:QualName`` of its env classes: an env is of the kind when one of them is its class or a
        base of it (a registered id: its entry point).
    :param task: Its settings; ``max_episode_steps`` comes from each env's registration.
    :param budgets: The zoo's ``n_timesteps`` of larger mazes: ``(free cells, n_timesteps)`` pairs in increasing order;
        a maze with more free cells than a pair's takes its budget (``task.n_timesteps`` below the first).
    """

    name: str
    classes: tuple[str, ...]
    task: Task
    budgets: tuple[tuple[int, int], ...] = ()

    def task_for(self, max_episode_steps: int | None, maze_map: Any = None) -> Task:
        """The family's task for one env: its registered time limit and, on a maze, the budget of its map's size."""
        n_timesteps = self.task.n_timesteps
        free_cells = 0 if maze_map is None else int(np.sum(np.asarray(maze_map, dtype=object) != WALL))
        for cells, budget in self.budgets:
            if free_cells > cells:
                n_timesteps = budget
        return replace(self.task, max_episode_steps=max_episode_steps, n_timesteps=n_timesteps)


_MAZE = "gymnasium_robotics.envs.maze"
_FETCH = "gymnasium_robotics.envs.fetch"
# Free cells of gymnasium-robotics' maps: U 7, Open 15, Medium 26, Large 46.
STOCK_FAMILIES: tuple[StockFamily, ...] = (
    StockFamily("point maze", (f"{_MAZE}.point_maze:PointMazeEnv",), STOCK_POINT, budgets=((26, 1_000_000),)),
    StockFamily(
        "ant maze",
        tuple(f"{_MAZE}.ant_maze_v{version}:AntMazeEnv" for version in (3, 4, 5)),
        STOCK_ANT,
        budgets=((15, 1_000_000), (26, 1_200_000)),
    ),
    StockFamily(
        "Fetch without an object",
        (f"{_FETCH}.reach:MujocoFetchReachEnv", f"{_FETCH}.reach:MujocoPyFetchReachEnv"),
        replace(STOCK_FETCH_TASK, n_timesteps=100_000),
    ),
    StockFamily(
        "Fetch with an object on the table",
        tuple(f"{_FETCH}.{name}" for name in ("push:MujocoFetchPushEnv", "push:MujocoPyFetchPushEnv",
                                              "slide:MujocoFetchSlideEnv", "slide:MujocoPyFetchSlideEnv")),
        STOCK_FETCH_TASK,
    ),  # fmt: skip
    StockFamily(
        "Fetch pick and place",
        (f"{_FETCH}.pick_and_place:MujocoFetchPickAndPlaceEnv", f"{_FETCH}.pick_and_place:MujocoPyFetchPickAndPlaceEnv"),
        replace(STOCK_FETCH_TASK, n_timesteps=1_000_000),
    ),
)
# The stock ids that the preset files list (every other id of the families gets the same block derived on demand).
STOCK_IDS = (
    "PointMaze_UMaze-v3",
    "PointMaze_Medium-v3",
    "PointMaze_Large-v3",
    "AntMaze_UMaze-v5",
    "AntMaze_Medium-v5",
    "AntMaze_Large-v5",
    "FetchReach-v4",
    "FetchPush-v4",
    "FetchPickAndPlace-v4",
)


def registered_spec(env_id: str) -> EnvSpec:
    """The registration of ``env_id``, with gymnasium's ``"module:Name-v0"`` form (the module is imported first)."""
    module, _, name = env_id.rpartition(":")
    if module:
        importlib.import_module(module)
    return gym.spec(name)


def _class_paths(cls: type) -> set[str]:
    return {f"{base.__module__}:{base.__qualname__}" for base in cls.__mro__}


def stock_family(env_class: type | str) -> StockFamily | None:
    """The kind of gymnasium-robotics env that a class (or an entry point ``"module:Name"``) is, if any."""
    paths = {env_class} if isinstance(env_class, str) else _class_paths(env_class)
    return next((family for family in STOCK_FAMILIES if paths & set(family.classes)), None)


def _task_of_spec(spec: EnvSpec) -> Task | None:
    if spec.id in TASKS:
        return TASKS[spec.id]
    entry_point = spec.entry_point
    family = stock_family(entry_point) if isinstance(entry_point, str) else None
    if family is None:
        # A class registered under another name (a subclass of one of the kinds, say).
        creator = load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
        family = stock_family(creator) if isinstance(creator, type) else None
    if family is None:
        return None
    return family.task_for(spec.max_episode_steps, spec.kwargs.get("maze_map"))


def find_task(env: Any) -> Task | None:
    """
    The task of the table that ``env`` is, or ``None`` for any other env.

    sb3-hrl's tasks are known by their registration (or, made without one, by the task they build), gymnasium-robotics'
    envs by their class (:data:`STOCK_FAMILIES`), so every registered variant and prefixed id of a kind is found.

    :param env: An id (``"module:Name-v0"`` too), a gymnasium env or an SB3 VecEnv.
    """
    from stable_baselines3.common.vec_env import VecEnv

    if isinstance(env, str):
        return _task_of_spec(registered_spec(env))
    spec = env.get_attr("spec", indices=[0])[0] if isinstance(env, VecEnv) else env.spec
    task = None if spec is None else _task_of_spec(spec)
    if task is not None:
        return task
    unwrapped = env.get_attr("unwrapped", indices=[0])[0] if isinstance(env, VecEnv) else env.unwrapped
    task_id = getattr(unwrapped, "task_id", None)
    if task_id in TASKS and getattr(unwrapped, "task", None) is TASKS[task_id].env:
        return TASKS[task_id]
    family = stock_family(type(unwrapped))
    if family is None:
        return None
    maze = getattr(unwrapped, "maze", None)
    return family.task_for(None if spec is None else spec.max_episode_steps, getattr(maze, "maze_map", None))


# The listed stock ids' tasks, read from their registrations.
STOCK_TASKS: dict[str, Task] = {}
# Every listed task: ours (registered by register_tasks) and gymnasium-robotics' (registered on import).
ALL_TASKS: dict[str, Task] = dict(TASKS)


def register_tasks() -> None:
    """Register every task of ``TASKS`` with gymnasium, and gymnasium-robotics' envs (and read the listed ones'
    ``STOCK_TASKS``); registered ids are kept, so it is safe on every import."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    for env_id in STOCK_IDS:
        STOCK_TASKS[env_id] = ALL_TASKS[env_id] = _task_of_spec(gym.spec(env_id))
    for env_id, task in TASKS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=task.env.entry_point,
            kwargs={"task": env_id},
            max_episode_steps=task.max_episode_steps,
        )
