"""GCMR inside HierarchicalTD3: schedules, gating, logging, save/load and configuration errors."""

import io
import warnings
import zipfile
from pathlib import Path

import pytest
import torch as th
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.logger import KVWriter, Logger

from goal_envs import PlaneGoalEnv
import sb3_hrl
from sb3_hrl import DynamicsTrainingCallback, HierarchicalTD3, gcmr
from sb3_hrl.hier_td3.save_util import DYNAMICS_DEFAULTS_BEFORE_0_2

GCMR = dict(
    policy_kwargs=dict(net_arch=[16, 16]),
    batch_size=16,
    high_batch_size=8,
    subgoal_freq=4,
    learning_starts=50,
    correction="model",
    soft_relabel_shift=1.0,
    gradient_penalty_coef=1.0,
    gradient_penalty_probes=2,
    rollout_planning_coef=1e-2,
    rollout_planning_freq=3,
    dynamics_start_step=150,
    dynamics_train_freq=100,
    gcmr_start_step=200,
    dynamics_kwargs=dict(hidden_size=16, max_epochs=3, batch_size=64),
    seed=0,
)


class Recorder(KVWriter):
    """Keeps every value the logger dumps."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        self.values.update(key_values)


def test_gcmr_trains_on_its_schedule_and_logs_every_key() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    recorder = Recorder()
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    model.learn(199)
    # before gcmr_start_step: one critic update per gradient step, model trained once at step 150
    assert model._n_low_critic_updates == model._n_updates
    assert model.dynamics.is_trained and model.last_dynamics_fit == 150
    critic_updates, steps = model._n_low_critic_updates, model._n_updates
    model.learn(101, reset_num_timesteps=False)
    logged = {**recorder.values, **model.logger.name_to_value}
    assert model.last_dynamics_fit == 250
    # active: critic_updates_per_step = 5 critic updates per gradient step
    assert model._n_low_critic_updates - critic_updates == 5 * (model._n_updates - steps)
    for key in (
        "train/dynamics_nll",
        "train/dynamics_holdout_mse",
        "train/relabel_shift",
        "train/gradient_penalty",
        "train/reward_lipschitz_bound",
        "train/osrp_loss",
        "dynamics/holdout_nll",
        "dynamics/calibration",
        "dynamics/logvar_at_bound",
        "dynamics/weight_norm",
        "dynamics/updates",
    ):
        assert key in logged and logged[key] == logged[key], key  # present and not NaN
    assert logged["train/reward_lipschitz_bound"] > 0
    # one model-health row per training round (150 and 250), the last one what the logger got
    assert [row["step"] for row in model.dynamics_history] == [150, 250]
    assert model.dynamics_history[-1]["calibration"] == logged["dynamics/calibration"]
    assert set(model.dynamics_history[-1]) == set(gcmr.HEALTH_COLUMNS)


def test_the_dynamics_callback_is_added_once() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "dynamics_start_step": 10_000})
    own = DynamicsTrainingCallback(train_freq=30, start_step=60)
    model.learn(100, callback=CallbackList([own]))
    assert model.last_dynamics_fit == 90  # the given schedule (60, 90), not the model's
    assert model.dynamics.is_trained


def test_a_checkpoint_holds_the_round_of_its_own_step_so_a_resume_keeps_the_schedule(tmp_path) -> None:
    """The model's own schedules run before the user's callbacks: a checkpoint saved at a round's step already
    holds that round, and the resumed run trains at 350 as an unbroken one would, not again at 251."""
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    model.learn(250, callback=CheckpointCallback(save_freq=250, save_path=str(tmp_path), name_prefix="ck"))
    resumed = HierarchicalTD3.load(tmp_path / "ck_250_steps.zip", env=PlaneGoalEnv())
    assert resumed.last_dynamics_fit == 250
    resumed.learn(110, reset_num_timesteps=False)
    assert [row["step"] for row in resumed.dynamics_history] == [150, 250, 350]


def test_save_and_load_keep_the_ensemble_and_its_scaler(tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR)
    model.learn(160)
    model.save(tmp_path / "gcmr.zip")
    loaded = HierarchicalTD3.load(tmp_path / "gcmr.zip", env=PlaneGoalEnv())
    saved_state, loaded_state = model.dynamics.state_dict(), loaded.dynamics.state_dict()
    assert {"input_mean", "input_std", "state_low", "state_high", "n_fits"} <= set(loaded_state)
    for key, value in saved_state.items():
        assert th.equal(value, loaded_state[key]), key
    assert loaded.dynamics.is_trained and loaded.last_dynamics_fit == model.last_dynamics_fit
    saved_opt = model.dynamics.optimizer.state_dict()["state"]
    loaded_opt = loaded.dynamics.optimizer.state_dict()["state"]
    assert th.equal(saved_opt[0]["exp_avg"], loaded_opt[0]["exp_avg"])
    assert loaded.dynamics_history == model.dynamics_history and len(loaded.dynamics_history) == 1


@pytest.mark.filterwarnings("ignore:.*lies after the end")
def test_a_zip_saved_before_target_scaling_loads_as_it_ran_and_trains_on() -> None:
    """tests/data/gcmr_v0.1.0.zip: the GCMR settings above, 260 steps, saved by sb3-hrl 0.1.0 before the dynamics
    model scaled its targets or kept a health record."""
    path = Path(__file__).parent / "data" / "gcmr_v0.1.0.zip"
    with zipfile.ZipFile(path) as archive:
        saved = th.load(io.BytesIO(archive.read("dynamics.pth")), weights_only=True)
    assert "target_std" not in saved
    with pytest.warns(UserWarning, match="saved before sb3-hrl 0.2.0") as caught:
        loaded = HierarchicalTD3.load(path, env=PlaneGoalEnv())
    message = str(caught[0].message)
    assert "dynamics_kwargs={'hidden_size': 16, 'max_epochs': 3, 'batch_size': 64, 'nll_beta': 0.0, 'max_logvar': 0.5" in message
    assert "'normalize_targets': False, 'stop_metric': 'mse', 'eval_every': 5, 'patience': 4, 'max_updates': None}" in message
    state = loaded.dynamics.state_dict()
    for key, value in saved.items():
        assert th.equal(state[key], value), key
    assert th.equal(state["target_mean"], th.zeros(3)) and th.equal(state["target_std"], th.ones(3))
    assert loaded.dynamics.is_trained and loaded.dynamics_history == []
    loaded.learn(100, reset_num_timesteps=False)
    assert [row["step"] for row in loaded.dynamics_history] == [350]


@pytest.mark.filterwarnings("ignore:.*lies after the end")
def test_a_zip_saved_before_0_2_keeps_its_dynamics_settings_when_load_is_given_them(tmp_path) -> None:
    path = Path(__file__).parent / "data" / "gcmr_v0.1.0.zip"
    previous = {**GCMR["dynamics_kwargs"], **DYNAMICS_DEFAULTS_BEFORE_0_2}
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        loaded = HierarchicalTD3.load(path, env=PlaneGoalEnv(), dynamics_kwargs=previous)
    dynamics = loaded.dynamics
    assert (dynamics.nll_beta, dynamics.max_logvar, dynamics.weight_decay, dynamics.stop_metric) == (0.0, 0.5, 0.0, "mse")
    assert (dynamics.normalize_targets, dynamics.eval_every, dynamics.patience, dynamics.max_updates) == (False, 5, 4, None)
    loaded.save(tmp_path / "resaved.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        again = HierarchicalTD3.load(tmp_path / "resaved.zip", env=PlaneGoalEnv())
    assert again.sb3_hrl_version == sb3_hrl.__version__ and again.dynamics.max_logvar == 0.5
    partial = {key: value for key, value in previous.items() if key != "max_logvar"}
    with pytest.warns(UserWarning, match=r"dynamics_kwargs=\{.*'max_updates': None, 'max_logvar': 0.5\}"):
        HierarchicalTD3.load(path, env=PlaneGoalEnv(), dynamics_kwargs=partial)


@pytest.mark.filterwarnings("ignore:.*lies after the end")
def test_segment_target_pairs_the_first_action_with_the_whole_segment_change() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "dynamics_kwargs": {"target": "segment"}})
    model.learn(60)
    rows = gcmr.training_rows(model.replay_buffer, model._dynamics_data, 0.2, model._generator)
    state, action, delta = rows.state, rows.action, rows.delta
    high = model.replay_buffer.high
    assert state.shape[0] == len(high)
    batch = high.batch(th.arange(len(high)))
    assert th.equal(action, batch.actions[:, 0])
    assert th.allclose(delta[:, 1:], batch.next_achieved_goal - batch.achieved_goal)


@pytest.mark.filterwarnings("ignore:.*lies after the end")
def test_one_step_target_uses_the_latest_and_random_rows_past_max_samples() -> None:
    model = HierarchicalTD3(
        "MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "dynamics_kwargs": {"max_samples": 30, "recent_samples": 10}}
    )
    model.learn(60)
    rows = gcmr.training_rows(model.replay_buffer, model._dynamics_data, 0.2, model._generator)
    state, action, delta = rows.state, rows.action, rows.delta
    assert state.shape == (40, 3) and action.shape == (40, 2)
    low = model.replay_buffer.low.ring.data
    assert th.equal(action[:10], low["action"][59 - th.arange(10)])
    latest = 59 - th.arange(10)
    assert th.allclose(delta[:10, 1:], low["next_achieved_goal"][latest] - low["achieved_goal"][latest])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(correction="mopc"), "correction"),
        (dict(soft_relabel_norm="row"), "soft_relabel_norm"),
        (dict(correction="none", soft_relabel_shift=5.0), "soft_relabel_shift"),
        (dict(dynamics_kwargs={"hiden_size": 8}), r"dynamics_kwargs \['hiden_size'\]"),
        (dict(dynamics_kwargs={"target": "two_step"}), "target"),
        (dict(gradient_penalty_coef=-1.0), "gradient_penalty_coef"),
        (dict(model_correction_rho=1.5), "model_correction_rho"),
        (dict(critic_updates_per_step=0), "critic_updates_per_step"),
        (dict(dynamics_kwargs="dict(hidden_size=8)"), "dynamics_kwargs must be a dict.*mapping"),
        (dict(on_non_finite="ignore"), "on_non_finite"),
        (dict(gcmr_precision="float16"), "gcmr_precision"),
    ],
)
def test_bad_gcmr_configuration_is_a_clear_error(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **kwargs)


def test_a_start_step_after_the_budget_warns() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "gcmr_start_step": 10_000})
    with pytest.warns(UserWarning, match="gcmr_start_step=10000") as caught:
        model.learn(20)
    assert all(w.filename == __file__ for w in caught)  # points at the learn() call


def test_loading_with_other_features_is_a_clear_error(tmp_path) -> None:
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **GCMR).save(tmp_path / "gcmr.zip")
    with pytest.raises(ValueError, match=r"correction .model. -> .hiro., gradient_penalty_coef 1.0 -> 0.0, rollout_planning_coef"):
        HierarchicalTD3.load(tmp_path / "gcmr.zip", correction="hiro", gradient_penalty_coef=0.0, rollout_planning_coef=0.0)
    HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), policy_kwargs=dict(net_arch=[8])).save(tmp_path / "hiro.zip")
    with pytest.raises(ValueError, match="correction 'hiro' -> 'model'.*cannot be switched"):
        HierarchicalTD3.load(tmp_path / "hiro.zip", correction="model")
    # an override that keeps the networks is fine
    loaded = HierarchicalTD3.load(tmp_path / "gcmr.zip", gradient_penalty_coef=3.0)
    assert loaded.gradient_penalty_coef == 3.0 and loaded.uses_dynamics


def test_bfloat16_precision_trains_and_keeps_float32_weights() -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "gcmr_precision": "bfloat16"})
    recorder = Recorder()
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    model.learn(300)
    logged = {**recorder.values, **model.logger.name_to_value}
    assert all(th.isfinite(th.tensor(logged[key])) for key in ("train/gradient_penalty", "train/osrp_loss", "train/relabel_shift"))
    assert all(p.dtype == th.float32 for p in model.policy.parameters())


@pytest.mark.parametrize(("target_update", "moved"), [("actor", False), ("critic", True)])
def test_target_networks_follow_the_actor_or_every_critic_update(target_update: str, moved: bool) -> None:
    """With the actor update 1000 steps away, only target_update="critic" (the reference code) moves the targets."""
    kwargs = dict(policy_kwargs=dict(net_arch=[8]), learning_starts=20, subgoal_freq=4, policy_delay=1000, seed=0)
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), target_update=target_update, **kwargs)
    before = [p.clone() for p in model.policy.low.critic_target.parameters()]
    model.learn(40)
    assert model._n_low_actor_updates == 0 and model._n_low_critic_updates == 20
    changed = any(not th.equal(a, b) for a, b in zip(before, model.policy.low.critic_target.parameters()))
    assert changed == moved


def test_critic_weight_decay_reaches_only_the_critics_optimizers(tmp_path) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), policy_kwargs=dict(net_arch=[8]), critic_weight_decay=1e-4)
    for level in (model.policy.low, model.policy.high):
        assert level.critic_optimizer.param_groups[0]["weight_decay"] == 1e-4
        assert level.actor_optimizer.param_groups[0]["weight_decay"] == 0
    model.save(tmp_path / "decay.zip")
    loaded = HierarchicalTD3.load(tmp_path / "decay.zip", env=PlaneGoalEnv())
    assert loaded.policy.high.critic_optimizer.param_groups[0]["weight_decay"] == 1e-4


def test_probe_scale_narrows_the_penalty_probes(monkeypatch) -> None:
    model = HierarchicalTD3("MultiInputPolicy", PlaneGoalEnv(), **{**GCMR, "gradient_penalty_probe_scale": 0.1})
    model.learn(210)
    seen = []
    monkeypatch.setattr("sb3_hrl.gcmr.gradient_penalty", lambda critic, inputs, actions, bound: seen.append(actions) or actions.sum() * 0)
    batch = model.replay_buffer.low.sample(8, model._generator)
    model._gradient_penalty(batch, model._low_inputs(batch), {})
    assert seen[0].abs().max() <= 0.1 and seen[0].abs().max() > 0.05


def test_the_schedule_runs_each_term_on_its_own_count() -> None:
    schedule = gcmr.GCMRSchedule(1.0, 5, 5, 1e-2, 10)
    assert [n for n in range(1, 21) if schedule.penalty_due(n, active=True)] == [5, 10, 15, 20]
    assert [n for n in range(1, 31) if schedule.planning_due(n, active=True)] == [10, 20, 30]
    assert schedule.critic_updates(active=True) == 5 and schedule.critic_updates(active=False) == 1
    assert not schedule.penalty_due(5, active=False) and not schedule.planning_due(10, active=False)
    off = gcmr.GCMRSchedule(0.0, 5, 5, 0.0, 10)
    assert off.critic_updates(active=True) == 1 and not off.penalty_due(5, True) and not off.planning_due(10, True)
