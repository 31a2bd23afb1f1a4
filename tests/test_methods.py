"""The method API: ``HierarchicalTD3(policy, env, method)`` and ``sb3_hrl.method_kwargs`` on any goal env."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv

from goal_envs import PlaneGoalEnv
from sb3_hrl import METHODS, HierarchicalTD3, method_kwargs
from sb3_hrl.envs import ALL_TASKS, STOCK_TASKS, TASKS
from sb3_hrl.envs.scale import fetch_box
from sb3_hrl.envs.tasks import FETCH
from sb3_hrl.methods import GCMR_FAST
from sb3_hrl.envs.wrappers import SuccessInfoWrapper
from sb3_hrl.presets import DERIVE_KEY, derived_block

HYPERPARAMS = Path(__file__).resolve().parents[1] / "hyperparams"
STOCK_ENVS = ("PointMaze_UMaze-v3", "FetchPush-v4", "FetchReach-v4")
# What marks each method as itself once built.
MARKERS = {
    "hiro": dict(correction="hiro", adjacency_coef=0.0, landmark_loss=None, gradient_penalty_coef=0.0),
    "hrac": dict(correction="hiro", adjacency_coef=20.0, landmark_loss=None),
    "higl": dict(correction="hiro", landmark_loss="higl", landmark_coef=20.0),
    "aclg": dict(correction="hiro", landmark_loss="aclg", rollout_planning_coef=0.0),
    "gcmr": dict(correction="model", landmark_loss=None, soft_relabel_norm="batch"),
    "aclg_gcmr": dict(correction="model", landmark_loss="aclg"),
    "aclg_gcmr_fast": dict(correction="model", landmark_loss="aclg", critic_updates_per_step=1, gradient_penalty_probes=2),
    "aclg_gcmr_reference": dict(correction="model", landmark_loss="aclg", critic_loss="huber", target_update="critic"),
}
# Start steps moved early and small sizes, so that every component of a method trains within 300 steps.
EARLY = dict(
    learning_starts=50, landmark_start_step=100, dynamics_start_step=100, gcmr_start_step=100, adjacency_train_freq=100,
    dynamics_train_freq=100, buffer_size=1000, high_buffer_size=1000, batch_size=16, high_batch_size=16,
    policy_kwargs=dict(net_arch=[16]), n_coverage_landmarks=5, n_novelty_landmarks=5, adjacency_epochs=1,
    adjacency_pairs_per_epoch=64, dynamics_kwargs=dict(hidden_size=16, max_epochs=1), landmark_initial_samples=50,
)  # fmt: skip


def test_the_method_names_are_the_issue_contract() -> None:
    assert set(METHODS) == set(MARKERS)


@pytest.mark.parametrize("env_id", STOCK_ENVS)
@pytest.mark.parametrize("method", MARKERS)
def test_every_method_builds_on_a_stock_env_with_no_other_argument(method: str, env_id: str) -> None:
    env = gym.make(env_id)
    model = HierarchicalTD3("MultiInputPolicy", env, method, buffer_size=10, high_buffer_size=10)
    for name, value in MARKERS[method].items():
        assert getattr(model, name) == value, name
    assert model.method == method
    stock = STOCK_TASKS[env_id].hyperparams
    assert (model.subgoal_freq, model.relative_subgoals) == (stock.subgoal_freq, stock.relative_subgoals)
    # The scale rules, not the constructor's defaults: a +-2.5 box on the 1-unit point maze, a box around the table.
    if env_id.startswith("PointMaze"):
        assert model.subgoal_range == 2.5 and model.subgoal_scheme.relative
    else:
        assert not model.subgoal_scheme.relative
        env.reset(seed=0)
        goal = env.unwrapped.goal
        assert np.all(model.subgoal_scheme.low <= goal) and np.all(goal <= model.subgoal_scheme.high)
    env.close()


@pytest.mark.parametrize("env_id", STOCK_ENVS)
@pytest.mark.parametrize("method", MARKERS)
def test_every_method_trains_through_the_method_api(method: str, env_id: str) -> None:
    model = HierarchicalTD3("MultiInputPolicy", gym.make(env_id), method, seed=0, **EARLY)
    model.learn(300)
    assert model.num_timesteps == 300 and model._n_high_updates > 0
    if MARKERS[method]["correction"] == "model":
        assert model.last_dynamics_fit is not None and model.gcmr_active
    if MARKERS[method].get("landmark_loss"):
        assert model.landmark_graph is not None and model.last_landmark_refresh is not None


def test_explicit_arguments_win_over_the_method() -> None:
    model = HierarchicalTD3("MultiInputPolicy", "PointMaze_UMaze-v3", "aclg", landmark_coef=3.0, subgoal_range=1.5)
    assert (model.landmark_coef, model.subgoal_range, model.landmark_loss) == (3.0, 1.5, "aclg")
    plain = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), buffer_size=10, high_buffer_size=10)
    assert plain.method is None and plain.landmark_loss is None  # no method: the constructor's defaults, as in SB3
    assert plain.subgoal_range is None


@pytest.mark.parametrize(
    "env_id", ["PointMazeU-v0", "AntMazeW-v0", "FetchPushGoal-v0", "PointMaze_Medium-v3", "FetchPush-v4"]
)
@pytest.mark.parametrize("method", MARKERS)
def test_python_and_zoo_read_the_same_values(method: str, env_id: str) -> None:
    """The zoo preset block and the Python API come from one table, so they cannot drift."""
    block = yaml.load((HYPERPARAMS / f"{method}.yml").read_text(), Loader=yaml.UnsafeLoader)[env_id]
    expected = {key: value for key, value in block.items() if key not in ("n_timesteps", "policy", "env_wrapper")}
    expected["policy_kwargs"] = eval(expected["policy_kwargs"])  # the zoo's convention for this key
    assert method_kwargs(method, env_id) == expected


def test_a_vec_env_and_an_env_outside_the_table() -> None:
    vec = DummyVecEnv([lambda: gym.make("PointMaze_Medium-v3")])
    assert method_kwargs("hiro", vec) == method_kwargs("hiro", "PointMaze_Medium-v3")
    # A bounded goal space outside the table: L is a third of the widest side (10 units here).
    values = method_kwargs("aclg", PlaneGoalEnv())
    assert values["subgoal_range"] == pytest.approx(2.5 * 10 / 3)
    assert values["landmark_clip_value"] == pytest.approx(-0.475 * 10 / 3 / 0.05, abs=1e-3)
    # An absolute-subgoal env outside the table takes the Fetch values of the table, with its own box.
    renamed = gym.make("FetchPush-v4").unwrapped
    renamed.spec = None
    fetch = method_kwargs("hiro", renamed)
    assert fetch["relative_subgoals"] is False and fetch["subgoal_freq"] == 5 and len(fetch["subgoal_centre"]) == 3


def test_unknown_method_and_unknown_scale_are_named() -> None:
    with pytest.raises(ValueError, match="Unknown method 'hac'.*'aclg_gcmr'"):
        HierarchicalTD3("MultiInputPolicy", "PointMaze_UMaze-v3", "hac")
    with pytest.raises(ValueError, match="subgoal_range=R"):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(bounded_goals=False), "aclg")
    values = method_kwargs("aclg", PlaneGoalEnv(bounded_goals=False), subgoal_range=5.0)
    assert values["landmark_shift"] == pytest.approx(1.0)  # L = 5.0 / 2.5


def test_a_subgoal_range_of_the_wrong_length_is_named() -> None:
    with pytest.raises(ValueError, match=r"subgoal_range has 3 value\(s\).*2 dimension\(s\)"):
        HierarchicalTD3("MultiInputPolicy", "PointMaze_UMaze-v3", "hiro", subgoal_range=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="subgoal_centre places a box of absolute subgoals"):
        HierarchicalTD3("MultiInputPolicy", "PointMaze_UMaze-v3", "hiro", subgoal_centre=[0.0, 0.0])


def test_save_and_load_keep_the_method_and_its_values(tmp_path: Path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", "PointMaze_UMaze-v3", "aclg", buffer_size=10, high_buffer_size=10)
    model.save(tmp_path / "m.zip")
    loaded = HierarchicalTD3.load(tmp_path / "m.zip")
    assert (loaded.method, loaded.landmark_shift, loaded.subgoal_range) == ("aclg", 0.5, 2.5)


def test_stock_tasks_match_the_registry_and_report_is_success() -> None:
    for env_id, task in STOCK_TASKS.items():
        assert gym.spec(env_id).max_episode_steps == task.max_episode_steps, env_id
    assert set(STOCK_TASKS) <= set(ALL_TASKS)
    env = SuccessInfoWrapper(gym.make("PointMaze_UMaze-v3"))
    observation, _ = env.reset(seed=0)
    env.unwrapped.point_env.set_state(np.r_[observation["desired_goal"], 0.0, 0.0][:2].copy(), np.zeros(2))
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["is_success"] is True and info["success"] is True


# Each registered id's listed sibling, by the id's name: the test's own map, so that it checks the rule rather than
# repeating it. The box of a Fetch env is its own (checked against its sampling region below).
SIBLINGS = {
    "PointMaze_": "PointMaze_UMaze-v3",
    "AntMaze_": "AntMaze_UMaze-v5",
    "FetchReach": "FetchReach-v4",
    "FetchPush": "FetchPush-v4",
    "FetchSlide": "FetchPush-v4",
    "FetchPickAndPlace": "FetchPickAndPlace-v4",
}
BOX = ("subgoal_range", "subgoal_centre")
# gymnasium-robotics' ids (sb3-hrl's FetchPushGoal-v0 and FetchPickAndPlaceGoal-v0 are tasks of their own).
REGISTERED = sorted(env_id for env_id in gym.registry if env_id.startswith(tuple(SIBLINGS)) and env_id not in TASKS)


def zoo_kwargs(env_id: str, method: str) -> dict:
    """The constructor arguments of the block the zoo derives for an id (the zoo keys dropped)."""
    block = derived_block(env_id, {DERIVE_KEY: method})
    kwargs = {key: value for key, value in block.items() if key not in ("n_timesteps", "policy", "env_wrapper")}
    kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])
    return kwargs


def test_the_walk_covers_every_kind() -> None:
    for prefix in SIBLINGS:
        assert sum(env_id.startswith(prefix) for env_id in REGISTERED) >= 2, prefix
    assert len(REGISTERED) >= 90 and "AntMaze_Medium_Diverse_GRDense-v4" in REGISTERED


@pytest.mark.parametrize("env_id", REGISTERED)
def test_every_registered_variant_gets_its_siblings_values(env_id: str) -> None:
    """Open, Dense, Diverse_G/GR, older versions: the listed sibling's values from Python and the zoo alike; the
    versions that need mujoco-py fail with gymnasium's error that names it."""
    sibling = next(value for prefix, value in SIBLINGS.items() if env_id.startswith(prefix))
    if gym.spec(env_id).entry_point.split(":")[-1].startswith("MujocoPy"):
        with pytest.raises(gym.error.DependencyNotInstalled, match="mujoco_py"):
            method_kwargs("aclg_gcmr", env_id)
        return
    values, expected = method_kwargs("aclg_gcmr", env_id), method_kwargs("aclg_gcmr", sibling)
    assert {k: v for k, v in values.items() if k not in BOX} == {k: v for k, v in expected.items() if k not in BOX}
    if env_id.startswith("Fetch"):
        env = gym.make(env_id)
        low, high = fetch_box(env, values["subgoal_freq"])
        assert values["subgoal_centre"] == pytest.approx((high + low) / 2, abs=1e-4)
        assert values["subgoal_range"] == pytest.approx((high - low) / 2, abs=1e-4)
        env.close()
    else:
        assert values["subgoal_range"] == expected["subgoal_range"]
    assert zoo_kwargs(env_id, "aclg_gcmr") == values


def test_prefixed_ids_and_envs_without_a_spec_get_the_values_of_their_id() -> None:
    assert method_kwargs("aclg", "sb3_hrl:AntMazeU-v0") == method_kwargs("aclg", "AntMazeU-v0")
    assert method_kwargs("aclg", "sb3_hrl:PointMazeU-v0")["adjacency_factor"] == 0.7
    for env_id in ("AntMazeU-v0", "PointMaze_Open-v3", "FetchReach-v4"):
        bare = gym.make(env_id).unwrapped
        bare.spec = None
        assert method_kwargs("aclg_gcmr", bare) == method_kwargs("aclg_gcmr", env_id), env_id


def test_fetch_reach_gets_the_fetch_values_and_the_box_of_its_targets() -> None:
    values = method_kwargs("aclg_gcmr", "FetchReach-v4")
    assert (values["relative_subgoals"], values["subgoal_freq"], values["low_noise_sigma"]) == (False, 5, FETCH.low_noise_sigma)
    # Targets are the gripper's start +- 0.15 on each axis, widened by 5 steps of 0.05.
    assert values["subgoal_range"] == pytest.approx([0.4, 0.4, 0.4])
    env = gym.make("FetchReach-v4")
    for seed in range(20):
        goal = env.reset(seed=seed)[0]["desired_goal"]
        assert np.all(np.abs(goal - values["subgoal_centre"]) <= values["subgoal_range"])
    # Relative subgoals, as a caller may ask for: no longer c = 10 and the maze values, but the Fetch family's.
    relative = method_kwargs("hiro", "FetchReach-v4", relative_subgoals=True)
    assert relative["subgoal_freq"] == 5 and relative["subgoal_range"] == pytest.approx(2.5 * 0.8 / 3)


def test_a_bounded_goal_box_with_absolute_subgoals_takes_the_absolute_family() -> None:
    values = method_kwargs("aclg", PlaneGoalEnv(), relative_subgoals=False)
    assert values["subgoal_range"] == [5.0, 5.0] and values["subgoal_centre"] == [0.0, 0.0]  # the goal space itself
    assert (values["subgoal_freq"], values["high_noise_sigma"], values["adjacency_margins"]) == (
        FETCH.subgoal_freq, FETCH.high_noise_sigma, list(FETCH.adjacency_margins)
    )
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), "hiro", relative_subgoals=False, buffer_size=10, high_buffer_size=10)
    assert not model.subgoal_scheme.relative and np.array_equal(model.subgoal_scheme.high, [5.0, 5.0])


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "AdroitHandDoor-v1"])
def test_a_non_goal_env_gets_the_same_named_error_with_and_without_a_method(env_id: str) -> None:
    with pytest.raises(ValueError, match="needs a goal-conditioned env") as without:
        HierarchicalTD3("MultiInputPolicy", gym.make(env_id))
    with pytest.raises(ValueError, match="needs a goal-conditioned env") as with_method:
        HierarchicalTD3("MultiInputPolicy", gym.make(env_id), "aclg")
    assert str(with_method.value) == str(without.value)


@pytest.mark.parametrize("env_id", ["HandReach-v3", "HandManipulateBlock-v1"])
def test_the_hand_envs_ask_for_the_subgoal_range(env_id: str) -> None:
    with pytest.raises(ValueError, match="unbounded.*Pass subgoal_range=R"):
        method_kwargs("hiro", env_id)
    values = method_kwargs("hiro", env_id, subgoal_range=0.1)  # L = 0.1 / 2.5: the other lengths follow it
    assert values["relative_subgoals"] and values["high_noise_sigma"] == pytest.approx(0.25 * 0.1 / 2.5)


@pytest.mark.parametrize("env_id", ["AntMazeU-v0", "PointMazeU-v0", "FetchPush-v4"])
def test_the_fast_preset_is_aclg_gcmr_with_only_its_sample_sizes_changed(env_id: str) -> None:
    paper, fast = method_kwargs("aclg_gcmr", env_id), method_kwargs("aclg_gcmr_fast", env_id)
    changed = {key for key in paper.keys() | fast.keys() if paper.get(key) != fast.get(key)}
    assert changed == set(GCMR_FAST)
    assert fast["dynamics_kwargs"] == {"max_updates": 250} and fast["critic_updates_per_step"] == 1
