"""Settings that follow the size of the goal space, derived from the env by documented rules.

The papers tuned a handful of values per task that are lengths in goal units, or low-level values of such lengths:
the subgoal range, the high level's exploration noise, the adjacency margins, the pseudo-landmark shift, the
novelty queue's close threshold, the soft relabel shift, and the landmark graph's clip and goal thresholds. On an
env outside the task table they are derived here, so every method of the lineage runs on a new goal env with no
other argument.

Two families, as in the papers:

- **Relative subgoals** (the mazes). Every length is a multiple of one unit ``L``: the maze's cell size
  (gymnasium-robotics' ``maze_size_scaling``, or the ``scale`` of an sb3-hrl maze), else a third of the widest
  side of a bounded goal space (the U maze's 12-unit box is three 4-unit cells), else ``subgoal_range / 2.5``
  when the caller gives the range. The multiples are the U maze's values (``L = 4``, the papers' main task)
  divided by 4: :data:`CELL_MULTIPLES`. The two landmark thresholds are low-level values, so they are the value of
  holding a target that many cells away for the whole horizon, ``-low_reward_scale * d / (1 - gamma)``: with the
  U maze's gamma 0.95 and reward scale 1, d = 0.475 L gives its clip -38 and d = 0.125 L its threshold -10. On
  the other mazes of the suite the papers kept the U maze's numbers while the cell changed (W: L = 2, the large U:
  L = 8), so the rule is within a factor of 2 of their values there (``tests/test_scale.py``).
- **Absolute subgoals** (the arms). The reference's arm values do not follow the goal box (Reacher3D's landmark
  shift of 3 exceeds its +-1 box; the same clip -15 under low-level reward scales 0.1 and 1.0), so no rule
  reproduces them: an env outside the table takes the Fetch values of the task table, and only the subgoal box is
  derived: for gymnasium-robotics' Fetch envs the region in which they draw the target (and the object), widened on
  every side by the gripper's reach in c steps (0.05 per step); for an env with ``relative_subgoals=False``, its
  bounded goal space, else the box ``subgoal_centre +- subgoal_range`` that the caller gives.

The family is the env's (relative on the mazes and on a bounded goal space, absolute on Fetch) unless the caller
passes ``relative_subgoals``. An unbounded goal space with no scale of its own (gymnasium-robotics' hand envs, say)
has none to read: the error names ``subgoal_range``, the one argument that gives it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

# Lengths of the relative family in cells (the U maze's values over its 4-unit cell).
CELL_MULTIPLES: Mapping[str, float] = {
    "subgoal_range": 2.5,  # +-10
    "high_noise_sigma": 0.25,  # 1.0, the high level's exploration noise
    "landmark_shift": 0.5,  # 2
    "soft_relabel_shift": 5.0,  # 20
    "adjacency_margin_positive": 0.25,  # 1.0
    "adjacency_margin_negative": 0.3,  # 1.2
    "novelty_close_threshold": 0.05,  # 0.2
    "landmark_clip_distance": 0.475,  # value -38 at gamma 0.95, reward scale 1
    "landmark_goal_distance": 0.125,  # value -10
}
# A bounded goal box holds this many cells along its widest side (the U maze: 12 units, 3 cells of 4).
CELLS_PER_GOAL_BOX = 3.0
# gymnasium-robotics' Fetch moves the gripper at most this far per step along each axis (``pos_ctrl *= 0.05``).
FETCH_STEP = 0.05
# How high gymnasium-robotics' pick-and-place lifts its targets above the table (``uniform(0, 0.45)``).
FETCH_AIR_HEIGHT = 0.45


@dataclass(frozen=True)
class GoalScale:
    """
    The size of an env's goal space, as the derived settings need it.

    :param relative: Whether subgoals are relative (the relative family) or absolute.
    :param cell: The length unit L of the relative family, in goal units.
    :param low: Lower corner of the absolute subgoal box.
    :param high: Upper corner of the absolute subgoal box.
    :param source: Where the scale was read from, for messages and docs.
    """

    relative: bool
    cell: float | None = None
    low: np.ndarray | None = None
    high: np.ndarray | None = None
    source: str = ""


class UnknownScaleError(ValueError):
    """The env's goal space has no scale to derive settings from."""


def _attribute(env: Any, name: str) -> Any:
    """An attribute of the env below its wrappers (or of a VecEnv's first env); ``None`` where it has none."""
    from stable_baselines3.common.vec_env import VecEnv

    try:
        if isinstance(env, VecEnv):
            return env.get_attr(name, indices=[0])[0]
        return env.get_wrapper_attr(name)
    except AttributeError:
        return None


def fetch_box(env: Any, subgoal_freq: int) -> tuple[np.ndarray, np.ndarray] | None:
    """
    The absolute subgoal box of a gymnasium-robotics Fetch env, or ``None`` if ``env`` is none: the region in which it
    draws its targets (and, with an object, the object), widened on every side by the gripper's reach in c steps.
    """
    gripper = _attribute(env, "initial_gripper_xpos")
    target_range = _attribute(env, "target_range")
    if gripper is None or target_range is None:
        return None
    reach = FETCH_STEP * subgoal_freq
    gripper = np.asarray(gripper, dtype=np.float64)[:3]
    if not _attribute(env, "has_object"):
        # The target is the gripper's start plus U[-target_range, target_range] on each axis.
        half = float(target_range) + reach
        return gripper - half, gripper + half
    offset = np.broadcast_to(np.asarray(_attribute(env, "target_offset"), dtype=np.float64), (3,))
    half_xy = max(float(target_range), float(_attribute(env, "obj_range"))) + reach
    centre = gripper + offset
    table = float(_attribute(env, "height_offset"))
    top = table + (FETCH_AIR_HEIGHT if _attribute(env, "target_in_the_air") else 0.0)
    low = np.array([centre[0] - half_xy, centre[1] - half_xy, table - reach])
    high = np.array([centre[0] + half_xy, centre[1] + half_xy, top + reach])
    return low, high


def _goal_bounds(env: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The corners of the env's ``achieved_goal`` space where it is bounded on every side."""
    goal_space = env.observation_space["achieved_goal"]
    if isinstance(goal_space, spaces.Box) and np.all(np.isfinite(goal_space.low) & np.isfinite(goal_space.high)):
        return goal_space.low.astype(np.float64), goal_space.high.astype(np.float64)
    return None


def goal_scale(
    env: Any, subgoal_freq: int = 10, subgoal_range: Any = None, relative: bool | None = None, subgoal_centre: Any = None
) -> GoalScale:
    """
    Read the scale of ``env``'s goal space (see the module docstring for the rules).

    :param env: A goal env (gymnasium or SB3 VecEnv) with the Dict observation ``achieved_goal``.
    :param subgoal_freq: c, for the Fetch box's reach.
    :param subgoal_range: The caller's subgoal range, if any: it sets the scale where the env has none of its own.
    :param relative: The caller's ``relative_subgoals``, if any; ``None`` takes the env's family (relative on the mazes
        and bounded goal spaces, absolute on Fetch). Absolute subgoals on a bounded goal space use the space as box.
    :param subgoal_centre: The caller's centre of an absolute box given by ``subgoal_range``.
    :raises UnknownScaleError: The env has no scale of the family asked for and no ``subgoal_range`` was given.
    """
    maze = _attribute(env, "maze")
    task = _attribute(env, "task")
    if maze is not None and hasattr(maze, "maze_size_scaling"):
        cell, source = float(maze.maze_size_scaling), "maze_size_scaling"
    elif task is not None and hasattr(task, "maze_map"):
        cell, source = float(task.scale), "maze scale"
    else:
        cell = None
    box = fetch_box(env, subgoal_freq)
    box_source = "Fetch sampling region"
    if box is None and cell is None:
        box, box_source = _goal_bounds(env), "goal bounds"
    if relative is None:
        relative = box is None or box_source == "goal bounds"
    if relative:
        if cell is None and box is not None:
            cell, source = float(np.max(box[1] - box[0])) / CELLS_PER_GOAL_BOX, box_source
        if cell is None and subgoal_range is not None:
            widest = float(np.max(np.asarray(subgoal_range, dtype=np.float64)))
            cell, source = widest / CELL_MULTIPLES["subgoal_range"], "subgoal_range"
        if cell is not None:
            return GoalScale(True, cell=cell, source=source)
    else:
        if box is None and subgoal_range is not None:
            dims = env.observation_space["achieved_goal"].shape
            half = np.broadcast_to(np.asarray(subgoal_range, dtype=np.float64), dims)
            given = np.zeros(dims) if subgoal_centre is None else np.asarray(subgoal_centre, dtype=np.float64)
            centre = np.broadcast_to(given, dims)
            box, box_source = (centre - half, centre + half), "subgoal_range"
        if box is not None:
            return GoalScale(False, low=box[0], high=box[1], source=box_source)
    family = "relative subgoals" if relative else "absolute subgoals (relative_subgoals=False)"
    raise UnknownScaleError(
        f"No scale for {family} on this env: its achieved_goal space is unbounded, and sb3-hrl reads a scale only from "
        "gymnasium-robotics' mazes (the cell) and Fetch envs (their sampling region), sb3-hrl's own tasks and bounded "
        "goal spaces. Pass subgoal_range=R, the largest change of achieved goal to ask for in c steps (the other "
        "lengths follow it: see sb3_hrl.envs.scale)"
        + (", with subgoal_centre for the centre of the box." if not relative else ".")
    )


def scaled_settings(scale: GoalScale, low_reward_scale: float = 1.0, gamma: float = 0.95) -> dict[str, Any]:
    """
    The ``HierarchicalTD3`` arguments that follow ``scale``.

    :param scale: From :func:`goal_scale`.
    :param low_reward_scale: The low level's reward scale: the landmark thresholds are low-level values.
    :param gamma: The low level's discount, for the same reason.
    :return: Relative family: ``subgoal_range`` and the lengths and thresholds of :data:`CELL_MULTIPLES`.
        Absolute family: ``relative_subgoals=False`` with the box as ``subgoal_range`` and ``subgoal_centre``.
    """
    if not scale.relative:
        assert scale.low is not None and scale.high is not None
        return {
            "relative_subgoals": False,
            "subgoal_range": ((scale.high - scale.low) / 2).round(4).tolist(),
            "subgoal_centre": ((scale.high + scale.low) / 2).round(4).tolist(),
        }
    assert scale.cell is not None
    cells = {name: round(multiple * scale.cell, 6) for name, multiple in CELL_MULTIPLES.items()}

    def value_of(distance: float) -> float:
        return round(-low_reward_scale * distance / (1.0 - gamma), 4)

    return {
        "relative_subgoals": True,
        "subgoal_range": cells["subgoal_range"],
        "high_noise_sigma": cells["high_noise_sigma"],
        "landmark_shift": cells["landmark_shift"],
        "soft_relabel_shift": cells["soft_relabel_shift"],
        "adjacency_margins": (cells["adjacency_margin_positive"], cells["adjacency_margin_negative"]),
        "novelty_close_threshold": cells["novelty_close_threshold"],
        "landmark_clip_value": value_of(cells["landmark_clip_distance"]),
        "landmark_goal_threshold": value_of(cells["landmark_goal_distance"]),
    }
