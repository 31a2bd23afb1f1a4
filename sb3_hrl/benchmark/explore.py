"""``python -m sb3_hrl.benchmark explore``: how well a run's low level reaches its subgoals and how far the run got
through the maze, read from a saved checkpoint and its replay buffer.

A run whose evaluations stay at 0 may still be learning: the low level may be getting closer to its subgoals and the
ant may be getting further along the maze. Both are in the replay buffer, block by block of env steps:

- ``segments``: full-length (c-step) high-level segments that ended in the block (shorter ones, cut by an
  episode's end, are left out so that every segment had the same time).
- ``asked``: median distance from the segment's first achieved goal to its subgoal's target.
- ``left / asked``: median of the distance left to the target after the c steps over the distance asked
  (1: no closer, 0: reached).
- ``moved``: median distance between the segment's first and last achieved goals.
- ``closest to goal``: on a maze of the suite, the shortest distance through the maze (around the walls) from any
  achieved goal of the block's low-level steps to the task's evaluation goal; the start's is printed above the
  table. On every other task (the arms, gymnasium-robotics' envs with their random goals), the smallest distance
  of an achieved goal of the block's segments to its episode's own goal, on the dimensions the task's success test
  reads: below the success radius printed above the table, the episode succeeded at that step.
- ``reached``: the share of the block's full segments in which an achieved goal passed the task's success test
  against the segment's own goal: how often the high level's reward, read in its own goals, says success (HIRO's
  correction relabels subgoals, not goals, so this is all the success its critic sees).

For a model with a dynamics model (GCMR), the health of its latest training rounds follows (``dynamics_history``).

Example, on a zoo checkpoint (``--save-replay-buffer`` writes the buffer beside the model)::

    python -m sb3_hrl.benchmark explore --env AntMazeU-v0 \\
        --model logs/hier_td3/AntMazeU-v0_1/rl_model_200000_steps.zip \\
        --replay-buffer logs/hier_td3/AntMazeU-v0_1/rl_model_replay_buffer_200000_steps.pkl

The same form reads any task's run, e.g. ``--env PusherGoal-v0`` or ``--env PointMaze_Large-v3``.

The low-level buffer is a ring: once it has wrapped, the table starts at the first block it still holds whole.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
from stable_baselines3.common.save_util import load_from_pkl, load_from_zip_file

from sb3_hrl.benchmark import saved_file
from sb3_hrl.buffers import HierarchicalReplayBuffer, TensorRing
from sb3_hrl.envs.tasks import ALL_TASKS, MazeSpec

GRID_STEPS_PER_CELL = 8
"""Resolution of the maze-distance grid: a maze cell is split into this many steps per side."""

MAX_MISSING_STEPS = 100
"""How many fewer low-level rows than steps a model's own buffer may hold. SB3 runs the callbacks before it stores a
step, so a checkpoint's buffer lacks the checkpoint's step, and a run resumed from it never stores that step: one
row per resume."""

NEIGHBOURS = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))


@dataclass(frozen=True)
class Block:
    """The statistics of one block of env steps (see the module docstring for what each means)."""

    start: int
    end: int
    segments: int
    asked: float
    left_over_asked: float
    moved: float
    closest_to_goal: float
    reached: float


@dataclass(frozen=True)
class SuccessTest:
    """A task's success test: the distance it reads and the radius within which a step succeeds."""

    distance: SuccessDistance
    radius: float


class MazeDistance:
    """Shortest distance through a maze's free space to one target, on a grid of ``scale / GRID_STEPS_PER_CELL``.

    A point gets the distance of the grid square it falls in: the shortest path of 8-neighbour moves between free
    squares, at most 8.3% longer than the straight-line shortest path (4% from the U maze's start). A square inside a
    wall's footprint (the robot's centre can graze a wall's edge) takes its nearest free neighbour's value plus the
    move. Points off the map or deep inside a wall get ``inf``.

    :param task: The maze.
    :param target: The point distances are measured to.
    """

    def __init__(self, task: MazeSpec, target: tuple[float, float]) -> None:
        self.step = task.scale / GRID_STEPS_PER_CELL
        extent = task.extent()
        self.origin = np.array([extent.x_min, extent.y_min])
        columns = round((extent.x_max - extent.x_min) / self.step)
        rows = round((extent.y_max - extent.y_min) / self.step)
        centres = self.origin + self.step * (np.stack(np.meshgrid(np.arange(columns), np.arange(rows)), axis=-1) + 0.5)
        free = ~np.any([wall.contains(centres) for wall in task.walls()], axis=0)
        target_cell = self._cells(np.array([target]))[0]
        if not (0 <= target_cell[0] < rows and 0 <= target_cell[1] < columns) or not free[tuple(target_cell)]:
            raise ValueError(f"The target {target} is not in the maze's free space.")
        distance = np.full((rows, columns), np.inf)
        distance[tuple(target_cell)] = 0.0
        while True:  # Bellman-Ford relaxation over the whole grid at once, until nothing shortens
            relaxed = np.where(free, self._through_neighbours(distance), np.inf)
            updated = np.minimum(distance, relaxed)
            if np.array_equal(updated, distance):
                break
            distance = updated
        self.grid = np.where(free, distance, self._through_neighbours(distance))

    def _through_neighbours(self, distance: np.ndarray) -> np.ndarray:
        """For every grid point, the shortest distance reached through one of its 8 neighbours."""
        padded = np.pad(distance, 1, constant_values=np.inf)
        rows, columns = distance.shape
        shifted = [padded[1 + di : 1 + di + rows, 1 + dj : 1 + dj + columns] for di, dj in NEIGHBOURS]
        moves = [self.step * np.hypot(di, dj) for di, dj in NEIGHBOURS]
        return np.min([neighbour + move for neighbour, move in zip(shifted, moves)], axis=0)

    def _cells(self, points: np.ndarray) -> np.ndarray:
        """(row, column) of the grid square each point ``[n, 2]`` falls in."""
        column_row = np.floor((points - self.origin) / self.step).astype(int)
        return column_row[:, ::-1]

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Distances [n] of points [n, 2] to the target."""
        cells = self._cells(points)
        on_map = np.all((cells >= 0) & (cells < self.grid.shape), axis=1)
        out = np.full(len(points), np.inf)
        out[on_map] = self.grid[cells[on_map, 0], cells[on_map, 1]]
        return out


class SuccessDistance:
    """Distance of achieved goals to their episode's goal on the first ``dims`` goal entries (the success test's).

    :param dims: How many leading goal dimensions the task's success test reads; ``None``: all of them.
    """

    def __init__(self, dims: int | None = None) -> None:
        self.dims = dims

    def __call__(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Distances [...] of achieved goals [..., goal_dim] to desired goals broadcast to their shape."""
        return np.linalg.norm(achieved[..., : self.dims] - desired[..., : self.dims], axis=-1)


def _chronological(ring: TensorRing, field: str) -> np.ndarray:
    """A ring field's rows from oldest to newest, as float64 numpy."""
    return ring.data[field][ring.latest_indices(len(ring)).flip(0)].double().numpy()


def explore_blocks(
    buffer: HierarchicalReplayBuffer,
    num_timesteps: int,
    relative_subgoals: bool,
    to_goal: MazeDistance | SuccessDistance,
    block: int,
    success: SuccessTest | None = None,
) -> list[Block]:
    """Per-block statistics of a run's replay buffer.

    :param buffer: The run's buffers, saved at ``num_timesteps``.
    :param num_timesteps: The model's step counter when the buffer was saved; one low-level row was written per
        env step (less one per resume, see :data:`MAX_MISSING_STEPS`), so the newest row is step ``num_timesteps``.
    :param relative_subgoals: Whether the run's subgoals are a change of achieved goal (the model's setting).
    :param to_goal: What ``closest to goal`` measures: a :class:`MazeDistance` (through the maze to the evaluation
        goal, from every low-level step) or a :class:`SuccessDistance` (to each segment's own goal).
    :param block: Env steps per block.
    :param success: The task's success test, for ``reached`` (``nan`` without it).
    :raises ValueError: When the buffer cannot be the model's (it holds more steps than the model took, or more
        than :data:`MAX_MISSING_STEPS` fewer while it has not wrapped), or holds no full segment.
    """
    low, high, c = buffer.low.ring, buffer.high.ring, buffer.segment_len
    missing = num_timesteps - len(low)
    if missing < 0 or (not low.full and missing > MAX_MISSING_STEPS):
        raise ValueError(
            f"The replay buffer holds {len(low)} low-level steps but the model took {num_timesteps}: pass the buffer "
            "saved with this model (a zoo checkpoint's rl_model_replay_buffer_<k>_steps.pkl for rl_model_<k>_steps.zip)."
        )
    low_steps = missing + 1 + np.arange(len(low))

    # A segment's steps are its length; counting back from the newest step gives the step each segment ended at
    # (to within the c steps of the segment in progress at the save, which the buffer does not hold yet).
    length = _chronological(high, "length").astype(int)
    segment_end = num_timesteps - np.cumsum(length[::-1])[::-1] + length
    achieved = _chronological(high, "achieved_goals")
    desired = _chronological(high, "desired_goal")[:, None]
    # Entries past a segment's length are padding.
    k = np.arange(c + 1)
    in_segment = k <= length[:, None]
    reached = np.full(len(length), np.nan)
    if success is not None:
        reached = np.any(in_segment & (success.distance(achieved, desired) <= success.radius), axis=1).astype(float)
    if isinstance(to_goal, SuccessDistance):
        # The k-th achieved goal of a segment is the state before step segment_end - length + 1 + k, as a
        # low-level row's achieved goal is the state before its step.
        goal_steps = (segment_end - length + 1)[:, None] + k
        closest = np.where(in_segment, to_goal(achieved, desired), np.inf)
        goal_steps, closest = goal_steps.ravel(), closest.ravel()
    else:
        goal_steps, closest = low_steps, to_goal(_chronological(low, "achieved_goal"))
    subgoal = _chronological(high, "subgoal")
    target = achieved[:, 0] + subgoal if relative_subgoals else subgoal
    asked = np.linalg.norm(target - achieved[:, 0], axis=1)
    left = np.linalg.norm(target - achieved[:, c], axis=1)
    moved = np.linalg.norm(achieved[:, c] - achieved[:, 0], axis=1)
    full = (length == c) & (asked > 0)
    if not full.any():
        raise ValueError(f"The replay buffer holds no full {c}-step segment yet; save it later in the run.")

    blocks = []
    # A wrapped ring starts at the first block it holds whole; an unwrapped one at 0 (it lacks only resumed steps).
    oldest = int(low_steps[0]) - 1 if low.full else 0
    first_block = -(-oldest // block) * block
    for start in range(first_block, num_timesteps, block):
        end = min(start + block, num_timesteps)
        in_segments = full & (segment_end > start) & (segment_end <= end)
        in_steps = (goal_steps > start) & (goal_steps <= end)
        if not in_segments.any() or not in_steps.any():
            continue
        blocks.append(
            Block(
                start=start,
                end=end,
                segments=int(in_segments.sum()),
                asked=float(np.median(asked[in_segments])),
                left_over_asked=float(np.median(left[in_segments] / asked[in_segments])),
                moved=float(np.median(moved[in_segments])),
                closest_to_goal=float(closest[in_steps].min()),
                reached=float(np.mean(reached[in_segments])),
            )
        )
    return blocks


def markdown_table(blocks: list[Block]) -> str:
    """The blocks as a markdown table, one row per block."""
    lines = [
        "| steps | segments | asked | left / asked | moved | closest to goal | reached |",
        "|---|---|---|---|---|---|---|",
    ]
    for b in blocks:
        steps = f"{b.start // 1000}k-{b.end // 1000}k" if b.start % 1000 == b.end % 1000 == 0 else f"{b.start}-{b.end}"
        lines.append(
            f"| {steps} | {b.segments} | {b.asked:.2f} | {b.left_over_asked:.2f} | "
            f"{b.moved:.2f} | {b.closest_to_goal:.2f} | {'-' if np.isnan(b.reached) else f'{b.reached:.3f}'} |"
        )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, choices=sorted(ALL_TASKS), help="Task the run trained on.")
    parser.add_argument(
        "--model", type=saved_file("zip"), required=True, help="The run's model zip (settings and step counter)."
    )
    parser.add_argument("--replay-buffer", type=saved_file("pkl"), required=True, help="The buffer saved with that model.")
    parser.add_argument("--block", type=int, default=10_000, help="Env steps per table row (default: %(default)s).")


def main(args: argparse.Namespace) -> int:
    if args.block < 1:
        raise SystemExit(f"--block must be >= 1, got {args.block}.")
    task = ALL_TASKS[args.env].env
    try:
        to_goal = MazeDistance(task, task.eval_goal) if isinstance(task, MazeSpec) else SuccessDistance(_success_dims(task))
        data, _, _ = load_from_zip_file(args.model, device="cpu", print_system_info=False)
        if data is None or "relative_subgoals" not in data:
            raise ValueError(f"{args.model} is not a HierarchicalTD3 model (saved by HierarchicalTD3.save).")
        buffer = load_from_pkl(args.replay_buffer)
        if not isinstance(buffer, HierarchicalReplayBuffer):
            raise ValueError(
                f"{args.replay_buffer} holds a {type(buffer).__name__}, not a HierarchicalTD3 replay buffer (saved by "
                "model.save_replay_buffer, or by the zoo's --save-replay-buffer)."
            )
        success = SuccessTest(SuccessDistance(_success_dims(task)), task.success_radius)
        blocks = explore_blocks(buffer, data["num_timesteps"], data["relative_subgoals"], to_goal, args.block, success)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None
    if isinstance(to_goal, MazeDistance):
        start, which = (task.start, "start") if task.start is not None else (task.start_cells()[0], "first start cell")
        from_start = to_goal(np.array([start]))[0]
        print(f"{args.env}: the {which} {start} is {from_start:.2f} from the goal {task.eval_goal} through the maze.")
    else:
        dims = "all goal entries" if to_goal.dims is None else f"the first {to_goal.dims} goal entries"
        print(
            f"{args.env}: closest to goal is the distance to the episode's own goal on {dims}; "
            f"the task's success radius is {task.success_radius}."
        )
    print(markdown_table(blocks))
    history = data.get("dynamics_history") or []
    if history:
        print(f"\nThe dynamics model's health at its training rounds (sb3_hrl.gcmr.HEALTH_COLUMNS), last {HEALTH_ROWS}:")
        print(health_table(history[-HEALTH_ROWS:]))
    return 0


def _success_dims(task: object) -> int | None:
    """The goal entries a task's success test reads (an sb3-hrl task's ``success_dims``; a stock env's: all)."""
    return getattr(task, "success_dims", None)


HEALTH_ROWS = 10
"""Training rounds of the dynamics model that ``explore`` prints, the latest."""


def health_table(history: list[dict[str, float]]) -> str:
    """Rows of ``HierarchicalTD3.dynamics_history`` as a markdown table."""
    lines = ["| step | holdout NLL | calibration | log-variance at bound | weight norm | epochs | updates |", "|---|---|---|---|---|---|---|"]
    for row in history:
        lines.append(
            f"| {int(row['step'])} | {row['holdout_nll']:.3f} | {row['calibration']:.3f} | {row['logvar_at_bound']:.3f} | "
            f"{row['weight_norm']:.1f} | {int(row['epochs'])} | {int(row['updates'])} |"
        )
    return "\n".join(lines)
