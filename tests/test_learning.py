"""Learning regression test (issue 7): the HIRO core learns to reach the goal of a reduced point maze.

The task is ``tests/learning_envs.SMALL_U_MAZE``, PointMazeU-v0 at half size: the ball starts at (0, 0) and
must go around the wall of the U to the evaluation goal (0, 4); the straight line runs into the wall. A
HierarchicalTD3 with HIRO's settings (off-policy correction, relative subgoals every c = 10 steps, the
PointMazeU values of ``TASKS``) and a few settings sized for the small task trains for ``TRAIN_STEPS`` steps
on goals drawn over the whole corridor, then is evaluated the way the papers do: the deterministic policy,
``EVAL_EPISODES`` episodes on the fixed evaluation goal, success = ``info["is_success"]`` at the episode's
last step.

Seeds 0-9 of this configuration all end at success 1.0 after 50k steps; they first reach >= 0.8 between 10k
and 40k steps (median 15k) and, from 40k steps on, all stay >= 0.8. A 50k-step run takes about 2.5 minutes of
one CPU thread. With the low level's intrinsic reward negated, or with either level not training, success
stays 0. The per-seed numbers are in the docstring of ``test_hiro_reaches_the_goal_of_the_small_u_maze``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from learning_envs import make_small_maze

from sb3_hrl import HierarchicalTD3

HIRO_SMALL = dict(
    policy_kwargs=dict(net_arch=[64, 64]),  # PointMazeU: [300, 300]; about 5x faster on a CPU
    subgoal_range=4.0,  # PointMazeU: 10 on a maze twice the size; 10 steps of the ball cover up to 2
    learning_starts=1000,  # ten episodes of random subgoals and actions (PointMazeU: one of 500 steps)
    low_noise_sigma=0.3,  # PointMazeU: 1.0, the whole half-range of the +-1 actions
    high_noise_sigma=0.5,  # PointMazeU: 1.0 goal units on the maze twice the size
    actor_learning_rate=1e-3,  # PointMazeU: 1e-4 (HIRO's), too slow for this budget
    train_freq=2,  # PointMazeU: 1; a low-level step per 2 env steps (the high level keeps 1 per 10) halves the cost
)
"""Everything else is HierarchicalTD3's default, which is HIRO's PointMazeU-v0 configuration
(``hyperparams/hiro.yml``): critic lr 1e-3, batch 128, gamma 0.95 / 0.99, c = 10, one high-level update per
10 steps, correction ``"hiro"``, reward scales 0.1 (high) and 1.0 (low)."""

TRAIN_STEPS = 50_000
SEED = 0
EVAL_EPISODES = 10
MIN_SUCCESS = 0.8


def success_rate(model: HierarchicalTD3, n_episodes: int = EVAL_EPISODES, seed: int = 1000) -> float:
    """Fraction of ``n_episodes`` evaluation episodes (fixed goal, deterministic policy) whose last step succeeds.

    Episodes end by the 100-step limit or, once the goal has been reached, at the next multiple of 10 steps
    (the task's ``termination_period``); the start is drawn with noise from the seeds ``seed``, ``seed + 1``...
    """
    env = make_small_maze(evaluate=True)
    successes = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        state, episode_start, done = None, np.ones(1, dtype=bool), False
        while not done:
            action, state = model.predict(obs, state, episode_start, deterministic=True)
            episode_start = np.zeros(1, dtype=bool)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
    env.close()
    return float(np.mean(successes))


@pytest.fixture
def one_thread():
    """Train on one thread (the CI machine has two cores), as the timings of the docstrings were taken."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.mark.slow
def test_hiro_reaches_the_goal_of_the_small_u_maze(one_thread: None) -> None:
    """HIRO with ``HIRO_SMALL`` reaches success >= 0.8 after ``TRAIN_STEPS`` steps (seed ``SEED``).

    Seeds of this configuration: success on the evaluation goal every 5k steps (10 episodes each, start
    noise from other reset seeds than here) and the CPU time of the whole 50k-step run, evaluations
    included (one thread, on a 2-core machine shared with other work, torch 2.13 CPU):

    ====  =======================================  ========
    seed  success at 5k, 10k, ..., 50k steps       CPU time
    ====  =======================================  ========
    0     0.0 0.0 0.0 0.0 0.1 1.0 1.0 1.0 1.0 1.0  150 s
    1     0.0 0.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0  161 s
    2     0.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0  172 s
    3     0.0 0.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0  153 s
    4     0.0 0.0 1.0 0.9 0.3 1.0 1.0 1.0 1.0 1.0  153 s
    5     0.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0 1.0 1.0  156 s
    6     0.0 0.0 1.0 1.0 1.0 1.0 1.0 1.0 0.8 1.0  157 s
    7     0.0 0.0 0.0 0.0 1.0 1.0 0.8 0.9 1.0 1.0  190 s
    8     0.0 0.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0  167 s
    9     0.0 0.4 1.0 0.0 1.0 1.0 1.0 1.0 1.0 1.0  168 s
    ====  =======================================  ========

    The test fails (success 0.0 at 50k steps, seed 0) when the low level's intrinsic reward is negated
    (``SubgoalScheme.intrinsic_reward``), when the low level does not train (``_train_low`` a no-op) and when
    the high level does not train (``_train_high`` a no-op). The same configuration with 30k steps and a
    gradient step every env step (``train_freq=1``, as long to run) left seeds 3 and 5 of 0-7 at 0.6 and 0.1.
    """
    env = make_small_maze()
    model = HierarchicalTD3("MultiInputPolicy", env, seed=SEED, **HIRO_SMALL)
    # The task is not solved by the untrained policy (nor by standing still: the start is 4 from the goal).
    assert success_rate(model) == 0.0
    model.learn(TRAIN_STEPS)
    success = success_rate(model)
    env.close()
    assert success >= MIN_SUCCESS, (
        f"HIRO reached the goal of the small U maze in {success:.0%} of {EVAL_EPISODES} evaluation episodes "
        f"after {TRAIN_STEPS} steps (seed {SEED}); every checked seed reached 100%. A change has broken learning."
    )
