"""The planner check: on the U maze, a low-level value that ignores the inner wall sends the plan across it."""

from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_hrl import HierarchicalTD3
from sb3_hrl.benchmark.__main__ import main as benchmark_main
from sb3_hrl.benchmark.explore import MazeDistance
from sb3_hrl.benchmark.planner import (
    COMPASS,
    blocked,
    check_critic,
    check_plan,
    check_reach,
    check_subgoals,
    landmark_term,
    report,
    report_critic,
)
from sb3_hrl.envs import TASKS
from sb3_hrl.guidance import landmark_guidance
from sb3_hrl.landmarks import LandmarkGraph
from goal_envs import PlaneGoalEnv
from test_plot import TINY

TASK = TASKS["AntMazeU-v0"].env
GOAL = th.tensor([0.0, 8.0])
# What an early run has seen: the first leg (y = 0) up to the first corner, none of the far legs.
LANDMARKS = th.tensor([[x, y] for x in (0.0, 2.0, 4.0, 6.0, 8.0) for y in (-1.0, 1.0)] + [[8.0, 3.0]])
STUCK = th.tensor([0.0, 1.5])  # under the inner wall, straight below the goal


def straight_line_value(obs: th.Tensor, ag: th.Tensor, target: th.Tensor) -> th.Tensor:
    """A critic that has never met the wall: -20 per unit of straight-line distance (c = 10, gamma 0.95)."""
    return -20.0 * th.linalg.vector_norm(target - ag, dim=-1)


def maze_value(obs: th.Tensor, ag: th.Tensor, target: th.Tensor) -> th.Tensor:
    """The same cost per unit of distance through the maze."""
    out = th.empty(ag.shape[0])
    for point in th.unique(target, dim=0):
        rows = (target == point).all(dim=1)
        distance = MazeDistance(TASK, tuple(point.tolist()))(ag[rows].numpy().astype(float))
        out[rows] = th.as_tensor(-20.0 * distance, dtype=th.float32)
    return out


def check(value_fn):
    graph = LandmarkGraph()
    graph.build(th.zeros(len(LANDMARKS), 1), LANDMARKS, value_fn, clip_value=-38.0)
    return check_plan(graph, th.zeros(1), STUCK, GOAL, value_fn, -38.0, -10.0, TASK)


def test_a_wall_blind_value_plans_across_the_inner_wall() -> None:
    """The goal's best incoming edge is the one from just under the wall, far below the clip value, and the
    planner leads the state there and then straight north into the wall."""
    blind = check(straight_line_value)
    assert blind.goal_edge_blocked and blind.goal_edge_value < -38.0 and blind.goal_edge_from.tolist() == [0.0, 1.0]
    assert blind.path.tolist() == [[0.0, 1.0]] and blind.blocked_legs == 1
    assert blind.choice == "a landmark on the best path" and blind.n_landmarks == 11 and blind.landmarks_ahead == 9
    assert "blocked legs of state -> path -> goal: 1" in report(blind)


def test_a_value_through_the_maze_plans_around_it() -> None:
    aware = check(maze_value)
    assert aware.blocked_legs == 0 and aware.blocked_edges == 0 and not aware.goal_edge_blocked
    assert aware.path[-1].tolist() == aware.goal_edge_from.tolist() == [8.0, 3.0]  # east, around the corner
    assert (np.diff(aware.path[:, 0]) >= 0).all()


def test_a_leg_is_blocked_when_the_maze_doubles_back() -> None:
    starts = np.array([[0.0, 1.5], [0.0, 0.0], [8.0, 3.0]])
    ends = np.array([[0.0, 8.0], [8.0, 0.0], [0.0, 8.0]])
    assert blocked(starts, ends, TASK).tolist() == [True, False, False]  # the last only clips the wall's corner


def test_a_short_leg_beside_a_wall_is_not_blocked_by_the_grids_rounding() -> None:
    """0.26 long above the inner wall's corner (6, 6), 0.5 through the maze on its 0.5 grid: free, not blocked."""
    starts, ends = np.array([[6.22, 6.48], [0.0, 1.9]]), np.array([[6.0, 6.62], [0.0, 6.1]])
    assert blocked(starts, ends, TASK).tolist() == [False, True]  # the second crosses the wall


def test_subgoals_are_measured_against_the_planners_choice() -> None:
    """A subgoal toward the planner's choice has cosine 1, one away from it -1; the motion is split into its length
    and its part along the subgoal."""
    graph = LandmarkGraph()
    graph.build(th.zeros(len(LANDMARKS), 1), LANDMARKS, maze_value, clip_value=-38.0)
    obs, ag, goal = th.zeros(1, 1), STUCK[None], GOAL[None]
    choice, _ = graph.select(obs, ag, goal, maze_value, -38.0, -10.0)
    toward = (choice - ag) / th.linalg.vector_norm(choice - ag)
    sideways = th.stack([-toward[:, 1], toward[:, 0]], dim=1)

    def subgoals(direction: th.Tensor, motion: th.Tensor):
        return check_subgoals(choice, ag, ag + 0.5 * direction, ag + motion)

    follows = subgoals(toward, 0.2 * toward)
    assert follows.n_subgoals == 1 and follows.cosine == pytest.approx(1.0) and follows.length == pytest.approx(0.5)
    assert follows.offset == pytest.approx((0.5 * toward[0]).numpy()) and follows.moved == pytest.approx(0.2)
    assert follows.along == pytest.approx(0.2)
    ignores = subgoals(-toward, 0.1 * sideways)
    assert ignores.cosine == pytest.approx(-1.0) and ignores.moved == pytest.approx(0.1)
    assert ignores.along == pytest.approx(0.0, abs=1e-6)


def test_a_wall_blind_critic_is_highest_toward_the_goal_and_the_landmark_term_toward_the_choice() -> None:
    """A critic that scores a subgoal by its straight-line distance to the goal varies by 2 r over a ring of radius r
    and is highest straight at the goal, through the wall; ACLG's term varies by 2 shift r (its mean over the two goal
    dimensions of (shift +- r)^2) whatever the critic does."""
    ag = th.stack([STUCK, STUCK - th.tensor([0.0, 1.0])])  # both straight below the goal
    goal = GOAL.expand_as(ag)
    east = ag + th.tensor([4.0, 0.0])  # the planner leads east along the first leg

    def wall_blind(obs: th.Tensor, ag: th.Tensor, goal: th.Tensor, target: th.Tensor) -> th.Tensor:
        return -th.linalg.vector_norm(goal - target, dim=1)

    def aclg(ag: th.Tensor, choice: th.Tensor, target: th.Tensor) -> th.Tensor:
        return landmark_guidance("aclg", ag, choice, target, 2.0, None, 0.0)

    check = check_critic(wall_blind, aclg, th.zeros(2, 1), ag, goal, east, radius=1.0, n_directions=64)
    assert check.q_spread == pytest.approx(2.0, abs=0.01) and check.landmark_spread == pytest.approx(4.0, abs=0.01)
    assert check.goal_cosine == pytest.approx(1.0, abs=0.01) and check.choice_cosine < 0.3
    assert check.best_direction[1] > 0.9  # north, into the wall
    assert "Q1 spans 2.00" in report_critic(check) and "the landmark term spans 4.00" in report_critic(check)


def test_the_landmark_term_is_weighted_and_shifted_as_the_model_sets() -> None:
    """ACLG's term is coef x the mean over the goal dimensions of (target - pseudo-landmark)^2, with the
    pseudo-landmark at shift along the way to the choice: 0 there, and 3 x 1.5^2 / 2 at ag itself."""
    aclg = dict(landmark_loss="aclg", landmark_coef=3.0, landmark_shift=1.5)
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **aclg)
    ag, choice = th.zeros(2, 2), th.tensor([[4.0, 0.0], [0.0, -4.0]])
    pseudo = th.tensor([[1.5, 0.0], [0.0, -1.5]])
    term = landmark_term(model)
    assert term(ag, choice, pseudo).item() == pytest.approx(0.0, abs=1e-6)
    assert term(ag, choice, ag).item() == pytest.approx(3.0 * 1.5**2 / 2)


def test_the_reach_check_measures_the_low_levels_motion_and_sees_a_wall(monkeypatch) -> None:
    """A low level that steps toward its subgoal (action 2 x subgoal, clipped; the plane moves 0.5 x action) makes
    a subgoal 1 away in 2 of the 4 steps it is held, when the hold shrinks the subgoal as the point moves. From
    (3, 0), 3 subgoals east meet the plane's edge at x = 5 (2 of 3 made); every other direction is made in full."""
    plane = PlaneGoalEnv(max_steps=100)
    model = HierarchicalTD3("MultiInputPolicy", plane, subgoal_freq=4, policy_kwargs=dict(net_arch=[8]))
    monkeypatch.setattr(model.policy, "act", lambda obs, subgoal: (2.0 * subgoal).clamp(-1.0, 1.0))

    def start():
        env = PlaneGoalEnv(max_steps=100)
        obs, _ = env.reset(seed=0)
        for _ in range(6):
            obs, *_ = env.step(np.array([1.0, 0.0]))
        return env, obs

    check = check_reach(model, start, radius=1.0, n_subgoals=3)
    along = dict(zip(COMPASS, check.along))
    np.testing.assert_allclose(check.state, [3.0, 0.0])
    assert along["E"] == pytest.approx(2.0 / 3.0)
    for name in ("N", "W", "S", "NW", "SW"):
        assert along[name] == pytest.approx(1.0, abs=1e-5), name
    with pytest.raises(ValueError, match="beyond the model's subgoal range"):
        check_reach(model, start, radius=11.0)
    rng = np.random.default_rng(0)

    def random_start():
        env, obs = start()
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, 2))
        return env, obs

    with pytest.raises(ValueError, match="the env is not deterministic"):
        check_reach(model, random_start, radius=1.0, n_subgoals=1)

    def start_with(left: int):
        """Start with ``left`` steps to the time limit."""

        def late_start():
            env, obs = start()
            for _ in range(100 - 6 - left):
                obs, *_ = env.step(np.zeros(2))
            return env, obs

        return late_start

    with pytest.raises(ValueError, match="time limit ends the hold after 2 of 3 subgoals"):
        check_reach(model, start_with(10), radius=1.0, n_subgoals=3)
    assert check_reach(model, start_with(12), radius=1.0, n_subgoals=3).n_subgoals == 3  # ends with the time limit


def test_cli_checks_a_trained_model_and_names_a_model_without_landmarks(tmp_path: Path, capsys) -> None:
    model = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", **TINY).learn(400)
    model.save(tmp_path / "model.zip")
    assert benchmark_main(["planner", "--env", "PointMazeU-v0", "--model", str(tmp_path / "model.zip"), "--steps", "20"]) == 0
    out = capsys.readouterr().out
    assert "at step 20 of an evaluation episode" in out and "the goal's best incoming edge: from (" in out
    assert "subgoals: 2, median offset (" in out  # a decision every subgoal_freq = 10 steps
    assert "critic: over subgoals at distance 2.00 in every direction, Q1 spans " in out  # landmark_shift's default
    assert "reach:" not in out
    with_reach = ["--model", str(tmp_path / "model.zip"), "--steps", "20", "--reach", "1.5"]
    assert benchmark_main(["planner", "--env", "PointMazeU-v0", *with_reach]) == 0
    assert "subgoals held 1.50 away, moves per subgoal along E " in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--reach must be a positive distance"):
        benchmark_main(["planner", "--env", "PointMazeU-v0", *with_reach[:-1], "0"])
    other_goal = ["--model", str(tmp_path / "model.zip"), "--steps", "10", "--goal", "8", "0"]
    assert benchmark_main(["planner", "--env", "PointMazeU-v0", *other_goal]) == 0
    assert "goal (8.00, 0.00): direct value" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--steps must be at least 1"):
        benchmark_main(["planner", "--env", "PointMazeU-v0", "--model", str(tmp_path / "model.zip"), "--steps", "0"])
    hiro = HierarchicalTD3("MultiInputPolicy", "PointMazeU-v0", subgoal_range=10.0, policy_kwargs=dict(net_arch=[8]))
    hiro.save(tmp_path / "hiro.zip")
    with pytest.raises(SystemExit, match="no landmark graph"):
        benchmark_main(["planner", "--env", "PointMazeU-v0", "--model", str(tmp_path / "hiro.zip")])
