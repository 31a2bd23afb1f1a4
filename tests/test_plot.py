import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from matplotlib.figure import Figure
from sb3_hrl.envs.wrappers import TimeFeatureWrapper

from sb3_hrl import HierarchicalTD3
from sb3_hrl.landmarks import LandmarkGraph, max_plus_closure
from sb3_hrl.plot import (
    NoLandmarksError, main, model_env, planned_path, plot_landmarks, plot_rollout, rollout_data, rollout_figure,
)  # fmt: skip

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TINY = dict(
    subgoal_range=10.0,
    landmark_loss="aclg",
    adjacency_coef=20.0,
    landmark_start_step=300,
    learning_starts=100,
    n_coverage_landmarks=10,
    n_novelty_landmarks=5,
    landmark_initial_samples=200,
    policy_kwargs=dict(net_arch=[32, 32]),
    batch_size=32,
    high_batch_size=32,
    buffer_size=1_000,
    high_buffer_size=1_000,
    seed=0,
)


def distance_value(obs: th.Tensor, ag: th.Tensor, target: th.Tensor) -> th.Tensor:
    return -th.linalg.vector_norm(target - ag, dim=-1)


def chain_graph() -> LandmarkGraph:
    """A(2,0) - B(4,0) - C(6,0) joined in both directions, plus a detour D(4,5) from B to C; shuffled indices."""
    graph = LandmarkGraph()
    graph.landmark_ag = th.tensor([[6.0, 0.0], [4.0, 5.0], [2.0, 0.0], [4.0, 0.0]])  # C, D, A, B
    graph.landmark_obs = th.zeros(4, 1)
    c, d, a, b = range(4)
    pairs = [(a, b), (b, a), (b, c), (c, b), (b, d), (d, c)]
    graph.edges = th.full((4, 4), -th.inf)
    for i, j in pairs:
        graph.edges[i, j] = -th.linalg.vector_norm(graph.landmark_ag[i] - graph.landmark_ag[j])
    graph.closure = max_plus_closure(graph.edges)
    return graph


def test_planned_path_follows_the_best_chain() -> None:
    graph = chain_graph()
    # clip -2.5: from the start (0, 0) only A is trusted, and only C keeps its edge to the goal (8, 0).
    path = planned_path(graph, th.zeros(1), th.zeros(2), th.tensor([8.0, 0.0]), distance_value, -2.5, -3.0)
    assert th.equal(path, th.tensor([[2.0, 0.0], [4.0, 0.0], [6.0, 0.0]]))


def test_planned_path_is_empty_when_the_goal_is_reachable() -> None:
    path = planned_path(chain_graph(), th.zeros(1), th.zeros(2), th.tensor([1.0, 0.0]), distance_value, -2.5, -3.0)
    assert path.shape == (0, 2)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A tiny ACLG model past its landmark start, saved with its replay buffer."""
    folder = tmp_path_factory.mktemp("model")
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", **TINY).learn(600)
    assert model.landmark_graph.n_landmarks > 0
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "buffer.pkl")
    return folder / "model.zip", folder / "buffer.pkl"


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 20_000


def test_cli_draws_the_landmarks(trained: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "landmarks.png"
    main(["landmarks", "--model", str(trained[0]), "--env", "PointMazeU-v0", "--out", str(out), "--goal", "0", "8"])
    assert_png(out)


def test_plot_landmarks_with_a_start(trained: tuple[Path, Path], tmp_path: Path) -> None:
    model = HierarchicalTD3.load(trained[0])
    out = plot_landmarks(model, "PointMazeU-v0", tmp_path / "start.png", start=(8.0, 0.0))
    assert_png(out)


def test_empty_graph_is_a_clear_error(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    untrained = tmp_path / "untrained.zip"
    HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", **TINY).save(untrained)
    with pytest.raises(NoLandmarksError, match="landmark_start_step=300"):
        plot_landmarks(HierarchicalTD3.load(untrained), "PointMazeU-v0", tmp_path / "none.png")
    args = ["landmarks", "--model", str(untrained), "--env", "PointMazeU-v0", "--out", str(tmp_path / "none.png")]
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 1 and "--replay-buffer" in capsys.readouterr().err
    # The fix the message names: rebuild the landmarks from a saved buffer.
    main([*args, "--replay-buffer", str(trained[1])])
    assert_png(tmp_path / "none.png")


def test_a_model_trained_with_the_zoo_clock_feature_is_drawn(tmp_path: Path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", TimeFeatureWrapper(gym.make("PointMazeU-v0")), **TINY).learn(400)
    assert_png(plot_landmarks(model, "PointMazeU-v0", tmp_path / "clock.png"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert_png(plot_rollout(model, "PointMazeU-v0", tmp_path / "clock_rollout.png"))
    # The widened clock space must not make gymnasium's checker call the rollout's observations invalid.
    assert not [w for w in caught if "observation space" in str(w.message)]


def labelled(fig: Figure, prefix: str) -> list:
    """The figure's scatters whose legend label starts with ``prefix``."""
    return [c for c in fig.axes[0].collections if c.get_label().startswith(prefix)]


def test_rollout_marks_one_subgoal_target_per_decision(trained: tuple[Path, Path]) -> None:
    model = HierarchicalTD3.load(trained[0])
    rollouts = rollout_data(model, "PointMazeU-v0", episodes=2, seed=1, goal=(8.0, 0.0))
    c = model.subgoal_freq
    for rollout in rollouts:
        n_steps = len(rollout.positions) - 1
        # A subgoal at the reset and every c steps after it: the policy's clock, counted independently.
        assert np.array_equal(rollout.decision_steps, np.arange(0, n_steps, c))
        assert rollout.targets.shape == (len(rollout.decision_steps), 2)
        assert np.array_equal(rollout.goal, [8.0, 0.0])
    assert not np.array_equal(rollouts[0].positions, rollouts[1].positions)  # the second reset draws new noise
    fig = rollout_figure(model, "PointMazeU-v0", rollouts)
    (markers,) = labelled(fig, "subgoal targets")
    assert np.allclose(markers.get_offsets(), np.concatenate([r.targets for r in rollouts]))
    assert len(labelled(fig, "coverage")) == 1  # the model's landmarks are drawn


@pytest.mark.parametrize("relative", [True, False])
def test_rollout_targets_follow_the_subgoal_scheme(relative: bool) -> None:
    """A relative subgoal points at the position it was proposed at plus the subgoal; an absolute one at itself."""
    hiro = {**TINY, "landmark_loss": None, "relative_subgoals": relative}
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", **hiro)
    (rollout,) = rollout_data(model, "PointMazeU-v0", seed=2)
    env = model_env(model, "PointMazeU-v0")  # built from the id, the model sees the zoo's clock feature
    obs, _ = env.reset(seed=2)
    env.close()
    _, state = model.predict(obs)
    assert np.array_equal(rollout.positions[0], obs["achieved_goal"])
    assert np.allclose(rollout.targets[0], obs["achieved_goal"] + state.subgoal[0] if relative else state.subgoal[0])
    assert not labelled(rollout_figure(model, "PointMazeU-v0", [rollout]), "coverage")  # no graph, no landmarks


def test_cli_draws_a_rollout(trained: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "rollout.png"
    args = ["--model", str(trained[0]), "--env", "PointMazeU-v0", "--out", str(out), "--goal", "8", "0"]
    main(["rollout", *args, "--seed", "3", "--episodes", "2", "--device", "cpu"])
    assert_png(out)


def test_rollout_of_a_non_maze_task_is_a_clear_error(
    trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    with pytest.raises(ValueError, match="Reacher3D-v0 is not a maze task.*PointMazeU-v0"):
        plot_rollout(HierarchicalTD3.load(trained[0]), "Reacher3D-v0", tmp_path / "arm.png")
    with pytest.raises(SystemExit) as exit_info:
        main(["rollout", "--model", str(trained[0]), "--env", "FetchPushGoal-v0", "--out", str(tmp_path / "arm.png")])
    assert exit_info.value.code == 1 and "AntMazeU-v0" in capsys.readouterr().err

