"""The subgoal scheme: how a subgoal is read, evolved between decisions and rewarded.

Everything that depends on whether subgoals are relative (a desired change of achieved goal, HIRO's default)
or absolute (a point of the goal space) lives here, so the policy, the replay and the off-policy correction
all agree on one definition.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces


GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


def check_goal_env_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise a ValueError that names what is expected unless the env is a goal-conditioned Dict env."""
    expected = (
        "HierarchicalTD3 needs a goal-conditioned env whose observation space is a gymnasium Dict with Box "
        "entries 'observation', 'achieved_goal' and 'desired_goal' (the gymnasium-robotics GoalEnv layout)"
    )
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"{expected}; got observation space {observation_space}.")
    missing = [key for key in GOAL_KEYS if key not in observation_space.spaces]
    if missing:
        raise ValueError(f"{expected}; the Dict lacks {missing} (keys: {list(observation_space.spaces)}).")
    for key in GOAL_KEYS:
        space = observation_space[key]
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"{expected}; '{key}' must be a 1-D Box, got {space}.")
    if observation_space["achieved_goal"].shape != observation_space["desired_goal"].shape:
        raise ValueError(
            f"{expected}; 'achieved_goal' {observation_space['achieved_goal'].shape} and 'desired_goal' "
            f"{observation_space['desired_goal'].shape} must have the same shape."
        )
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"HierarchicalTD3 needs a Box action space, got {action_space}.")


class SubgoalScheme:
    """Relative or absolute subgoals over a box of the goal space.

    In both schemes the low level is conditioned on the displacement from the current achieved goal to the
    subgoal's target point, ``target - ag``, where ``target = ag_t + sg_t`` (relative, fixed at decision
    time) or ``target = sg`` (absolute). For relative subgoals this displacement is the evolved subgoal
    ``sg_{t+1} = sg_t + ag_t - ag_{t+1}`` itself, so nothing changes against HIRO; for absolute subgoals it
    gives the low level the position information it needs without requiring it in the observation.

    :param low: Lower bound of the subgoal box (per goal dimension).
    :param high: Upper bound of the subgoal box.
    :param relative: Whether subgoals are relative (a desired change of achieved goal) or absolute.
    """

    def __init__(self, low: np.ndarray, high: np.ndarray, relative: bool = True) -> None:
        low, high = np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32)
        if low.shape != high.shape or low.ndim != 1:
            raise ValueError(f"Subgoal bounds must be two 1-D arrays of the same shape, got {low.shape} and {high.shape}.")
        if not np.all(np.isfinite(low) & np.isfinite(high)) or np.any(high <= low):
            raise ValueError(f"Subgoal bounds must be finite with high > low, got low={low}, high={high}.")
        self.low, self.high, self.relative = low, high, relative
        self.space = spaces.Box(low, high, dtype=np.float32)

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    @classmethod
    def from_goal_space(
        cls,
        goal_space: spaces.Box,
        subgoal_range: float | np.ndarray | list[float] | None = None,
        relative: bool = True,
        centre: np.ndarray | list[float] | None = None,
    ) -> SubgoalScheme:
        """Build the scheme for an env's achieved-goal space.

        :param goal_space: The ``achieved_goal`` Box of the env.
        :param subgoal_range: Relative: the half-width r of the box [-r, r] (scalar or per dimension).
            Absolute: the half-width around ``centre``. ``None`` derives it from the goal space bounds: the full
            extent ``high - low`` for relative subgoals (the largest displacement that stays inside the space)
            and ``[low, high]`` itself for absolute subgoals.
        :param relative: Whether subgoals are relative.
        :param centre: Absolute subgoals only: the centre of the box; ``None`` takes the centre of ``goal_space``
            (0 along an unbounded dimension).
        """
        g_low, g_high = goal_space.low.astype(np.float64), goal_space.high.astype(np.float64)
        if centre is not None and relative:
            raise ValueError(
                "subgoal_centre places a box of absolute subgoals: drop it or set relative_subgoals=False."
            )
        if subgoal_range is None:
            if not (np.all(np.isfinite(g_low)) and np.all(np.isfinite(g_high))):
                raise ValueError(
                    "The env's achieved_goal space is unbounded, so no default subgoal range can be derived: "
                    "pass subgoal_range=... (e.g. subgoal_range=10.0 for the maze tasks), or method=... on an env "
                    "whose scale sb3-hrl can read (see sb3_hrl.envs.scale)."
                )
            if relative:
                extent = g_high - g_low
                return cls(-extent, extent, relative=True)
            if centre is not None:
                raise ValueError("subgoal_centre needs subgoal_range, the half-width of the box around it.")
            return cls(g_low, g_high, relative=False)
        half = _per_dimension(subgoal_range, g_low.shape, "subgoal_range")
        if np.any(half <= 0) or not np.all(np.isfinite(half)):
            raise ValueError(f"subgoal_range must be positive and finite, got {subgoal_range}.")
        if relative:
            return cls(-half, half, relative=True)
        if centre is None:
            bounded = np.isfinite(g_low) & np.isfinite(g_high)
            middle = np.zeros_like(g_low)
            middle[bounded] = (g_low[bounded] + g_high[bounded]) / 2
        else:
            middle = _per_dimension(centre, g_low.shape, "subgoal_centre")
        return cls(middle - half, middle + half, relative=False)

    def bounds(self, device: th.device) -> tuple[th.Tensor, th.Tensor]:
        return th.as_tensor(self.low, device=device), th.as_tensor(self.high, device=device)

    def to_unit(self, subgoal: th.Tensor) -> th.Tensor:
        """Map a subgoal from goal units to the actor's [-1, 1] box (clipped)."""
        low, high = self.bounds(subgoal.device)
        return (2.0 * (subgoal - low) / (high - low) - 1.0).clamp(-1.0, 1.0)

    def from_unit(self, unit: th.Tensor) -> th.Tensor:
        """Map the actor's [-1, 1] output to goal units."""
        low, high = self.bounds(unit.device)
        return low + (unit + 1.0) * 0.5 * (high - low)

    def clip(self, subgoal: th.Tensor) -> th.Tensor:
        low, high = self.bounds(subgoal.device)
        return th.max(th.min(subgoal, high), low)

    def target(self, subgoal: th.Tensor, achieved_goal: th.Tensor) -> th.Tensor:
        """The goal-space point a subgoal asks for, given the achieved goal when it is held."""
        return achieved_goal + subgoal if self.relative else subgoal

    def transition(self, subgoal: th.Tensor, achieved_goal: th.Tensor, next_achieved_goal: th.Tensor) -> th.Tensor:
        """Subgoal transition h between decisions: relative subgoals keep their target fixed."""
        return subgoal + achieved_goal - next_achieved_goal if self.relative else subgoal

    def low_level_goal(self, subgoal: th.Tensor, achieved_goal: th.Tensor) -> th.Tensor:
        """What the low level is conditioned on: the displacement from ``ag`` to the subgoal's target."""
        return subgoal if self.relative else subgoal - achieved_goal

    def hindsight_subgoal(self, achieved_goal: th.Tensor, final_achieved_goal: th.Tensor) -> th.Tensor:
        """The subgoal that the segment actually achieved (a HIRO correction candidate)."""
        return final_achieved_goal - achieved_goal if self.relative else final_achieved_goal

    def intrinsic_reward(self, subgoal: th.Tensor, achieved_goal: th.Tensor, next_achieved_goal: th.Tensor) -> th.Tensor:
        """Low-level reward -||target - ag_{t+1}||: -||sg + ag - ag'|| (relative) or -||sg - ag'|| (absolute)."""
        return -th.linalg.vector_norm(self.target(subgoal, achieved_goal) - next_achieved_goal, dim=-1)


def _per_dimension(value: float | np.ndarray | list[float], shape: tuple[int, ...], name: str) -> np.ndarray:
    """A scalar or one value per goal dimension, as an array of the goal's shape; any other length is named."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        return np.broadcast_to(array, shape).copy()
    if array.shape != shape:
        raise ValueError(
            f"{name} has {array.size} value(s) {array.tolist()}, but the achieved_goal has {shape[0]} dimension(s): "
            f"pass one number or {shape[0]} numbers."
        )
    return array
