import math
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.save_util import save_to_pkl

from sb3_hrl import HierarchicalTD3
from sb3_hrl.benchmark.__main__ import main
from sb3_hrl.benchmark.explore import MazeDistance, SuccessDistance, SuccessTest, explore_blocks, markdown_table
from sb3_hrl.buffers import HierarchicalReplayBuffer
from sb3_hrl.envs.tasks import TASKS

U_MAZE = TASKS["AntMazeU-v0"].env
# The shortest way from the start (0, 0) to the goal (0, 8) bends round the inner wall's corners (6, 2) and (6, 6).
AROUND_THE_WALL = 2 * math.hypot(6.0, 2.0) + 4.0


def test_maze_distance_goes_round_the_walls() -> None:
    distance = MazeDistance(U_MAZE, U_MAZE.eval_goal)
    at_goal, at_start, beside_the_goal, inside_the_wall, off_the_map = distance(
        np.array([[0.0, 8.0], [0.0, 0.0], [1.5, 8.0], [2.0, 4.0], [50.0, 0.0]])
    )
    assert at_goal == 0.0
    # The straight line is 8; an 8-neighbour grid path is at most 8.3% longer than the shortest one.
    assert AROUND_THE_WALL <= at_start <= 1.083 * AROUND_THE_WALL
    assert 1.0 <= beside_the_goal <= 2.0
    assert inside_the_wall == np.inf and off_the_map == np.inf


def test_maze_distance_rejects_a_target_in_a_wall() -> None:
    with pytest.raises(ValueError, match=r"\(2.0, 4.0\) is not in the maze's free space"):
        MazeDistance(U_MAZE, (2.0, 4.0))


def two_step_buffer(low_capacity: int = 100) -> HierarchicalReplayBuffer:
    """Eight env steps of c = 2 along the x axis, four segments, each asking for +1 in x.

    The ant moves 0.25 per step: each segment ends 0.5 on, half way to its target.
    """
    buffer = HierarchicalReplayBuffer(low_capacity, 10, 2, obs_dim=1, goal_dim=2, action_dim=1, device=th.device("cpu"))
    xs = 0.25 * np.arange(9)
    goals = np.stack([xs, np.zeros(9)], axis=1)
    for step in range(8):  # one row at a time, as training adds them, so that a small ring wraps in order
        buffer.low.add(
            observation=np.zeros((1, 1)),
            achieved_goal=goals[step : step + 1],
            subgoal=np.zeros((1, 2)),
            action=np.zeros((1, 1)),
            next_observation=np.zeros((1, 1)),
            next_achieved_goal=goals[step + 1 : step + 2],
            terminal=np.zeros(1),
        )
    buffer.high.add(
        observations=np.zeros((4, 3, 1)),
        achieved_goals=np.stack([goals[2 * k : 2 * k + 3] for k in range(4)]),
        actions=np.zeros((4, 2, 1)),
        desired_goal=np.zeros((4, 2)),
        subgoal=np.tile([1.0, 0.0], (4, 1)),
        reward=np.zeros(4),
        terminal=np.zeros(4),
        length=np.full(4, 2),
    )
    return buffer


class StraightLine:
    """Distance to the point (4, 0) as the crow flies, standing in for a maze."""

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points - np.array([4.0, 0.0]), axis=1)


def test_blocks_measure_reach_movement_and_progress() -> None:
    first, second = explore_blocks(two_step_buffer(), 8, True, StraightLine(), block=4)
    assert (first.start, first.end, first.segments) == (0, 4, 2)
    assert (second.start, second.end, second.segments) == (4, 8, 2)
    for block in (first, second):
        assert block.asked == pytest.approx(1.0)
        assert block.left_over_asked == pytest.approx(0.5)
        assert block.moved == pytest.approx(0.5)
    # Steps 1-4 start at x = 0 ... 0.75; steps 5-8 at 1.0 ... 1.75.
    assert first.closest_to_goal == pytest.approx(3.25)
    assert second.closest_to_goal == pytest.approx(2.25)


def test_success_distance_measures_to_each_segments_goal() -> None:
    buffer = two_step_buffer()
    buffer.high.ring.data["desired_goal"][:] = th.tensor([4.0, 3.0])
    # On the first entry only (x): the goal's y = 3 is not read, so the distances are those to x = 4.
    first, second = explore_blocks(buffer, 8, True, SuccessDistance(dims=1), block=4)
    assert first.closest_to_goal == pytest.approx(3.25)  # the states before steps 1-4: x = 0 ... 0.75
    assert second.closest_to_goal == pytest.approx(2.25)  # ... before steps 5-8: x = 1.0 ... 1.75
    (both,) = explore_blocks(buffer, 8, True, SuccessDistance(), block=8)
    assert both.closest_to_goal == pytest.approx(np.hypot(2.25, 3.0))
    assert both.segments == 4


def test_reached_is_the_share_of_segments_that_passed_the_success_test_in_their_own_goal() -> None:
    buffer = two_step_buffer()
    buffer.high.ring.data["desired_goal"][:] = th.tensor([0.5, 0.0])
    # Segments 1 (x 0 -> 0.5) and 2 (0.5 -> 1.0) pass within 0.1 of x = 0.5; segments 3 and 4 never do.
    first, second = explore_blocks(buffer, 8, True, StraightLine(), block=4, success=SuccessTest(SuccessDistance(), 0.1))
    assert (first.reached, second.reached) == (1.0, 0.0)
    (both,) = explore_blocks(buffer, 8, True, StraightLine(), block=8, success=SuccessTest(SuccessDistance(), 0.6))
    assert both.reached == 0.75  # segment 3 starts at x = 1.0, within 0.6 of 0.5; segment 4 (1.5 -> 2.0) does not
    (untested,) = explore_blocks(buffer, 8, True, StraightLine(), block=8)
    assert np.isnan(untested.reached) and markdown_table([untested]).endswith("| - |")


def test_absolute_subgoals_are_targets_themselves() -> None:
    first, second = explore_blocks(two_step_buffer(), 8, False, StraightLine(), block=4)
    # Target (1, 0): the first segment (0 -> 0.5) is asked 1 and left 0.5, the second (0.5 -> 1) asked 0.5, left 0.
    assert first.asked == pytest.approx(0.75)
    assert first.left_over_asked == pytest.approx(0.25)
    # The third segment starts at the target (asked 0, left out) and the fourth (1.5 -> 2) is asked 0.5, left 1.
    assert second.segments == 1
    assert second.left_over_asked == pytest.approx(2.0)


def test_a_wrapped_ring_starts_at_its_first_whole_block() -> None:
    (block,) = explore_blocks(two_step_buffer(low_capacity=3), 8, True, StraightLine(), block=2)
    # The ring kept steps 6-8 (x = 1.25 ... 1.75): the block of steps 5-6 is no longer whole.
    assert (block.start, block.end, block.segments) == (6, 8, 1)
    assert block.closest_to_goal == pytest.approx(2.25)


def test_steps_lost_to_resumes_keep_the_first_block() -> None:
    # One step fewer stored than taken, as after a resume: the table still starts at step 0.
    blocks = explore_blocks(two_step_buffer(), 9, True, StraightLine(), block=4)
    assert [(block.start, block.end) for block in blocks] == [(0, 4), (4, 8), (8, 9)]


@pytest.mark.parametrize("num_timesteps", [7, 200])
def test_a_buffer_of_another_step_count_is_rejected(num_timesteps: int) -> None:
    with pytest.raises(ValueError, match="holds 8 low-level steps but the model took"):
        explore_blocks(two_step_buffer(), num_timesteps, True, StraightLine(), block=4)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("explore")
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", learning_starts=50, buffer_size=500, seed=0)
    model.learn(100)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.pkl")
    return folder / "model.zip", folder / "buffer.pkl"


def test_command_prints_a_table_per_block(trained: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    model, buffer = trained
    argv = ["explore", "--env", "PointMazeU-v0", "--model", str(model), "--replay-buffer", str(buffer), "--block", "50"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("PointMazeU-v0: the start (0.0, 0.0) is ")
    assert lines[1] == "| steps | segments | asked | left / asked | moved | closest to goal | reached |"
    assert [line.split(" | ")[:2] for line in lines[3:]] == [["| 0-50", "5"], ["| 50-100", "5"]]


def test_command_names_a_buffer_of_another_algorithm(trained: tuple[Path, Path], tmp_path: Path) -> None:
    model, _ = trained
    save_to_pkl(tmp_path / "other.pkl", {"not": "a buffer"})
    argv = ["explore", "--env", "PointMazeU-v0", "--model", str(model), "--replay-buffer", str(tmp_path / "other.pkl")]
    with pytest.raises(SystemExit, match="holds a dict, not a HierarchicalTD3 replay buffer"):
        main(argv)


def test_command_reads_a_task_without_a_maze(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = HierarchicalTD3("MultiInputPolicy", "PusherGoal-v0", "hiro", learning_starts=50, buffer_size=500, seed=0)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    argv = ["explore", "--env", "PusherGoal-v0", "--model", str(tmp_path / "model.zip"), "--replay-buffer", str(tmp_path / "buffer.pkl")]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "PusherGoal-v0: closest to goal is the distance to the episode's own goal on the first 2 goal entries; "
        "the task's success radius is 0.25."
    )
    # c = 5 on the arms: 100 steps are 20 segments; the puck starts about 0.29 from the goal and the arm cannot
    # push it there in 100 random steps.
    row = lines[3].split(" | ")
    assert row[:2] == ["| 0-100", "20"]
    assert 0.25 < float(row[-2]) < 0.4 and float(row[-1].rstrip(" |")) == 0.0  # no segment reached the goal


def test_command_prints_the_dynamics_models_health(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gcmr = dict(correction="model", dynamics_start_step=60, dynamics_train_freq=20, dynamics_kwargs={"hidden_size": 8, "max_epochs": 1})
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", learning_starts=50, buffer_size=500, seed=0, **gcmr)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    argv = ["explore", "--env", "PointMazeU-v0", "--model", str(tmp_path / "model.zip"), "--replay-buffer", str(tmp_path / "buffer.pkl")]
    assert main(argv) == 0
    out = capsys.readouterr().out.split("The dynamics model's health")[1].splitlines()
    assert out[1].startswith("| step | holdout NLL | calibration |")
    assert [line.split(" | ")[0] for line in out[3:]] == ["| 60", "| 80", "| 100"]
