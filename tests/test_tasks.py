"""Every registered task: the goal-env interface, seeding, success at a placed goal, cleanup, and a short zoo run."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_hrl.envs import TASKS, GoalTaskEnv, PushSpec, register_tasks

TASK_IDS = list(TASKS)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def registered() -> None:
    register_tasks()


@pytest.fixture(params=TASK_IDS)
def env(request: pytest.FixtureRequest) -> gym.Env:
    env = gym.make(request.param)
    yield env
    env.close()


def reached_goal(env: GoalTaskEnv, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The ``goal`` option that the state of ``obs`` already achieves."""
    k = env.task.success_dims
    if isinstance(env.task, PushSpec):  # the achieved goal is the puck relative to the goal
        return env.goal + obs["achieved_goal"][:k]
    return obs["achieved_goal"][:k]


def test_registration(env: gym.Env) -> None:
    task = TASKS[env.spec.id]
    assert env.spec.entry_point == task.env.entry_point
    assert env.spec.kwargs == {"task": env.spec.id}
    assert env.spec.max_episode_steps == task.max_episode_steps
    assert isinstance(env.unwrapped, GoalTaskEnv)


def test_spaces_and_steps(env: gym.Env) -> None:
    space = env.observation_space
    goal_dim = TASKS[env.spec.id].env.goal_dim
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert space["achieved_goal"].shape == space["desired_goal"].shape == (goal_dim,)
    obs, info = env.reset(seed=0)
    assert isinstance(info["is_success"], bool)
    for _ in range(10):
        assert space.contains(obs)
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(reward, float) and isinstance(info["is_success"], bool)
        assert not truncated


def test_seeded_resets_and_steps_are_reproducible(env: gym.Env) -> None:
    """The same seed and actions give the same episode, in a fresh env too: no randomness from elsewhere."""
    space = env.action_space
    actions = np.random.default_rng(0).uniform(space.low, space.high, (15, *space.shape))

    def episode(env: gym.Env, seed: int) -> list[np.ndarray]:
        obs, _ = env.reset(seed=seed)
        record = [np.concatenate([*obs.values(), [0.0]])]
        for action in actions:
            obs, reward, *_ = env.step(action)
            record.append(np.concatenate([*obs.values(), [reward]]))
        return record

    first = episode(env, 3)
    fresh = gym.make(env.spec.id)
    np.testing.assert_array_equal(episode(fresh, 3), first)
    np.testing.assert_array_equal(episode(env, 3), first)
    fresh.close()
    other, _ = env.reset(seed=4)
    assert not np.array_equal(np.concatenate(list(other.values())), first[0])


def far_goal(env: GoalTaskEnv, here: np.ndarray) -> np.ndarray:
    """A goal well away from ``here``: the farthest corner of a bounded goal space, else 100 units off."""
    low, high = env.observation_space["desired_goal"].low, env.observation_space["desired_goal"].high
    k = env.task.success_dims
    if np.all(np.isfinite(low[:k])) and np.all(np.isfinite(high[:k])):
        return np.where(here - low[:k] > high[:k] - here, low[:k], high[:k])
    return here + 100.0


def test_success_at_a_placed_goal(env: gym.Env) -> None:
    """A goal at the current state succeeds (reward 0 when still), one closer than the radius too, one beyond fails."""
    unwrapped = env.unwrapped
    radius = unwrapped.task.success_radius
    obs, _ = env.reset(seed=0)
    here = reached_goal(unwrapped, obs)
    _, info = env.reset(seed=0, options={"goal": far_goal(unwrapped, here)})
    assert not info["is_success"]
    direction = np.zeros_like(here)
    direction[0] = 1.0
    for offset, success in [(0.0, True), (0.5 * radius, True), (1.5 * radius, False)]:
        placed, info = env.reset(seed=0, options={"goal": here + offset * direction})
        np.testing.assert_allclose(reached_goal(unwrapped, placed), here, err_msg="the goal must not move the start")
        assert info["is_success"] == success
        _, reward, _, _, info = env.step(np.zeros(env.action_space.shape))
        assert info["is_success"] == success
        if unwrapped.reward_type == "sparse":
            assert reward == (0.0 if success else -1.0)
    with pytest.raises(ValueError, match="options\\['goal'\\]"):
        env.reset(options={"goal": np.zeros(unwrapped.goal_shape[0] + 1)})


def test_achieved_goal_moves_with_the_agent(env: gym.Env) -> None:
    obs, _ = env.reset(seed=0)
    start = obs["achieved_goal"]
    moved = 0.0
    for _ in range(30):
        obs, *_ = env.step(env.action_space.high)
        moved = max(moved, float(np.linalg.norm(obs["achieved_goal"] - start)))
    assert moved > 0.02


def test_compute_reward_is_batched_and_charges_the_action(env: gym.Env) -> None:
    """Batched compute_reward over a rollout, with the stored infos, equals the step rewards (action cost included)."""
    env.reset(seed=0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(20):
        obs, reward, terminated, _, info = env.step(env.action_space.sample())
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        if terminated:
            break
    compute_reward = env.get_wrapper_attr("compute_reward")
    batched = compute_reward(np.array(achieved), np.array(desired), np.array(infos, dtype=object))
    np.testing.assert_allclose(batched, rewards)
    spec = env.unwrapped.task
    assert all(("action_cost" in info) == (spec.action_cost > 0) for info in infos)
    without_cost = compute_reward(np.array(achieved), np.array(desired), [{}] * len(achieved))
    assert np.all(without_cost >= batched)


def test_evaluation_env(env: gym.Env) -> None:
    """The zoo's evaluation envs pass evaluate=True; mazes then replay their fixed evaluation goal."""
    eval_env = gym.make(env.spec.id, evaluate=True)
    goals = [eval_env.reset(seed=seed)[0]["desired_goal"] for seed in range(3)]
    spec = eval_env.unwrapped.task
    if hasattr(spec, "eval_goal"):
        assert all(goal.tolist() == list(spec.eval_goal) for goal in goals)
    eval_env.close()


def test_full_episode_is_truncated_at_the_time_limit(env: gym.Env) -> None:
    obs, _ = env.reset(seed=0)
    env.reset(seed=0, options={"goal": far_goal(env.unwrapped, reached_goal(env.unwrapped, obs))})
    length = 0
    while True:
        *_, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape))
        length += 1
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert length == TASKS[env.spec.id].max_episode_steps


def test_no_temporary_model_files_are_left() -> None:
    before = set(Path(tempfile.gettempdir()).glob("*.xml"))
    for task_id in TASK_IDS:
        gym.make(task_id).close()
    assert set(Path(tempfile.gettempdir()).glob("*.xml")) == before


@pytest.mark.slow
def test_task_images_render(tmp_path: Path) -> None:
    """``python -m sb3_hrl.plot task`` writes a PNG with MuJoCo's offscreen renderer (EGL)."""
    out = tmp_path / "maze.png"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    args = [sys.executable, "-m", "sb3_hrl.plot", "task", "--env", "AntMazeBottleneck-v0", "--out", str(out)]
    args += ["--size", "64"]
    result = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    assert out.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")


@pytest.mark.slow
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_zoo_trains_on_the_task(task_id: str, tmp_path: Path) -> None:
    """`rl_zoo3.train --algo hier_td3 --env ID` as a new user runs it (the shipped default config): past the
    random warm-up, through one evaluation episode on the fixed evaluation goal. The subprocess sees the
    installed package: reinstall after editing."""
    steps = TASKS[task_id].hyperparams.learning_starts + 100
    args = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "hier_td3", "--env", task_id, "--num-threads", "1",
        "-n", str(steps), "--eval-freq", str(steps), "--eval-episodes", "1", "-f", str(tmp_path / "logs"),
        "--seed", "0",
    ]  # fmt: skip
    result = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, f"{result.stdout[-2000:]}\n{result.stderr[-3000:]}"
    assert "evaluation env uses the fixed evaluation goal" in result.stdout
    run_dir = tmp_path / "logs" / "hier_td3" / f"{task_id}_1"
    assert (run_dir / f"{task_id}.zip").is_file()
    assert (run_dir / "evaluations.npz").is_file()
