"""Tests of the HIRO-style goal mazes: geometry in the paper's frame, goals, rewards and episode ends."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from sb3_hrl.envs import TASKS, GoalMazeEnv, MazeSpec, register_tasks
from sb3_hrl.envs.tasks import START

MAZE_IDS = [task_id for task_id, task in TASKS.items() if isinstance(task.env, MazeSpec)]
U_IDS = ["PointMazeU-v0", "AntMazeU-v0"]


@pytest.fixture(scope="module", autouse=True)
def registered() -> None:
    register_tasks()


@pytest.fixture(params=U_IDS)
def env(request: pytest.FixtureRequest) -> gym.Env:
    env = gym.make(request.param)
    yield env
    env.close()


def drive(env: gym.Env, waypoints: list[tuple[float, float]], seed: int = 0) -> list[tuple]:
    """Run a PD controller of the point through ``waypoints`` for a whole episode, returning every step."""
    obs, _ = env.reset(seed=seed)
    steps, index = [], 0
    while True:
        xy = obs["achieved_goal"]
        if index < len(waypoints) - 1 and np.linalg.norm(np.array(waypoints[index]) - xy) < 1.0:
            index += 1
        action = np.clip(5.0 * (np.array(waypoints[index]) - xy) - 0.5 * obs["observation"], -1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        steps.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            return steps


def place(env: gym.Env, xy: tuple[float, float]) -> None:
    """Teleport the robot to ``xy`` at rest."""
    robot = env.unwrapped._robot
    qpos = robot.data.qpos.copy()
    qpos[:2] = xy
    robot.set_state(qpos, np.zeros_like(robot.data.qvel))


def test_observation_structure_and_bounds(env: gym.Env) -> None:
    obs_dim = {"PointMazeU-v0": 2, "AntMazeU-v0": 27}[env.spec.id]
    space = env.observation_space
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert space["observation"].shape == (obs_dim,)
    for key in ("achieved_goal", "desired_goal"):
        assert space[key].dtype == np.float64
        assert np.all(space[key].low == -2.0) and np.all(space[key].high == 10.0)
    obs, info = env.reset(seed=0)
    assert "is_success" in info
    for _ in range(20):
        assert space.contains(obs)
        obs, *_, info = env.step(env.action_space.sample())
        assert "is_success" in info


def test_observation_hides_position(env: gym.Env) -> None:
    """The robot state must not contain x, y: moving the robot sideways leaves it unchanged."""
    obs, _ = env.reset(seed=0)
    robot = env.unwrapped._robot
    qpos = robot.data.qpos.copy()
    qpos[:2] += 1.0
    robot.set_state(qpos, robot.data.qvel.copy())
    moved = env.unwrapped._get_obs()
    np.testing.assert_allclose(moved["achieved_goal"], obs["achieved_goal"] + 1.0)
    np.testing.assert_array_equal(moved["observation"], obs["observation"])


@pytest.mark.parametrize("task_id", MAZE_IDS)
def test_walls_match_map(task_id: str) -> None:
    """Each wall cell of the map has one block of its size in the simulator, each extra wall one box, nothing else."""
    env = GoalMazeEnv(task_id)
    task, model = TASKS[task_id].env, env.model
    blocks, extra = {}, []
    for geom in range(model.ngeom):
        name, pos, size = model.geom(geom).name, model.geom_pos[geom], model.geom_size[geom]
        if name.startswith("block_"):
            cell = (round(pos[1] / task.scale) + task.origin_cell[0], round(pos[0] / task.scale) + task.origin_cell[1])
            blocks[cell] = size
        elif name.startswith("wall_"):
            extra.append((pos[0] - size[0], pos[1] - size[1], pos[0] + size[0], pos[1] + size[1]))
    env.close()
    walls = {(i, j) for i, row in enumerate(task.maze_map) for j, cell in enumerate(row) if cell == 1}
    assert set(blocks) == walls
    for size in blocks.values():
        np.testing.assert_allclose(size[:2], task.scale / 2)
    np.testing.assert_allclose(np.array(extra).reshape(-1, 4), np.array(task.extra_walls).reshape(-1, 4))


def test_goal_marker_follows_goal(env: gym.Env) -> None:
    env.reset(seed=0, options={"goal": (8.0, 4.0)})
    maze = env.unwrapped
    np.testing.assert_allclose(maze.data.site_xpos[maze._target_site][:2], (8.0, 4.0))


def test_start_near_origin(env: gym.Env) -> None:
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert np.all(np.abs(obs["achieved_goal"]) <= 0.1)


def test_seeded_resets(env: gym.Env) -> None:
    first, _ = env.reset(seed=3)
    env.step(env.action_space.sample())
    again, _ = env.reset(seed=3)
    other, _ = env.reset(seed=4)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    assert not np.array_equal(first["desired_goal"], other["desired_goal"])
    assert not np.array_equal(first["achieved_goal"], other["achieved_goal"])


def test_goals(env: gym.Env) -> None:
    env.reset(seed=0)
    goals = np.array([env.reset()[0]["desired_goal"] for _ in range(200)])
    assert np.all(goals >= -2.0) and np.all(goals <= 10.0)
    assert goals.std(axis=0).min() > 2.5
    in_wall = (goals[:, 0] < 6.0) & (goals[:, 1] > 2.0) & (goals[:, 1] < 6.0)
    assert np.any(in_wall), "the reference samples goals in walls too"
    eval_env = gym.make(env.spec.id, evaluate=True)
    for seed in range(3):
        assert eval_env.reset(seed=seed)[0]["desired_goal"].tolist() == [0.0, 8.0]
    eval_env.close()
    obs, _ = env.reset(options={"goal": (8.0, 4.0)})
    assert obs["desired_goal"].tolist() == [8.0, 4.0]


def test_sparse_reward_and_success(env: gym.Env) -> None:
    """-1 far from the goal, 0 within 2.5, and is_success agrees."""
    for goal, reward, success in [((0.0, 8.0), -1.0, False), ((0.0, 2.3), 0.0, True), ((2.7, 0.0), -1.0, False)]:
        env.reset(seed=0, options={"goal": goal})
        obs, r, _, _, info = env.step(np.zeros(env.action_space.shape))
        distance = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert r == reward and info["is_success"] == success == (distance <= 2.5)


def test_dense_reward() -> None:
    for env in (gym.make("PointMazeU-v0", reward_type="dense"), gym.make("AntMazeUDense-v0")):
        obs, _ = env.reset(seed=0, options={"goal": (0.0, 8.0)})
        obs, reward, *_, info = env.step(np.zeros(env.action_space.shape))
        assert reward == pytest.approx(-np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        assert not info["is_success"]
        env.close()
    with pytest.raises(ValueError, match="reward_type"):
        GoalMazeEnv("PointMazeU-v0", reward_type="shaped")


def test_compute_reward_batched(env: gym.Env) -> None:
    """compute_reward on a batch, reached as SB3's VecEnv reaches it, equals the rewards of the steps."""
    env.reset(seed=0, options={"goal": (0.0, 1.5)})
    achieved, desired, rewards = [], [], []
    for _ in range(50):
        obs, reward, *_ = env.step(env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
    compute_reward = env.get_wrapper_attr("compute_reward")
    batched = compute_reward(np.array(achieved), np.array(desired), [{}] * 50)
    assert batched.shape == (50,)
    np.testing.assert_array_equal(batched, rewards)
    relabelled = compute_reward(np.array(achieved), np.array(achieved)[::-1] + 3.0, [{}] * 50)
    assert set(relabelled) <= {-1.0, 0.0} and relabelled.min() == -1.0


def test_truncation_without_termination() -> None:
    """Sitting still far from the goal gives a full 500-step episode, truncated, never terminated."""
    env = gym.make("PointMazeU-v0", evaluate=True)
    steps = drive(env, [(0.0, 0.0)])
    env.close()
    assert len(steps) == 500
    assert not any(step[2] for step in steps)
    assert steps[-1][3] and not any(step[3] for step in steps[:-1])


def test_ant_never_terminates() -> None:
    env = gym.make("AntMazeU-v0")
    env.reset(seed=0)
    robot = env.unwrapped._robot
    qpos = robot.data.qpos.copy()
    qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # upside down: unhealthy for gymnasium's Ant
    robot.set_state(qpos, robot.data.qvel.copy())
    for _ in range(20):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated and not truncated
    env.close()


def test_ant_stays_upright_under_random_actions() -> None:
    """The reference's ant (torque 30, 0.1 s per step): gymnasium's gear 150 flips it within an episode."""
    env = gym.make("AntMazeU-v0")
    assert env.unwrapped._robot.dt == pytest.approx(0.1)
    assert np.all(env.unwrapped.model.actuator_gear[:, 0] == 30.0)
    env.action_space.seed(0)
    env.reset(seed=0)
    up = []
    for _ in range(500):
        obs, *_ = env.step(env.action_space.sample())
        w, x, y, z = obs["observation"][1:5]  # torso orientation; the body z axis points down when this is < 0
        up.append(1.0 - 2.0 * (x**2 + y**2))
    env.close()
    assert min(up) > 0.0


def test_point_crosses_maze() -> None:
    """A scripted point reaches the evaluation goal around the U within one episode, but not through the wall."""
    env = gym.make("PointMazeU-v0", evaluate=True)
    around = drive(env, [(8.0, 0.0), (8.0, 8.0), (0.0, 8.0)])
    through = drive(env, [(0.0, 8.0)])
    env.close()
    assert any(step[4]["is_success"] for step in around)
    assert around[-1][1] == 0.0
    assert not any(step[4]["is_success"] for step in through)
    assert max(step[0]["achieved_goal"][1] for step in through) < 2.0


@pytest.mark.parametrize("task_id", ["AntMazeW-v0", "AntMazeBottleneck-v0"])
def test_termination_at_the_next_multiple_of_ten_after_success(task_id: str) -> None:
    """Reaching the goal at step 3 ends the episode at step 10, terminated; leaving it again does not undo that."""
    env = gym.make(task_id, evaluate=True)
    env.reset(seed=0)
    goal = env.unwrapped.goal
    ends = []
    for step in range(1, 11):
        if step == 3:
            place(env, goal)
        if step == 5:
            place(env, goal + 5.0)
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        assert info["is_success"] == (step in (3, 4))
        ends.append(terminated or truncated)
    env.close()
    assert ends == [False] * 9 + [True]


def test_w_maze_start_cells_and_fixed_goal() -> None:
    task = TASKS["AntMazeW-v0"].env
    env = gym.make("AntMazeW-v0")
    starts = np.array([env.reset(seed=seed)[0]["achieved_goal"] for seed in range(60)])
    goals = {tuple(env.reset(seed=seed)[0]["desired_goal"]) for seed in range(5)}
    env.close()
    centres = np.array(task.start_cells())
    nearest = np.linalg.norm(starts[:, None] - centres[None], axis=-1).min(axis=1)
    assert np.all(nearest <= task.start_noise * np.sqrt(2))
    assert len({tuple(np.round(s / task.scale)) for s in starts}) > 20, "starts spread over the maze"
    assert goals == {(2.0, 7.0)}
    # the two left cells of the middle corridor, next to the goal, are free but never a start
    assert task.maze_map[4][1] == task.maze_map[5][1] == 0 and task.maze_map[4][2] == START
    assert np.all(np.linalg.norm(starts - np.array(task.cell_centre(4, 1)), axis=-1) > 1.0)


def test_bottleneck_gap_is_narrower_than_the_corridor() -> None:
    """A ray across the connecting corridor at y = 4 finds the 1.6 wide gap, a ray at y = 2.5 the full 4 units."""
    env = GoalMazeEnv("AntMazeBottleneck-v0")
    model, data = env.model, env.data
    mujoco.mj_forward(model, data)

    def free_span(y: float) -> float:
        """Width of the free interval around x = 7.95 at height y, measured with MuJoCo's ray casts (the ant is far)."""
        geom = np.zeros(1, dtype=np.int32)
        origin = np.array([7.95, y, 0.5])
        right = mujoco.mj_ray(model, data, origin, np.array([1.0, 0.0, 0.0]), None, 1, -1, geom)
        left = mujoco.mj_ray(model, data, origin, np.array([-1.0, 0.0, 0.0]), None, 1, -1, geom)
        return left + right

    gap, corridor = free_span(4.0), free_span(2.5)
    env.close()
    assert gap == pytest.approx(1.6)
    assert corridor == pytest.approx(4.0)
    assert gap < corridor


def test_bottleneck_goals_and_start() -> None:
    task = TASKS["AntMazeBottleneck-v0"]
    env = gym.make("AntMazeBottleneck-v0")
    assert env.spec.max_episode_steps == 600
    obs = [env.reset(seed=seed)[0] for seed in range(300)]
    env.close()
    goals = np.array([o["desired_goal"] for o in obs])
    assert np.all(goals >= -2.0) and np.all(goals <= 10.0)
    for wall in task.env.walls():
        assert not np.any(wall.contains(goals))
    assert np.any((goals[:, 0] > 6.0) & (np.abs(goals[:, 1] - 4.0) < 1.0)), "goals next to the bottleneck"
    assert np.all(np.abs([o["achieved_goal"] for o in obs]) <= task.env.start_noise)
    eval_env = gym.make("AntMazeBottleneck-v0", evaluate=True)
    assert eval_env.reset(seed=0)[0]["desired_goal"].tolist() == [0.0, 8.0]
    eval_env.close()


def test_large_u_maze() -> None:
    task = TASKS["AntMazeLargeU-v0"].env
    assert task.scale == 8.0 and task.extent() == (-12.0, -12.0, 28.0, 28.0)
    env = gym.make("AntMazeLargeU-v0", evaluate=True)
    assert env.reset(seed=0)[0]["desired_goal"].tolist() == [0.0, 16.0]
    for goal, success in [((4.9, 0.0), True), ((5.2, 0.0), False)]:
        obs, _ = env.reset(seed=0, options={"goal": goal})
        assert env.step(np.zeros(8))[4]["is_success"] == success
    train_env = gym.make("AntMazeLargeU-v0")
    goals = np.array([train_env.reset(seed=seed)[0]["desired_goal"] for seed in range(100)])
    assert np.all(goals >= -4.0) and np.all(goals <= 20.0) and goals.max() > 15.0
    env.close()
    train_env.close()


def test_stochastic_maze_moves_the_torso() -> None:
    """Without any action the torso drifts by the task's noise (0.05 per step); HRAC's random actions are an option."""
    env = gym.make("AntMazeStochasticU-v0")
    env.reset(seed=0)
    place(env, (0.0, 0.0))
    xy = [env.step(np.zeros(8))[0]["achieved_goal"] for _ in range(200)]
    steps = np.diff(np.array(xy), axis=0)
    assert 0.03 < steps.std() < 0.07
    env.close()

    def run(action: np.ndarray, seed: int) -> np.ndarray:
        env = gym.make("AntMazeStochasticU-v0", xy_noise_sigma=0.0, random_action_prob=1.0)
        env.reset(seed=seed)
        xy = np.array([env.step(action)[0]["achieved_goal"] for _ in range(20)])
        env.close()
        return xy

    # every action replaced by a random one: what the agent asked for does not matter, the seed does
    np.testing.assert_array_equal(run(np.ones(8), seed=1), run(-np.ones(8), seed=1))
    assert not np.array_equal(run(np.ones(8), seed=1), run(np.ones(8), seed=2))
    with pytest.raises(ValueError, match="random_action_prob"):
        GoalMazeEnv("AntMazeStochasticU-v0", random_action_prob=1.5)


def test_unknown_and_foreign_tasks() -> None:
    with pytest.raises(ValueError, match="Unknown task 'NoSuchMaze-v0'"):
        GoalMazeEnv("NoSuchMaze-v0")
    with pytest.raises(ValueError, match="'Reacher3D-v0' is a ReachSpec task"):
        GoalMazeEnv("Reacher3D-v0")
