import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalState, HierarchicalTD3
from sb3_hrl.benchmark.dispatch import DispatchCounter

SMALL = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=16, high_batch_size=16, subgoal_freq=5, seed=0)


def test_non_goal_env_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="goal-conditioned env.*'observation', 'achieved_goal' and 'desired_goal'"):
        HierarchicalTD3("MultiInputPolicy", gym.make("Pendulum-v1"))


class _MissingGoalEnv(PlaneGoalEnv):
    def __init__(self, drop: str | None = None, goal_dim: int = 2) -> None:
        super().__init__()
        entries = dict(self.observation_space.spaces)
        if drop:
            del entries[drop]
        entries["desired_goal"] = spaces.Box(-5, 5, (goal_dim,))
        self.observation_space = spaces.Dict(entries)


def test_dict_without_goal_keys_or_with_mismatched_goals_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"lacks \['achieved_goal'\]"):
        HierarchicalTD3("MultiInputPolicy", _MissingGoalEnv(drop="achieved_goal"))
    with pytest.raises(ValueError, match="same shape"):
        HierarchicalTD3("MultiInputPolicy", _MissingGoalEnv(goal_dim=3))


def test_unbounded_goal_space_needs_a_subgoal_range() -> None:
    with pytest.raises(ValueError, match="subgoal_range"):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(bounded_goals=False))
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(bounded_goals=False), subgoal_range=2.0)


@pytest.mark.parametrize(("key", "value"), [("correction", "hiro2"), ("subgoal_freq", 0), ("high_noise_sigma", -1.0)])
def test_bad_configuration_is_a_clear_error(key: str, value: object) -> None:
    with pytest.raises(ValueError, match=key):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{key: value})


def _low_rows(model: HierarchicalTD3) -> dict[str, th.Tensor]:
    ring = model.replay_buffer.low.ring
    return {k: v[: len(ring)] for k, v in ring.data.items()}


def test_collection_writes_consistent_steps_and_segments() -> None:
    """20-step episodes with c = 3: six full segments and one of 2 steps per episode."""
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(max_steps=20), learning_starts=10_000, **{**SMALL, "subgoal_freq": 3})
    model.learn(40)
    low, high = _low_rows(model), model.replay_buffer.high.ring
    assert len(model.replay_buffer.low) == 40 and len(high) == 14
    lengths = high.data["length"][:14].tolist()
    assert lengths == [3, 3, 3, 3, 3, 3, 2] * 2
    start = 0
    for row, length in enumerate(lengths):
        steps = slice(start, start + length)
        np.testing.assert_allclose(high.data["observations"][row, :length], low["observation"][steps])
        np.testing.assert_allclose(high.data["actions"][row, :length], low["action"][steps])
        np.testing.assert_allclose(high.data["achieved_goals"][row, length], low["next_achieved_goal"][start + length - 1])
        # the relative subgoal held by the low level keeps its target ag_t + sg_t fixed within the segment
        targets = low["subgoal"][steps] + low["achieved_goal"][steps]
        np.testing.assert_allclose(targets, targets[:1].expand_as(targets), atol=1e-5)
        np.testing.assert_allclose(low["subgoal"][start], high.data["subgoal"][row])
        assert high.data["reward"][row].item() == pytest.approx(-0.1 * length)  # never within 0.5 of the goal at random
        start += length
    assert high.data["terminal"][:14].sum() == 0  # time-limit ends are truncations
    assert low["terminal"].sum() == 0


def test_training_updates_both_levels_and_logs() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), learning_starts=50, **SMALL)
    low_before = [p.clone() for p in model.policy.low.actor.parameters()]
    high_before = [p.clone() for p in model.policy.high.actor.parameters()]
    model.learn(200)
    assert model._n_high_updates == (200 - 50) // model.high_train_freq
    assert any(not th.equal(a, b) for a, b in zip(low_before, model.policy.low.actor.parameters()))
    assert any(not th.equal(a, b) for a, b in zip(high_before, model.policy.high.actor.parameters()))
    logged = model.logger.name_to_value
    for key in ("train/high_critic_loss", "train/high_actor_loss", "train/low_critic_loss", "train/low_actor_loss", "train/low_intrinsic_reward"):
        assert key in logged and np.isfinite(logged[key])


def test_predict_carries_the_subgoal_clock_in_state() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    env = PlaneGoalEnv()
    obs, _ = env.reset(seed=1)
    action, state = model.predict(obs, deterministic=True)
    assert action.shape == (2,) and isinstance(state, HierarchicalState)
    proposals = 1
    for t in range(1, 12):
        prev_sg, prev_ag = state.subgoal, state.achieved_goal
        obs, *_ = env.step(action)
        action, state = model.predict(obs, state=state, episode_start=np.array([False]), deterministic=True)
        if t % model.subgoal_freq == 0:
            proposals += 1
            assert state.steps.tolist() == [1]
        else:
            np.testing.assert_allclose(state.subgoal, prev_sg + prev_ag - obs["achieved_goal"][None], atol=1e-5)
            assert state.steps.tolist() == [t % model.subgoal_freq + 1]
    assert proposals == 3
    _, restarted = model.predict(obs, state=state, episode_start=np.array([True]))
    assert restarted.steps.tolist() == [1]


def test_evaluate_policy_runs_the_hierarchy() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    mean_reward, _ = evaluate_policy(model, make_vec_env(PlaneGoalEnv, n_envs=2), n_eval_episodes=4)
    assert -20.0 <= mean_reward <= 0.0


def test_each_env_has_its_own_segment_clock() -> None:
    """With 2 envs the segments of each env hold consecutive time steps of that env only."""
    env = make_vec_env(PlaneGoalEnv, n_envs=2, env_kwargs=dict(max_steps=20))
    model = HierarchicalTD3("MultiInputPolicy", env, learning_starts=20, gradient_steps=2, **SMALL)
    model.learn(200)
    high = model.replay_buffer.high.ring
    assert len(high) == 200 // model.subgoal_freq
    times = high.data["observations"][: len(high), :, 0] * 20  # the observation is t / max_steps
    np.testing.assert_allclose(times[:, 1:] - times[:, :-1], np.ones_like(times[:, 1:]), atol=1e-4)


def _state(model: HierarchicalTD3) -> dict[str, th.Tensor]:
    params = model.get_parameters()
    flat = {}
    for name, sd in params.items():
        for key, value in sd.items():
            if isinstance(value, th.Tensor):
                flat[f"{name}/{key}"] = value
            elif key == "state":
                for pid, pstate in value.items():
                    for skey, svalue in pstate.items():
                        flat[f"{name}/state/{pid}/{skey}"] = th.as_tensor(svalue)
    return flat


def test_save_load_restores_every_network_and_optimizer(tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), learning_starts=30, **SMALL)
    model.learn(120)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = HierarchicalTD3.load(tmp_path / "model.zip", env=PlaneGoalEnv())
    before, after = _state(model), _state(loaded)
    assert set(before) == set(after)
    assert {"policy.high.actor_optimizer", "policy.low.critic_optimizer"} <= set(model.get_parameters())
    assert any("policy/high.critic_target" in key for key in before)
    for key in before:
        assert th.equal(before[key], after[key]), key
    assert loaded.subgoal_freq == 5 and loaded.subgoal_scheme.high.tolist() == model.subgoal_scheme.high.tolist()
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    for level in ("low", "high"):
        ring, ring_loaded = getattr(model.replay_buffer, level).ring, getattr(loaded.replay_buffer, level).ring
        assert ring.pos == ring_loaded.pos
        for key in ring.data:
            assert th.equal(ring.data[key], ring_loaded.data[key])
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded.num_timesteps == 180 and len(loaded.replay_buffer.low) == 180


def test_loading_a_foreign_replay_buffer_is_a_clear_error(tmp_path) -> None:
    from stable_baselines3.common.save_util import save_to_pkl

    save_to_pkl(tmp_path / "other.pkl", {"not": "a buffer"})
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    with pytest.raises(ValueError, match="HierarchicalReplayBuffer"):
        model.load_replay_buffer(tmp_path / "other.pkl")


def test_trains_on_a_stock_gymnasium_robotics_task() -> None:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("PointMaze_UMaze-v3", continuing_task=False)
    model = HierarchicalTD3("MultiInputPolicy", env, subgoal_range=2.0, learning_starts=20, **SMALL)
    model.learn(60)
    assert len(model.replay_buffer.high) == 60 // model.subgoal_freq


GUIDED = dict(
    adjacency_train_freq=200,
    adjacency_epochs=2,
    adjacency_pairs_per_epoch=256,
    landmark_start_step=150,
    landmark_refresh_freq=50,
    n_coverage_landmarks=8,
    n_novelty_landmarks=4,
    landmark_initial_samples=64,
    learning_starts=50,
)
PRESETS = {
    "hrac": dict(adjacency_coef=20.0),
    "higl": dict(landmark_loss="higl", landmark_coef=20.0),
    "aclg": dict(landmark_loss="aclg", adjacency_coef=20.0),
}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_guided_configurations_train_log_and_round_trip(preset: str, tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL, **GUIDED, **PRESETS[preset])
    model.learn(400, log_interval=10_000)  # no dump, so every recorded key is still in the logger
    logged = model.logger.name_to_value
    expected = {"hrac": ["train/adjacency_loss"], "higl": ["train/landmark_loss"], "aclg": ["train/adjacency_loss", "train/landmark_loss"]}
    landmark_keys = ["landmarks/n_coverage", "landmarks/n_novelty", "landmarks/mean_path_value", "landmarks/goal_fraction"]
    for key in expected[preset] + (landmark_keys if preset != "hrac" else []):
        assert key in logged, key
    assert model.adjacency_memory.n_cells > 1
    model.save(tmp_path / "model.zip")
    loaded = HierarchicalTD3.load(tmp_path / "model.zip", env=PlaneGoalEnv())
    for a, b in zip(model.adjacency_network.state_dict().values(), loaded.adjacency_network.state_dict().values()):
        assert th.equal(a, b)
    assert loaded.adjacency_memory.n_adjacent_pairs == model.adjacency_memory.n_adjacent_pairs
    if preset != "hrac":
        for a, b in zip(model.rnd.state_dict().values(), loaded.rnd.state_dict().values()):
            assert th.equal(a, b)
        assert loaded.landmark_graph.n_landmarks == model.landmark_graph.n_landmarks > 0
        assert th.equal(loaded.landmark_graph.landmarks, model.landmark_graph.landmarks)
        assert th.equal(loaded.novelty_queue.observations, model.novelty_queue.observations)
    loaded.learn(60, reset_num_timesteps=False)


def test_the_adjacency_network_is_refit_on_schedule() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL, **GUIDED, **PRESETS["hrac"])
    before = [p.clone() for p in model.adjacency_network.parameters()]
    model.learn(150)
    assert all(th.equal(a, b) for a, b in zip(before, model.adjacency_network.parameters()))
    model.learn(100, reset_num_timesteps=False, log_interval=10_000)
    assert any(not th.equal(a, b) for a, b in zip(before, model.adjacency_network.parameters()))
    assert "train/adjacency_network_loss" in model.logger.name_to_value


def test_landmark_callback_is_added_once() -> None:
    from sb3_hrl.callbacks import LandmarkGraphCallback

    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL, **GUIDED, **PRESETS["aclg"])
    refreshes = []
    refresh = model.refresh_landmarks
    model.refresh_landmarks = lambda: refreshes.append(model.num_timesteps) or refresh()
    mine = LandmarkGraphCallback()
    model.learn(160, callback=[mine])
    assert mine.n_calls == 160 and model.landmark_graph.n_landmarks > 0
    assert refreshes == [150]  # one schedule: the user's callback, no second one added
    model.learn(60, reset_num_timesteps=False)
    assert refreshes == [150, 200]  # added by itself when the user passes none


def test_bfloat16_landmark_values_stay_close_to_float32_and_build_a_float32_graph() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL, **GUIDED, **PRESETS["aclg"], landmark_precision="bfloat16")
    model.learn(200, log_interval=10_000)
    graph = model.landmark_graph
    assert graph.n_landmarks > 0 and graph.edges.dtype == graph.closure.dtype == th.float32
    assert th.isfinite(th.tensor(model.logger.name_to_value["landmarks/mean_path_value"]))
    obs, ag = graph.landmark_obs, graph.landmark_ag
    with th.no_grad():
        reduced = model.landmark_value(obs, ag, ag.flip(0))
        model.precisions["landmark_precision"] = "float32"
        full = model.landmark_value(obs, ag, ag.flip(0))
    assert reduced.dtype == th.float32
    assert not th.equal(reduced, full)  # the autocast took effect
    th.testing.assert_close(reduced, full, rtol=0.03, atol=0.03 * float(full.abs().max()))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(landmark_loss="pig"), "landmark_loss"),
        (dict(landmark_loss="aclg", landmark_precision="float16"), "landmark_precision"),
        (dict(landmark_loss="aclg", n_coverage_landmarks=2000), "n_coverage_landmarks"),
        (dict(adjacency_coef=1.0, adjacency_factor=0.1), "adjacency_factor"),
        (dict(adjacency_coef=-1.0), "adjacency_coef"),
    ],
)
def test_bad_guidance_configuration_is_a_clear_error(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **kwargs)


def test_loading_a_zip_of_another_algorithm_or_a_broken_file_is_a_clear_error(tmp_path) -> None:
    from stable_baselines3 import TD3

    TD3("MlpPolicy", "Pendulum-v1", buffer_size=10).save(tmp_path / "td3.zip")
    with pytest.raises(ValueError, match="not saved by HierarchicalTD3.*TD3Policy"):
        HierarchicalTD3.load(tmp_path / "td3.zip")
    (tmp_path / "garbage.zip").write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match="wasn't a zip-file"):
        HierarchicalTD3.load(tmp_path / "garbage.zip")
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL).save(tmp_path / "model.zip")
    data = (tmp_path / "model.zip").read_bytes()
    (tmp_path / "truncated.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="wasn't a zip-file|truncated"):
        HierarchicalTD3.load(tmp_path / "truncated.zip")


def test_an_interrupted_save_keeps_the_previous_file(tmp_path, monkeypatch) -> None:
    import stable_baselines3.common.base_class as base_class

    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **SMALL)
    model.save(tmp_path / "model")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]
    previous = (tmp_path / "model.zip").read_bytes()

    def crash(save_path, **kwargs) -> None:
        with open(save_path, "wb") as f:
            f.write(b"half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(base_class, "save_to_zip_file", crash)
    with pytest.raises(KeyboardInterrupt):
        model.save(tmp_path / "model.zip")
    assert (tmp_path / "model.zip").read_bytes() == previous
    HierarchicalTD3.load(tmp_path / "model.zip")


class _NaNRewardEnv(PlaneGoalEnv):
    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, float("nan") if self.t > 12 else reward, terminated, truncated, info


class _NaNObservationEnv(PlaneGoalEnv):
    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if self.t == 7:
            obs["observation"][:] = np.inf
        return obs, reward, terminated, truncated, info


def test_non_finite_env_values_stop_collection_before_anything_is_stored() -> None:
    for env, key in ((_NaNRewardEnv(), "reward"), (_NaNObservationEnv(), "observation")):
        for mode in ("raise", "skip"):
            model = HierarchicalTD3("MultiInputPolicy", env, learning_starts=5, on_non_finite=mode, **SMALL)
            with pytest.raises(FloatingPointError, match=f"non-finite '{key}' \\(envs \\[0\\]\\).*nothing was stored"):
                model.learn(400)
            stored = len(model.replay_buffer.low)
            assert stored == model.num_timesteps - 1 < 20
            rows = model.replay_buffer.high.ring.data["reward"][: len(model.replay_buffer.high)]
            assert th.isfinite(rows).all()


def _poison_high_rewards(model: HierarchicalTD3) -> None:
    """A NaN that reaches a loss (as a diverged network would produce), past the env's checks."""
    model.replay_buffer.high.ring.data["reward"][:] = float("nan")


def test_non_finite_values_stop_training_with_a_message_and_untouched_weights() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), learning_starts=5, high_train_freq=1, **SMALL)
    model.learn(30)
    _poison_high_rewards(model)
    weights = [p.clone() for p in model.policy.high.critic.parameters()]
    with pytest.raises(FloatingPointError, match="high_critic_loss is nan") as error:
        model.learn(10, reset_num_timesteps=False)
    assert "previous step" in str(error.value)
    assert all(th.equal(a, b) for a, b in zip(weights, model.policy.high.critic.parameters()))


def test_skip_mode_skips_non_finite_updates_and_keeps_training() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), learning_starts=5, high_train_freq=1, on_non_finite="skip", **SMALL)
    model.learn(30)
    _poison_high_rewards(model)
    model.learn(20, reset_num_timesteps=False)
    assert model._n_skipped_updates > 0 and model.logger.name_to_value["train/skipped_updates"] == model._n_skipped_updates
    assert all(th.isfinite(p).all() for p in model.policy.parameters())
    assert np.isfinite(model.logger.name_to_value["train/low_critic_loss"])  # the low level's reward is intrinsic


def test_a_critic_step_reads_its_loss_once_and_skips_a_non_finite_penalty_once() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), learning_starts=20, on_non_finite="skip", **SMALL)
    model.learn(30)
    batch = model.replay_buffer.low.sample(8, model._generator)
    _, target = model._low_targets(batch)
    inputs, low = model._low_inputs(batch), model.policy.low
    counter = DispatchCounter()
    with counter:
        model._critic_step(low, inputs, batch.action, target, "low_critic_loss")
    assert dict(counter.syncs) == {"all": 1}  # the non-finite guard's one read; no second read of the same loss
    weights = [p.clone() for p in low.critic.parameters()]
    value = model._critic_step(low, inputs, batch.action, target, "low_critic_loss", extra=th.tensor(float("nan")))
    assert np.isfinite(value) and model._n_skipped_updates == 1
    assert all(th.equal(a, b) for a, b in zip(weights, low.critic.parameters()))


class _BrokenDynamics:
    is_trained = True

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        return th.full_like(state, float("nan"))


def test_a_non_finite_model_prediction_is_named() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), correction="model", learning_starts=20, **SMALL)
    model.learn(30)
    model.dynamics = _BrokenDynamics()
    batch = model.replay_buffer.high.sample(4, model._generator)
    with pytest.raises(FloatingPointError, match="correction='model' at step 30: The dynamics model predicted a non-finite"):
        model._relabel(batch)
    model.on_non_finite = "skip"
    subgoal, _ = model._relabel(batch)
    assert th.equal(subgoal, batch.subgoal) and model._n_skipped_updates == 1


def test_a_fixed_seed_gives_identical_training() -> None:
    def run() -> tuple[dict, list[th.Tensor]]:
        model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**SMALL, "seed": 7}, **GUIDED, **PRESETS["aclg"])
        model.learn(300, log_interval=10_000)
        return dict(model.logger.name_to_value), [p.detach().clone() for p in model.policy.parameters()]

    (logs_a, weights_a), (logs_b, weights_b) = run(), run()
    assert "train/landmark_loss" in logs_a and logs_a == logs_b
    assert all(th.equal(a, b) for a, b in zip(weights_a, weights_b))


class LossTrace(BaseCallback):
    """Every logged train/ value after every env step (the logger's running means before a dump)."""

    def __init__(self) -> None:
        super().__init__()
        self.trace: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        self.trace.append({k: v for k, v in self.model.logger.name_to_value.items() if k.startswith("train/")})
        return True


@pytest.mark.slow
def test_a_fixed_seed_gives_identical_losses_with_every_feature_on_a_mujoco_task() -> None:
    """ACLG+GCMR on PointMazeU-v0 (MuJoCo, TimeFeatureWrapper) with the graph, the adjacency network, the
    dynamics model, the model-based correction, the penalty and the planning term all working within 1,500
    steps: two runs with one seed log the same losses at every step and end with the same weights."""
    from sb3_hrl.envs.wrappers import TimeFeatureWrapper

    import sb3_hrl  # noqa: F401  (registers the tasks)

    early = dict(learning_starts=100, landmark_start_step=300, dynamics_start_step=300, gcmr_start_step=300)
    kwargs = dict(
        policy_kwargs=dict(net_arch=[16]), batch_size=16, high_batch_size=8, seed=3, correction="model",
        soft_relabel_shift=1.0, gradient_penalty_coef=1.0, rollout_planning_coef=1e-3, rollout_planning_freq=2,
        landmark_loss="aclg", adjacency_coef=1.0, adjacency_train_freq=500, adjacency_epochs=1,
        n_coverage_landmarks=4, n_novelty_landmarks=4, landmark_refresh_freq=100, dynamics_train_freq=500,
        dynamics_kwargs=dict(hidden_size=16, max_epochs=2), **early,
    )  # fmt: skip

    def run() -> tuple[list[dict[str, float]], list[th.Tensor]]:
        env = make_vec_env("PointMazeU-v0", n_envs=1, seed=3, wrapper_class=TimeFeatureWrapper)
        model = HierarchicalTD3("MultiInputPolicy", env, **kwargs)
        trace = LossTrace()
        model.learn(1500, callback=trace)
        modules = (model.policy, model.dynamics, model.adjacency_network, model.rnd)
        return trace.trace, [t.detach().clone() for m in modules for t in (*m.parameters(), *m.buffers())]

    (trace_a, weights_a), (trace_b, weights_b) = run(), run()
    seen = set().union(*trace_a)
    keys = ("low_critic_loss", "high_critic_loss", "relabel_shift", "gradient_penalty", "osrp_loss", "landmark_loss")
    for key in (*keys, "adjacency_loss", "dynamics_nll"):
        assert f"train/{key}" in seen, key
    assert trace_a == trace_b
    assert all(th.equal(a, b) for a, b in zip(weights_a, weights_b, strict=True))
